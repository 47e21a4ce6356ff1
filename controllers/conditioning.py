"""The output stage every controller shares: saturation to ±u_max, then a slew-rate limit.

    out = OutputConditioner(u_max=10.0, slew_rate=50.0, dt=0.001)
    out.apply(7.0)   # -> 0.05: clipped to ±10 V, then at most 50 V/s * 1 ms away from 0 V
    out.reset()      # back to u_prev = 0 V, the DAQ's safe state

Order: first clip to ±u_max, then limit the change to u_prev ± slew_rate·dt. The result stays
within ±u_max because u_prev does. Both paths run `condition_kernel` (a batch: one compiled call
looping over the copies, `condition_batch_kernel`), so a batch matches single copies bit for bit.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from controllers.base import check_batch, check_dt, compiled

__all__ = ["NAN_COMMAND", "OutputConditioner", "condition_batch_kernel", "condition_kernel"]

#: the error a NaN raw command raises (ValueError), on the per-tick and the compiled path alike
NAN_COMMAND = "raw command is NaN; refusing to pass it to the output"


def condition_kernel(u_raw: float, u_prev: float, u_max: float, max_change: float) -> float:
    """One single-copy output: u_raw clipped to ±u_max, then to u_prev ± max_change (V; inf: no
    slew limit). u_raw must not be NaN (the caller refuses it); numba compiles it as it is."""
    u = u_max if u_raw > u_max else (-u_max if u_raw < -u_max else u_raw)
    hi = u_prev + max_change
    lo = u_prev - max_change
    return hi if u > hi else (lo if u < lo else u)


def condition_batch_kernel(u: np.ndarray, u_prev: np.ndarray, u_max: float, max_change: float) -> bool:
    """B outputs in place, (B,) float64 V: u[b] = `condition_kernel`(u[b], u_prev[b], ...) and
    u_prev[b] = u[b]. False, and nothing changed, when some u[b] is NaN."""
    for b in range(u.shape[0]):
        if u[b] != u[b]:
            return False
    for b in range(u.shape[0]):
        u[b] = u_prev[b] = condition_kernel(u[b], u_prev[b], u_max, max_change)
    return True


#: `condition_batch_kernel`'s one signature compiled: (B,) contiguous float64 arrays, two floats
_SIGNATURE = "boolean(float64[::1], float64[::1], float64, float64)"


class OutputConditioner:
    """Saturation and slew limit of a command, with the previous output as state.

    Args:
      u_max: saturation limit, volts (> 0); the output stays within ±u_max.
      slew_rate: largest rate of change, volts per second (> 0), or ``None`` for no limit.
      dt: sample period, seconds (> 0).
      batch: ``None`` for one copy (floats), or B copies ((B,) arrays).
    """

    def __init__(
        self,
        u_max: float = 10.0,
        slew_rate: float | None = 50.0,
        *,
        dt: float,
        batch: int | None = None,
    ) -> None:
        if isinstance(u_max, bool) or not isinstance(u_max, (int, float, np.floating)) or not (
            math.isfinite(u_max) and u_max > 0
        ):
            raise ValueError(f"u_max must be a finite number of volts > 0, got {u_max!r}")
        if slew_rate is not None and (
            isinstance(slew_rate, bool)
            or not isinstance(slew_rate, (int, float, np.floating))
            or not (math.isfinite(slew_rate) and slew_rate > 0)
        ):
            raise ValueError(
                f"slew_rate must be None (off) or a finite number of volts per second > 0, "
                f"got {slew_rate!r}"
            )
        self.u_max = float(u_max)
        self.slew_rate = None if slew_rate is None else float(slew_rate)
        self.dt = check_dt(dt)
        self.batch = check_batch(batch)
        self.max_change = math.inf if slew_rate is None else self.slew_rate * self.dt
        """Largest change per step, volts (slew_rate·dt), or ``math.inf`` for no slew limit."""
        self._kernel = None if self.batch is None else compiled(condition_batch_kernel, _SIGNATURE, condition_kernel)
        self.reset()

    def reset(self) -> None:
        """Previous output back to 0 V."""
        self._u_prev = 0.0 if self.batch is None else np.zeros(self.batch)

    def bounds(self) -> tuple[float, float] | tuple[np.ndarray, np.ndarray]:
        """(lo, hi): the interval the next output can reach, volts; floats or (B,) arrays."""
        u_max, step, prev = self.u_max, self.max_change, self._u_prev
        if self.batch is None:
            return max(-u_max, prev - step), min(u_max, prev + step)
        return np.maximum(-u_max, prev - step), np.minimum(u_max, prev + step)

    def apply(self, u_raw: float | npt.ArrayLike) -> float | np.ndarray:
        """Condition one raw command (volts) and remember it; float in/out or (B,) in/out.

        Raises:
          ValueError: the raw command is NaN (a bug upstream; never passed on silently).
        """
        if self.batch is None:
            if u_raw != u_raw:
                raise ValueError(NAN_COMMAND)
            u = float(condition_kernel(u_raw, self._u_prev, self.u_max, self.max_change))
            self._u_prev = u
            return u
        u = np.array(u_raw, dtype=np.float64)  # a new array: conditioned in place, returned
        if u.shape != (self.batch,):
            raise ValueError(
                f"raw command must have shape ({self.batch},), got shape {u.shape}"
            )
        if not self._kernel(u, self._u_prev, self.u_max, self.max_change):
            raise ValueError(NAN_COMMAND)
        return u

    def __repr__(self) -> str:
        return (
            f"OutputConditioner(u_max={self.u_max!r}, slew_rate={self.slew_rate!r}, "
            f"dt={self.dt!r}, batch={self.batch!r})"
        )
