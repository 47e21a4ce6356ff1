"""The safety stage between controller and DAQ, in the loop for twin and hardware alike.

  stage = SafetyStage(daq.output_range)
  stage.check_measurement(k, y)        # raises SafetyTrip on an implausible or unsafe reading
  u = stage.filter_command(k, u)       # clamp into the DAQ's output range

A trip ends the run: the loop puts the output at 0 V, logs the reason and stops.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from .daq import VoltageRange


class SafetyTrip(RuntimeError):
    """The supervisor stopped the run; `reason` says why, `tick` when."""

    def __init__(self, reason: str, tick: int, detail: str = "") -> None:
        self.reason = reason
        self.tick = tick
        self.detail = detail
        super().__init__(f"safety stop at tick {tick}: {reason}" + (f" ({detail})" if detail else ""))


class SafetyStage:
    """Clamp every command into the DAQ's output range; refuse non-finite readings."""

    def __init__(self, output_range: VoltageRange = VoltageRange()) -> None:
        self.output_range = output_range
        self.clamped = 0  # ticks on which a command was clamped

    def reset(self) -> None:
        self.clamped = 0

    def check_measurement(self, tick: int, volts: float | np.ndarray) -> None:
        """Raise SafetyTrip when the reading is not a finite number."""
        if not np.all(np.isfinite(volts)):
            raise SafetyTrip("sensor reading is not finite", tick, f"read {volts!r}")

    def filter_command(self, tick: int, volts: npt.ArrayLike) -> float | np.ndarray:
        """Return the command clamped into the output range; NaN trips."""
        low, high = self.output_range.low, self.output_range.high
        if isinstance(volts, float):
            if volts != volts:
                raise SafetyTrip("controller command is NaN", tick)
            if volts < low or volts > high:
                self.clamped += 1
                return low if volts < low else high
            return volts
        v = np.asarray(volts, dtype=float)
        if np.isnan(v).any():
            raise SafetyTrip("controller command is NaN", tick)
        out = np.clip(v, low, high)
        if np.any(out != v):
            self.clamped += 1
        return out
