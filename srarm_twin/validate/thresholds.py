"""The pass/fail thresholds of a validation, with the thesis's numbers as defaults.

  th = Thresholds()                                  # thesis defaults
  th = load_thresholds("strict.toml")                # fields at top level, e.g. steady_state = 0.1

Volts are at the potentiometer scale (full scale 10 V = π rad); times in seconds."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hardware import HARDWARE_DEFAULTS

from srarm_twin.core.metrics import ADAPTATION, STEADY_WINDOW, TAIL_START
from srarm_twin.core.userinput import finite_number, read_toml, refuse_unknown


class ThresholdError(ValueError):
    """A threshold is missing, unknown or out of its range."""


@dataclass(frozen=True)
class Thresholds:
    """What a controller must achieve on every run (nominal and every variant). V, s.

    steady_state: |mean error| over the last `steady_window` s of each scored constant segment, V
      (thesis: 0.15 V). rms_last40: RMS error over the last 40 % of a run without constant
      segments, V (thesis: 0.15 V). transient: s of adaptation at each run's start (≤ 60 % of
      it), not scored for steady state or settling.
    settling_band, settling_time: after each jump past the transient the error stays within
      ±settling_band·|jump| (at least ±steady_state V) from settling_time s on.
    oscillation_amplitude (V), oscillation_cycles, oscillation_highpass (s): a sustained
      oscillation is ≥ cycles full cycles above the amplitude in the steady part (last half of
      each scored segment, or last 40 %), on the error less its mean (or moving average).
    slew_limit: V/s (default hardware.HARDWARE_DEFAULTS, 50 V/s). command_range: max |command|, V
      (None: the DAQ's). soft_limits: (low, high) rad (None: hardware.default_soft_limits).
    state_bound: largest |controller state| taken as bounded (AFIR weights settle near 2).
    gain_margin, phase_margin: dB, deg, nominal twin (6 dB, 30°). sweep_gain_margin,
      sweep_phase_margin: the same for every variant."""

    steady_state: float = 0.15
    steady_window: float = STEADY_WINDOW
    rms_last40: float = 0.15
    transient: float = ADAPTATION
    settling_band: float = 0.05
    settling_time: float = 5.0
    oscillation_amplitude: float = 0.05
    oscillation_cycles: int = 2
    oscillation_highpass: float = 1.0
    slew_limit: float = float(HARDWARE_DEFAULTS["slew"])
    command_range: float | None = None
    soft_limits: tuple[float, float] | None = None
    state_bound: float = 1e6
    gain_margin: float = 6.0
    phase_margin: float = 30.0
    sweep_gain_margin: float = 3.0
    sweep_phase_margin: float = 20.0

    def __post_init__(self) -> None:
        positive = ("steady_state", "steady_window", "rms_last40", "settling_band", "settling_time",
                    "oscillation_amplitude", "oscillation_highpass", "slew_limit", "state_bound")
        for name in positive + ("gain_margin", "phase_margin", "sweep_gain_margin", "sweep_phase_margin"):
            v, above = getattr(self, name), " > 0" if name in positive else ""
            if not finite_number(v) or (above and not v > 0):
                raise ThresholdError(f"threshold {name} must be a finite number{above}, got {v!r}")
            object.__setattr__(self, name, float(v))
        if not finite_number(self.transient) or not self.transient >= 0:
            raise ThresholdError(f"threshold transient must be a number of seconds >= 0, got {self.transient!r}")
        c = self.oscillation_cycles
        if not isinstance(c, int) or isinstance(c, bool) or c < 1:
            raise ThresholdError(f"threshold oscillation_cycles must be an integer >= 1, got {c!r}")
        if self.command_range is not None and (not finite_number(self.command_range) or self.command_range <= 0):
            raise ThresholdError(f"threshold command_range must be a number of volts > 0, got {self.command_range!r}")
        if self.soft_limits is not None:
            lim = tuple(self.soft_limits)
            if not (len(lim) == 2 and all(finite_number(x) for x in lim) and lim[0] < 0 < lim[1]):
                raise ThresholdError(f"threshold soft_limits must be two angles (low, high) in rad with low < 0 < high, "
                                     f"got {self.soft_limits!r}")
            object.__setattr__(self, "soft_limits", (float(lim[0]), float(lim[1])))

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], *, origin: str = "thresholds") -> Thresholds:
        names = [f.name for f in dataclasses.fields(cls)]
        refuse_unknown(data, names, where=origin, error=ThresholdError, what="threshold")
        return cls(**data)   # soft_limits' TOML list becomes a tuple in __post_init__

    def transient_of(self, duration: float) -> float:
        """The adaptation time of a run of `duration` s: transient, at most 60 % of the run."""
        return min(self.transient, TAIL_START * duration)  # the last 40 % is always scored

    def to_mapping(self) -> dict[str, Any]:
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v)
                for f in dataclasses.fields(self)}


def load_thresholds(path: str | Path | None = None) -> Thresholds:
    """The thesis defaults, with any fields a TOML file sets (at top level)."""
    return Thresholds() if path is None else Thresholds.from_mapping(
        read_toml(path, what="threshold", error=ThresholdError), origin=str(path))
