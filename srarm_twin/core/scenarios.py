"""Reference signals, in volts at the potentiometer scale (±10 V = ±π rad); named ones and user TOML ones.

  sc = scenario("square")              # the thesis's ±4 V, 20 s square wave
  r = sc.reference(np.arange(100_000) * 1e-3)      # (n,) volts
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from srarm_twin.core.userinput import did_you_mean, finite_number, read_toml


class ScenarioError(ValueError):
    """A scenario name or definition is not one this module can build."""


# --------------------------------------------------------------------------- run length limits
#: The longest run, s (24 h), the fastest control rate, Hz (100 kHz), the most ticks (24 h at 1 kHz).
MAX_DURATION_S = 86_400.0
MAX_RATE_HZ = 100_000.0
MAX_TICKS = 86_400_000
LIMITS_HELP = (f"duration <= {MAX_DURATION_S:g} s (24 h), rate <= {MAX_RATE_HZ:g} Hz, "
               f"rate x duration <= {MAX_TICKS:g} ticks")


def check_duration(duration: Any, *, what: str = "duration", error: type[Exception] = ScenarioError) -> float:
    """`duration` as a float of seconds in (0, MAX_DURATION_S]; `error` naming `what` otherwise."""
    if not (isinstance(duration, (int, float)) and not isinstance(duration, bool)
            and 0 < duration <= MAX_DURATION_S):
        raise error(f"{what} must be a number of seconds in (0, {MAX_DURATION_S:g}] (24 h), got {duration!r}")
    return float(duration)


def check_rate(rate: Any, *, what: str = "rate", error: type[Exception] = ScenarioError) -> float:
    """`rate` as a float of Hz in (0, MAX_RATE_HZ]; `error` naming `what` otherwise."""
    if not (isinstance(rate, (int, float)) and not isinstance(rate, bool) and 0 < rate <= MAX_RATE_HZ):
        raise error(f"{what} must be a number of Hz in (0, {MAX_RATE_HZ:g}] (100 kHz), got {rate!r}")
    return float(rate)


# --------------------------------------------------------------------------- signal kinds
class _Signal:
    """A signal kind's checks on construction: every number finite (seeds whole), the `positive` fields
    > 0, the `nonnegative` >= 0, a PRBS bit or a hold ≥ one tick at MAX_RATE_HZ; else ScenarioError."""

    positive: tuple[str, ...] = ()
    nonnegative: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        kind = type(self).__name__
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "seed":
                if not (isinstance(v, int) and not isinstance(v, bool)):
                    raise ScenarioError(f"{kind}.seed must be an integer, got {v!r}")
                continue
            if not finite_number(v):
                raise ScenarioError(f"{kind}.{f.name} must be a finite number, got {v!r}")
            if f.name in self.positive and not v > 0:
                raise ScenarioError(f"{kind}.{f.name} must be > 0, got {v!r}")
            if f.name in self.nonnegative and not v >= 0:
                raise ScenarioError(f"{kind}.{f.name} must be >= 0, got {v!r}")
        for name in ("bit_time", "hold"):
            v = getattr(self, name, None)
            if v is not None and v < 1.0 / MAX_RATE_HZ:
                raise ScenarioError(f"{kind}.{name} must be at least one tick at {MAX_RATE_HZ:g} Hz "
                                    f"({1.0 / MAX_RATE_HZ:g} s), got {v!r}")


def check_reference_range(name: str, reference: np.ndarray, full_scale: float, *, plant: str = "") -> None:
    """ScenarioError when the reference leaves ±full_scale V (the plant's sensor and DAQ range)."""
    peak = float(np.max(np.abs(reference), initial=0.0))
    if not peak <= full_scale:
        on = f" of {plant}" if plant else ""
        raise ScenarioError(f"scenario {name!r} reaches {peak:g} V; a reference must stay within the sensor's "
                            f"and the DAQ's range{on}, ±{full_scale:g} V")


@dataclass(frozen=True)
class Square(_Signal):
    """±amplitude V square wave of `period` s, starting at +amplitude (plus offset V)."""

    amplitude: float = 4.0
    period: float = 20.0
    offset: float = 0.0
    positive = ("period",)

    def __call__(self, t: np.ndarray) -> np.ndarray:
        phase = np.floor(2.0 * t / self.period).astype(np.int64) % 2
        return self.offset + np.where(phase == 0, self.amplitude, -self.amplitude)

    def segment_ends(self, duration: float) -> np.ndarray:
        """Instants (s) at which each constant segment ends, within duration."""
        half = self.period / 2
        return np.arange(half, duration + 1e-12, half)


@dataclass(frozen=True)
class Sine(_Signal):
    """amplitude·sin(2π·frequency·t) V (+ offset V)."""

    amplitude: float = 4.0
    frequency: float = 0.05
    offset: float = 0.0
    nonnegative = ("frequency",)

    def __call__(self, t: np.ndarray) -> np.ndarray:
        return self.offset + self.amplitude * np.sin(2 * np.pi * self.frequency * t)


@dataclass(frozen=True)
class SampledSine(_Signal):
    """The sine sampled every `hold` s and held (a staircase); the thesis's "10 seconds per sample"
    read as 10 samples per period (at 10 s the 20 s sine is sampled at its zeros only)."""

    amplitude: float = 4.0
    frequency: float = 0.05
    hold: float = 2.0
    nonnegative = ("frequency",)
    positive = ("hold",)

    def __call__(self, t: np.ndarray) -> np.ndarray:
        held = np.floor(t / self.hold + 1e-9) * self.hold
        return self.amplitude * np.sin(2 * np.pi * self.frequency * held)

    def segment_ends(self, duration: float) -> np.ndarray:
        return np.arange(self.hold, duration + 1e-12, self.hold)


@dataclass(frozen=True)
class TimeVarying(_Signal):
    """A slowly varying reference with abrupt changes in 0–10 s and 60–70 s (thesis figs. 6.15–6.17).

    The thesis shows the figure, not the formula; this one is defined here:
      0–5 s: +3 V;  5–10 s: −2 V                          (abrupt steps)
      10–60 s: 2 sin(2π·(t − 10)/50) − 2·(1 − (t − 10)/50)   (slow: from −2 V up to +0.53 V at
               23.8 s, down to −2.53 V at 46.2 s, and back to 0 V at 60 s)
      60–65 s: +3 V;  65–70 s: −3 V                        (abrupt steps)
      70 s on: 2.5·sin(2π·(t − 70)/60) V                     (slow)
    """

    def __call__(self, t: np.ndarray) -> np.ndarray:
        slow1 = 2.0 * np.sin(2 * np.pi * (t - 10.0) / 50.0) - 2.0 * (1.0 - (t - 10.0) / 50.0)
        slow2 = 2.5 * np.sin(2 * np.pi * (t - 70.0) / 60.0)
        return np.select([t < 5.0, t < 10.0, t < 60.0, t < 65.0, t < 70.0], [3.0, -2.0, slow1, 3.0, -3.0], slow2)

    def segment_ends(self, duration: float) -> np.ndarray:
        return np.array([e for e in (5.0, 10.0, 65.0, 70.0) if e <= duration + 1e-12])


@dataclass(frozen=True)
class Step(_Signal):
    """0 V, then `amplitude` V from t_step s on."""

    amplitude: float = 2.0
    t_step: float = 1.0
    nonnegative = ("t_step",)

    def __call__(self, t: np.ndarray) -> np.ndarray:
        return np.where(t >= self.t_step, self.amplitude, 0.0)

    def segment_ends(self, duration: float) -> np.ndarray:
        return np.array([self.t_step, duration]) if self.t_step < duration else np.array([duration])


@dataclass(frozen=True)
class Chirp(_Signal):
    """amplitude·sin of a linear sweep from f0 to f1 Hz over `sweep` s (then it repeats)."""

    amplitude: float = 3.0
    f0: float = 0.05
    f1: float = 2.0
    sweep: float = 20.0
    nonnegative = ("f0", "f1")
    positive = ("sweep",)

    def __call__(self, t: np.ndarray) -> np.ndarray:
        tau = np.mod(t, self.sweep)
        return self.amplitude * np.sin(2 * np.pi * (self.f0 * tau + 0.5 * (self.f1 - self.f0) / self.sweep * tau**2))


@dataclass(frozen=True)
class PRBS(_Signal):
    """A pseudo-random binary sequence of ±amplitude V, one bit per `bit_time` s (seeded)."""

    amplitude: float = 2.0
    bit_time: float = 0.2
    seed: int = 0
    positive = ("bit_time",)

    def __call__(self, t: np.ndarray) -> np.ndarray:
        nbits = int(np.max(t, initial=0.0) // self.bit_time) + 1
        bits = np.random.default_rng(self.seed).integers(0, 2, nbits)
        idx = np.floor(t / self.bit_time + 1e-9).astype(np.int64)
        return np.where(bits[idx] == 1, self.amplitude, -self.amplitude)


KINDS: dict[str, type] = {
    "square": Square, "sine": Sine, "sampled-sine": SampledSine, "time-varying": TimeVarying,
    "step": Step, "chirp": Chirp, "prbs": PRBS,
}


# --------------------------------------------------------------------------- named scenarios
@dataclass(frozen=True)
class Scenario:
    """A reference signal with the preset, duration (s) and controller it runs with by default."""

    name: str
    signal: Any
    description: str = ""
    preset: str = "lab-arm"
    duration: float = 100.0
    controller: str = "afir"
    thesis: str = ""
    _kind: str = field(default="", repr=False)

    def reference(self, t: np.ndarray) -> np.ndarray:
        """Reference volts at the instants t (s); shape of t."""
        r = np.asarray(self.signal(np.asarray(t, dtype=float)), dtype=float)
        return np.broadcast_to(r, np.shape(t)).copy()

    def segment_ends(self, duration: float) -> np.ndarray:
        """Ends (s) of the reference's constant segments, for steady-state errors; empty if none."""
        ends = getattr(self.signal, "segment_ends", None)
        return np.asarray(ends(duration), dtype=float) if ends else np.empty(0)

    @property
    def kind(self) -> str:
        return self._kind or self.name

    def to_mapping(self) -> dict[str, Any]:
        """Everything needed to rebuild this scenario (for logs and reruns)."""
        return {"name": self.name, "kind": self.kind, "description": self.description, "preset": self.preset,
                "duration": self.duration, "controller": self.controller, "signal": dataclasses.asdict(self.signal)}

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], *, origin: str = "scenario") -> Scenario:
        """Build a scenario: {"name", "kind", optional "preset", "duration", "controller",
        "description", and the signal's own fields, flat or under "signal"}."""
        data = dict(data)
        kind = data.pop("kind", None) or data.get("name")
        if kind not in KINDS:
            hint = did_you_mean(str(kind), KINDS)
            raise ScenarioError(f"{origin}: unknown scenario kind {kind!r}{hint} (kinds: {', '.join(KINDS)})")
        name = data.pop("name", kind)
        meta_keys = ("description", "preset", "duration", "controller", "thesis")
        meta = {k: data.pop(k) for k in meta_keys if k in data}
        signal_fields = {**dict(data.pop("signal", {})), **data}
        klass = KINDS[kind]
        known = {f.name for f in dataclasses.fields(klass)}
        for key in signal_fields:
            if key not in known:
                hint = did_you_mean(key, known | set(meta_keys))
                raise ScenarioError(f"{origin}: {kind} has no field {key!r}{hint}")
        try:
            signal = klass(**signal_fields)
        except (TypeError, ScenarioError) as exc:
            raise ScenarioError(f"{origin}: {exc}") from None
        if "duration" in meta:
            check_duration(meta["duration"], what=f"{origin}: duration")
        return cls(name=name, signal=signal, _kind=kind, **meta)


SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario("square", Square(), "±4 V square wave, period 20 s, starting at +4 V", "thesis-square", 100.0,
                 thesis="figs. 5.2–5.5 (simulation), 6.10–6.14 (bench)"),
        Scenario("sine", Sine(), "4 sin(2π·0.05 t) V", "thesis-sine", 100.0,
                 thesis="figs. 5.6–5.7 (simulation), 6.3–6.6 (bench)"),
        Scenario("sampled-sine", SampledSine(), "the 0.05 Hz, 4 V sine held 2 s per sample (10 samples/period)",
                 "lab-arm", 100.0, thesis="figs. 6.7–6.9 (bench)"),
        Scenario("time-varying", TimeVarying(), "slow reference with abrupt changes in 0–10 s and 60–70 s",
                 "lab-arm", 100.0, thesis="figs. 6.15–6.17 (bench)"),
        Scenario("step", Step(), "0 → 2 V step at t = 1 s", "lab-arm", 10.0),
        Scenario("chirp", Chirp(), "3 V linear chirp 0.05 → 2 Hz over 20 s, open loop", "lab-arm", 20.0,
                 controller="none"),
        Scenario("prbs", PRBS(), "±2 V PRBS, 0.2 s bits, open loop", "lab-arm", 20.0, controller="none"),
    )
}


def scenario(name_or_path: str | Path) -> Scenario:
    """A named scenario, or one defined in a TOML file (see `Scenario.from_mapping`)."""
    text = str(name_or_path)
    if text in SCENARIOS:
        return SCENARIOS[text]
    if text.endswith(".toml") or Path(text).is_file():
        return Scenario.from_mapping(read_toml(text, what="scenario", error=ScenarioError), origin=text)
    hint = did_you_mean(text, SCENARIOS)
    raise ScenarioError(f"unknown scenario {text!r}{hint} (scenarios: {', '.join(SCENARIOS)})")


def tick_count(duration: float, period: float) -> int:
    """Ticks in `duration` s at `period` s (the last starts before duration); ScenarioError beyond
    MAX_TICKS or non-finite."""
    ticks = duration / period
    if not ticks <= MAX_TICKS:
        raise ScenarioError(f"a run of {duration:g} s at {1 / period:g} Hz would be {ticks:g} ticks; the limit is "
                            f"{MAX_TICKS:g} ({LIMITS_HELP})")
    return int(math.floor(ticks + 1e-9))
