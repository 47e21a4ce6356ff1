"""The clock seam: fixed-period ticks for the control loop.

  clock.start()                # tick 0 is now
  k = 0
  while k < n:
      ...                      # read, compute, write for tick k
      k = clock.tick()         # returns once tick k' > k is due; k' - k - 1 ticks were missed

A lockstep clock (the twin's) advances physics by one period per tick and never
misses; a real-time clock waits for absolute deadlines on a fixed grid and
skips, counts and reports the ticks it missed.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass


class ClockError(RuntimeError):
    """A clock was misused or escalated a timing fault into a stop."""


class RateMismatchError(ValueError):
    """A controller built for one sample period was given a clock with another."""

    def __init__(self, controller_dt: float, clock_period: float) -> None:
        super().__init__(
            f"controller dt ({controller_dt:g} s) must equal the clock period "
            f"({clock_period:g} s); build the controller with dt={clock_period:g}"
        )


@dataclass
class ClockStats:
    """What a clock counted over a run."""

    ticks: int = 0
    missed: int = 0


class Clock(abc.ABC):
    """Fixed-period ticks; `period` in seconds."""

    def __init__(self, period: float) -> None:
        if not (period > 0.0):
            raise ValueError(f"clock period must be > 0 s, got {period!r}")
        self.period = float(period)
        self.stats = ClockStats()
        self._k = 0

    @property
    def index(self) -> int:
        """The tick now due (0 right after `start()`)."""
        return self._k

    def start(self) -> None:
        """Make tick 0 due now."""
        self._k = 0
        self.stats = ClockStats()

    @abc.abstractmethod
    def tick(self) -> int:
        """Return once the next tick is due, with its index (> the previous one)."""

    def stop(self) -> None:  # noqa: B027 - optional hook
        """Release whatever the clock holds; harmless when called twice."""

    def check_rate(self, controller_dt: float, *, rtol: float = 1e-9) -> None:
        """Raise RateMismatchError unless controller_dt equals this clock's period."""
        if abs(controller_dt - self.period) > rtol * self.period:
            raise RateMismatchError(controller_dt, self.period)


class StepClock(Clock):
    """A clock that only counts: every `tick()` is the next index, no waiting.

    For DAQs that pace themselves (a blocking read on a device clock) and for
    scripted tests.
    """

    def tick(self) -> int:
        self._k += 1
        self.stats.ticks += 1
        return self._k
