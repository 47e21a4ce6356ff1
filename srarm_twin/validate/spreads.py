"""The Monte-Carlo robustness set: how far each parameter of the real arm may lie from the twin's.

  spreads = load_spreads("my_spreads.toml")          # defaults, overridden per name from a TOML file
  variants = sample_variants(load_params("lab-arm"), spreads, n=256, seed=0)

TOML: one ``[spread."NAME"]`` table (a `Spread`'s fields) per name replaces its default;
``kind = "off"`` drops it; ``defaults = false`` at top level starts from none."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from srarm_twin.core.params import ParameterError, TwinParams
from srarm_twin.core.userinput import did_you_mean, read_toml, refuse_unknown

LOOP_DELAY = "loop.delay"
"""The pseudo-parameter for the loop delay, whole control ticks (not a TwinParams field)."""

MIN_BACKLASH = 1e-4
"""rad: the play every variant gets when backlash is spread, so all share one model layout."""

Kind = Literal["relative", "absolute", "range", "choice"]
KINDS = ("relative", "absolute", "range", "choice")


class SpreadError(ValueError):
    """A spread definition is not one the sampler can draw from."""


@dataclass(frozen=True)
class Spread:
    """How one parameter varies across the variants.

    name: dotted TwinParams field or "loop.delay" (whole ticks before a command reaches the
    amplifier). kind: "relative" nominal·(1 + d) or "absolute" nominal + d, d uniform in ±width
    (dist "uniform") or normal with σ = width cut at ±3σ (dist "normal"), width a fraction or in the
    field's unit; "range" uniform in [low, high], field unit; "choice" one of `values`, equally likely."""

    name: str
    kind: Kind
    width: float = 0.0
    low: float = 0.0
    high: float = 0.0
    values: tuple[Any, ...] = ()
    dist: Literal["uniform", "normal"] = "uniform"
    note: str = ""

    def __post_init__(self) -> None:
        where = f"spread {self.name!r}"
        if self.name != LOOP_DELAY:
            try:
                TwinParams().value(self.name)
            except ParameterError as exc:
                raise SpreadError(f"{where}: {exc}") from None
        if self.kind not in KINDS:
            hint = did_you_mean(str(self.kind), KINDS)
            raise SpreadError(f"{where}: kind must be one of {', '.join(KINDS)} (or \"off\"), got {self.kind!r}{hint}")
        if self.dist not in ("uniform", "normal"):
            raise SpreadError(f'{where}: dist must be "uniform" or "normal", got {self.dist!r}')
        if self.kind in ("relative", "absolute"):
            if not (isinstance(self.width, (int, float)) and math.isfinite(self.width) and self.width >= 0):
                raise SpreadError(f"{where}: width must be a finite number >= 0, got {self.width!r}")
            if self.kind == "relative" and self.dist == "uniform" and self.width >= 1:
                raise SpreadError(f"{where}: a relative uniform width must be < 1 (it would flip the sign), "
                                  f"got {self.width!r}")
            if self.kind == "relative" and self.dist == "normal" and 3 * self.width >= 1:
                raise SpreadError(f"{where}: a relative normal σ must be < 1/3 (cut at ±3σ), got {self.width!r}")
        elif self.kind == "range":
            ok = all(isinstance(v, (int, float)) and math.isfinite(v) for v in (self.low, self.high))
            if not (ok and self.low <= self.high):
                raise SpreadError(f"{where}: a range needs finite low <= high, got [{self.low!r}, {self.high!r}]")
        else:
            if not isinstance(self.values, (tuple, list)) or not self.values:
                raise SpreadError(f"{where}: a choice needs a non-empty list of values, got {self.values!r}")
            object.__setattr__(self, "values", tuple(self.values))
            if self.name == LOOP_DELAY and not all(
                    isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 100 for v in self.values):
                raise SpreadError(f"{where}: loop delays are whole ticks 0..100, got {list(self.values)!r}")

    def draw(self, nominal: Any, rng: np.random.Generator) -> Any:
        """One value; `nominal` is the nominal twin's value (None for an unset field)."""
        if self.kind == "choice":
            return self.values[int(rng.integers(len(self.values)))]
        if self.kind == "range":
            return float(rng.uniform(self.low, self.high))
        d = float(rng.uniform(-self.width, self.width)) if self.dist == "uniform" else \
            float(np.clip(rng.standard_normal(), -3.0, 3.0) * self.width)
        base = float(nominal)
        return base * (1.0 + d) if self.kind == "relative" else base + d

    def describe(self) -> str:
        """The spread in words, for the report."""
        if self.kind == "choice":
            return f"one of {list(self.values)}"
        if self.kind == "range":
            return f"uniform in [{self.low:g}, {self.high:g}]"
        sym = "±" if self.dist == "uniform" else "σ = "
        amount = f"{100 * self.width:g} %" if self.kind == "relative" else f"{self.width:g}"
        how = "uniform" if self.dist == "uniform" else "normal, cut at ±3σ"
        return f"{'nominal' if self.kind == 'relative' else 'nominal +'} {sym}{amount} ({how})".replace("nominal ±", "nominal ± ")

    def to_mapping(self) -> dict[str, Any]:
        out: dict[str, Any] = {"kind": self.kind}
        if self.kind in ("relative", "absolute"):
            out.update(width=self.width, dist=self.dist)
        elif self.kind == "range":
            out.update(low=self.low, high=self.high)
        else:
            out["values"] = list(self.values)
        if self.note:
            out["note"] = self.note
        out["description"] = self.describe()
        return out


def default_spreads() -> dict[str, Spread]:
    """The spread of a real SR-ARM about its twin, as the report states it."""
    s = [
        Spread("link.mass", "relative", width=0.10, note="link mass ±10 %"),
        Spread("link.com", "relative", width=0.10, note="centre of mass ±10 % (of hinge-to-CoM distance)"),
        Spread("joint.frictionloss", "relative", width=0.30, note="Coulomb friction ±30 % (0 stays 0)"),
        Spread("joint.damping", "relative", width=0.30, note="bearing viscous friction ±30 % (0 stays 0)"),
        Spread("motor.viscous", "relative", width=0.30, note="motor viscous friction ±30 % (0 stays 0)"),
        Spread("motor.resistance", "relative", width=0.10, note="winding resistance ±10 % (temperature)"),
        Spread("motor.kt", "relative", width=0.05, note="torque constant ±5 %"),
        Spread("motor.ke", "relative", width=0.05, note="back-EMF constant ±5 %"),
        Spread("amplifier.gain", "relative", width=0.05, note="amplifier gain ±5 %"),
        Spread("gear.backlash", "range", low=0.0, high=0.005,
               note=f"gear play 0–5 mrad (every variant at least {MIN_BACKLASH:g} rad: one model layout)"),
        Spread("sensor.volts_per_rad", "relative", width=0.01, note="potentiometer scale ±1 % (thesis)"),
        Spread("sensor.offset", "absolute", width=0.02, note="sensor offset ±20 mV"),
        Spread("sensor.noise", "range", low=0.0, high=0.005, note="sensor noise 0–5 mV rms"),
        Spread("daq.adc_bits", "choice", values=(0, 12), note="ADC ideal or 12-bit (PCI-1711)"),
        Spread(LOOP_DELAY, "choice", values=(0, 1, 2), note="loop delay 0–2 ticks"),
    ]
    return {x.name: x for x in s}


def spreads_from_mapping(data: Mapping[str, Any], *, origin: str = "spreads") -> dict[str, Spread]:
    """Defaults overridden by `data` ({"defaults": bool, "spread": {name: {kind, ...}}})."""
    refuse_unknown(data, ("defaults", "spread"), where=origin, error=SpreadError)
    use_defaults = data.get("defaults", True)
    if not isinstance(use_defaults, bool):
        raise SpreadError(f"{origin}: defaults must be true or false, got {use_defaults!r}")
    spreads = default_spreads() if use_defaults else {}
    allowed = [f.name for f in dataclasses.fields(Spread) if f.name != "name"]
    for name, table in dict(data.get("spread", {})).items():
        if not isinstance(table, Mapping):
            raise SpreadError(f"{origin}: [spread.{name!r}] must be a table, got {table!r}")
        if table.get("kind") == "off":
            spreads.pop(name, None)
            continue
        refuse_unknown(table, allowed, where=f"{origin}: [spread.{name!r}]", error=SpreadError)
        if "kind" not in table:
            raise SpreadError(f"{origin}: [spread.{name!r}] needs a kind ({', '.join(KINDS)} or \"off\")")
        try:
            spreads[name] = Spread(name=name, **table)
        except TypeError as exc:
            raise SpreadError(f"{origin}: [spread.{name!r}]: {exc}") from None
    return spreads


def load_spreads(path: str | Path | None = None) -> dict[str, Spread]:
    """The default spreads, overridden from a TOML file when given."""
    return default_spreads() if path is None else spreads_from_mapping(
        read_toml(path, what="spread", error=SpreadError), origin=str(path))


@dataclass(frozen=True)
class Variant:
    """One member of the robustness set. id: its index. params: the twin it runs.
    loop_delay: whole ticks. values: the drawn values by dotted name (what the report quotes)."""

    id: int
    params: TwinParams
    loop_delay: int = 0
    values: Mapping[str, Any] = field(default_factory=dict)


def nominal_value(params: TwinParams, name: str) -> Any:
    """The nominal twin's value of a dotted field (link.com: its hinge-to-CoM distance where unset)."""
    if name == "link.com" and params.link.com is None:
        return params.link.com_distance
    return params.value(name)


def sample_variants(nominal: TwinParams, spreads: Mapping[str, Spread], n: int, *, seed: int = 0,
                    first: int = 0) -> list[Variant]:
    """n variants of `nominal` from default_rng(seed); variant i depends only on (seed, i).

    Each gets its own sensor noise seed; with backlash spread, at least MIN_BACKLASH."""
    if not (isinstance(n, int) and n >= 0):
        raise SpreadError(f"the number of variants must be an integer >= 0, got {n!r}")
    names = sorted(spreads)
    out = []
    for i in range(first, first + n):
        rng = np.random.default_rng([int(seed), i])
        values: dict[str, Any] = {}
        for name in names:
            base = 0 if name == LOOP_DELAY else nominal_value(nominal, name)
            if base is None:
                continue  # an unset optional field (no current limit): nothing to spread
            values[name] = spreads[name].draw(base, rng)
        values["sensor.seed"] = int(rng.integers(2**31 - 1))
        if "gear.backlash" in values:
            values["gear.backlash"] = max(float(values["gear.backlash"]), MIN_BACKLASH)
        if "link.com" in values:
            values["link.com"] = min(float(values["link.com"]), nominal.link.length)
        delay = int(values.pop(LOOP_DELAY, 0))
        try:
            params = nominal.with_values(values)
        except (ParameterError, TypeError) as exc:
            raise SpreadError(f"variant {i}: the drawn values {values!r} are not a valid twin: {exc}") from None
        values[LOOP_DELAY] = delay
        out.append(Variant(i, dataclasses.replace(params, name=f"{nominal.name}#{i}"), delay, values))
    return out


def nominal_variant(params: TwinParams) -> Variant:
    """The nominal twin as a variant (id -1, no loop delay)."""
    return Variant(-1, params, 0, {})


def check_variant_layout(variants: Sequence[Variant]) -> None:
    """All variants must share backlash-or-not (BatchTwin's one model layout; the input delay
    is the plant's, so it may differ per variant)."""
    first = variants[0] if variants else None
    for v in variants[1:]:
        if (v.params.gear.backlash > 0) != (first.params.gear.backlash > 0):
            raise SpreadError(f"variant {v.id} has backlash {v.params.gear.backlash:g} rad, variant {first.id} has "
                              f"{first.params.gear.backlash:g} rad; spread backlash over every variant (or none)")
