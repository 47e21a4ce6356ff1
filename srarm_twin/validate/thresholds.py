"""The pass/fail thresholds of a validation, with the thesis's numbers as defaults.

  th = Thresholds()                                  # thesis defaults
  th = load_thresholds("strict.toml")                # fields at top level, e.g. steady_state = 0.1

Volts are at the potentiometer scale (full scale 10 V = π rad); times in seconds.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hardware import HARDWARE_DEFAULTS

from srarm_twin.core.metrics import ADAPTATION, STEADY_WINDOW, TAIL_START
from srarm_twin.core.userinput import read_toml, refuse_unknown


class ThresholdError(ValueError):
    """A threshold is missing, unknown or out of its range."""


@dataclass(frozen=True)
class Thresholds:
    """What a controller must achieve on every run (nominal and every variant).

    steady_state: |mean error| over the last `steady_window` s of each constant segment
      scored, V (thesis: 1.5 % of full scale = 0.15 V).
    rms_last40: RMS error over the last 40 % of a run whose reference has no constant
      segments (sine-like), V (thesis: 0.15 V over the last 40 s of 100 s).
    transient: the first seconds of each run are adaptation (at most 60 % of a run): only
      constant segments that end after them are scored for steady state, and only jumps after
      them for settling (thesis: "after 40 s" for its square wave).
    settling_band, settling_time: after each reference jump past the transient (the converged
      controller) the error must enter and stay within ±settling_band·|jump| (at least
      ±steady_state V) within settling_time s (0.05: the classical 5 % settling time).
    oscillation_amplitude, oscillation_cycles, oscillation_highpass: a sustained oscillation is
      at least `oscillation_cycles` full cycles of amplitude above `oscillation_amplitude` V in
      the steady part of a run (the last half of each scored constant segment, or the last
      40 % of a run without constant segments),
      counted on the error less its window mean (constant segments) or its centred moving
      average over `oscillation_highpass` s (otherwise).
    slew_limit: largest command change, V/s (default: the slew limit of a hardware run,
      hardware.HARDWARE_DEFAULTS, the thesis's 50 V/s).
    command_range: largest |command|, V; None: the DAQ's range.
    soft_limits: (low, high) link angle, rad, never to be passed; None: the default soft
      limits of a hardware run (hardware.default_soft_limits: 90 % of the hard stops,
      joint.range, or of ±π, the potentiometer's span, where there are none).
    state_bound: largest |controller state| (weights, integral, ...) taken as bounded; the
      AFIR weights settle near α/(N(1 − γ)) = 2, so a million is divergence by any reading.
    gain_margin, phase_margin: smallest stability margins of the linearised closed loop with
      the converged controller on the nominal twin, dB and degrees (the classical 6 dB, 30°:
      room for what the twin does not model).
    sweep_gain_margin, sweep_phase_margin: the same for every variant of the robustness set,
      which already realises the modelled uncertainty: each must keep at least these (dB, deg).
    """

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
        for name in positive:
            v = getattr(self, name)
            if not _real(v) or not v > 0:
                raise ThresholdError(f"threshold {name} must be a finite number > 0, got {v!r}")
            object.__setattr__(self, name, float(v))
        for name in ("gain_margin", "phase_margin", "sweep_gain_margin", "sweep_phase_margin"):
            v = getattr(self, name)
            if not _real(v):
                raise ThresholdError(f"threshold {name} must be a finite number, got {v!r}")
            object.__setattr__(self, name, float(v))
        if not _real(self.transient) or not self.transient >= 0:
            raise ThresholdError(f"threshold transient must be a number of seconds >= 0, got {self.transient!r}")
        c = self.oscillation_cycles
        if not isinstance(c, int) or isinstance(c, bool) or c < 1:
            raise ThresholdError(f"threshold oscillation_cycles must be an integer >= 1, got {c!r}")
        if self.command_range is not None and (not _real(self.command_range) or self.command_range <= 0):
            raise ThresholdError(f"threshold command_range must be a number of volts > 0, got {self.command_range!r}")
        if self.soft_limits is not None:
            lim = tuple(self.soft_limits)
            if not (len(lim) == 2 and all(_real(x) for x in lim) and lim[0] < 0 < lim[1]):
                raise ThresholdError(f"threshold soft_limits must be two angles (low, high) in rad with low < 0 < high, "
                                     f"got {self.soft_limits!r}")
            object.__setattr__(self, "soft_limits", (float(lim[0]), float(lim[1])))

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], *, origin: str = "thresholds") -> Thresholds:
        names = [f.name for f in dataclasses.fields(cls)]
        refuse_unknown(data, names, where=origin, error=ThresholdError, what="threshold")
        values = {k: (tuple(v) if isinstance(v, list) else v) for k, v in data.items()}
        return cls(**values)

    def transient_of(self, duration: float) -> float:
        """The adaptation time of a run of `duration` s: transient, at most 60 % of the run."""
        return min(self.transient, TAIL_START * duration)  # the last 40 % is always scored

    def to_mapping(self) -> dict[str, Any]:
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v)
                for f in dataclasses.fields(self)}


def load_thresholds(path: str | Path | None = None) -> Thresholds:
    """The thesis defaults, with any fields a TOML file sets (at top level)."""
    if path is None:
        return Thresholds()
    return Thresholds.from_mapping(read_toml(path, what="threshold", error=ThresholdError), origin=str(path))


def _real(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
