"""Twin runs at wall-clock pace: a lockstep clock whose ticks wait for their time.

  clock = wall_clock_paced(daq.native_clock(1e-3))   # WallPaced(LockstepClock) for the twin
  run_loop(controller, daq, clock, refs); clock.stats.behind
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from hardware import Clock, TimingStats


@dataclass
class PacingStats(TimingStats):
    """TimingStats of a WallPaced clock: missed stays 0; lateness_ns: per tick, how late it began
    (0 on time); behind: ticks a whole period or more late; slept_s: waiting for the wall clock, s."""

    behind: int = 0
    slept_s: float = 0.0

    def to_dict(self) -> dict[str, float | int]:
        return {**super().to_dict(), "behind": self.behind}


class WallPaced(Clock):
    """`inner`'s ticks, each held until t0 + k·period (time.monotonic_ns). Never skips a tick (bit
    for bit the unpaced run); a late one runs at once and is counted."""

    def __init__(self, inner: Clock, *, now_ns: Any = time.monotonic_ns, sleep: Any = time.sleep) -> None:
        super().__init__(inner.period)
        self.inner = inner
        self.period_ns = round(inner.period * 1e9)
        self.now_ns, self.sleep = now_ns, sleep
        self.stats: PacingStats = PacingStats()
        self._t0 = 0

    @property
    def index(self) -> int:
        return self.inner.index

    def start(self) -> None:
        self.inner.start()
        self.stats = PacingStats()
        self._t0 = self.now_ns()

    def tick(self) -> int:
        k = self.inner.tick()
        deadline = self._t0 + k * self.period_ns
        now = self.now_ns()
        if now < deadline:
            self.sleep((deadline - now) / 1e9)
            self.stats.slept_s += (self.now_ns() - now) / 1e9
            late = 0
        else:
            late = now - deadline
            if late >= self.period_ns:
                self.stats.behind += 1
        self.stats.ticks += 1
        self.stats.lateness_ns.append(late)
        return k

    def stop(self) -> None:
        self.inner.stop()


def wall_clock_paced(clock: Clock) -> Clock:
    """clock at wall-clock pace: a lockstep twin clock wrapped in WallPaced; any other clock
    (a real-time or device clock) waits on time already and is returned as it is."""
    from srarm_twin.plant.daq import LockstepClock

    return WallPaced(clock) if isinstance(clock, LockstepClock) else clock
