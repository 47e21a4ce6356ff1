"""The real-time clock: absolute deadlines on a fixed grid, missed ticks skipped and counted.

  clock = RealTimeClock(1e-3, policy=OverrunPolicy(max_consecutive=10))
  clock.start()                       # tick 0 is due now
  k = clock.tick()                    # sleeps until shortly before deadline k, then spins
  clock.stats.missed, clock.stats.lateness_percentiles()

Deadline k is ``t0 + k·period`` on ``time.monotonic_ns``; a late loop never runs a burst of
catch-up ticks: `tick()` returns the latest due index, and the ticks in between are counted
as missed (and reported to `on_event`). An `OverrunPolicy` turns too many misses (a run of
consecutive ones, or a rate over a sliding window) into a `DeadlineTrip`, which is a
`SafetyTrip`: the loop ends the run cleanly with the output at 0 V. Time source and sleep are
injectable so the logic is tested with a fake clock.
"""

from __future__ import annotations

import time
from array import array
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .clock import Clock, ClockError, ClockStats
from .safety import SafetyTrip

#: An event hook: (tick, kind, reason, detail), the signature of RunLogger.event.
EventHook = Callable[[int, str, str, str], None]


class DeadlineTrip(SafetyTrip, ClockError):
    """The clock missed too many deadlines; the run must stop (a SafetyTrip and a ClockError)."""


@dataclass(frozen=True)
class OverrunPolicy:
    """When missed ticks end a run.

    max_consecutive: trip once this many ticks in a row were missed (None: never).
    window, max_rate: trip once more than max_rate·window ticks were missed within the
    last `window` grid ticks (either None: never). The defaults stop a 1 kHz loop after 50 ms of
    consecutive misses or 5 % misses over one second.
    """

    max_consecutive: int | None = 50
    window: int | None = 1000
    max_rate: float | None = 0.05

    def __post_init__(self) -> None:
        if self.max_consecutive is not None and self.max_consecutive < 1:
            raise ValueError(f"max_consecutive must be >= 1 tick or None, got {self.max_consecutive!r}")
        if self.window is not None and self.window < 1:
            raise ValueError(f"window must be >= 1 tick or None, got {self.window!r}")
        if self.max_rate is not None and not (0.0 <= self.max_rate < 1.0):
            raise ValueError(f"max_rate must be in [0, 1) or None, got {self.max_rate!r}")

    @classmethod
    def never(cls) -> OverrunPolicy:
        """Count misses, never trip (for measurements)."""
        return cls(max_consecutive=None, window=None)


@dataclass
class TimingStats(ClockStats):
    """ClockStats plus lateness: ns past each returned tick's deadline, and miss runs."""

    lateness_ns: array = field(default_factory=lambda: array("q"))
    late_calls: int = 0          # tick() calls that skipped at least one tick
    longest_run: int = 0         # most ticks missed in a row

    def lateness_percentiles(self) -> dict[str, float]:
        """{"p50", "p99", "max", "mean"} of lateness in µs (NaN when no tick ran)."""
        if not self.lateness_ns:
            return {"p50": float("nan"), "p99": float("nan"), "max": float("nan"), "mean": float("nan")}
        a = np.frombuffer(self.lateness_ns, dtype=np.int64) / 1e3
        return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)),
                "max": float(a.max()), "mean": float(a.mean())}

    def to_dict(self) -> dict[str, float | int]:
        return {"ticks": self.ticks, "missed": self.missed, "late_calls": self.late_calls,
                "longest_run": self.longest_run,
                **{f"lateness_{k}_us": v for k, v in self.lateness_percentiles().items()}}


class MissCounter:
    """The escalation logic of an OverrunPolicy, apart from any clock (shared with DeviceClock)."""

    def __init__(self, policy: OverrunPolicy, stats: TimingStats, what: str = "clock") -> None:
        self.policy = policy
        self.stats = stats
        self.what = what
        self.run = 0
        self._recent: deque[tuple[int, int]] = deque()  # (grid index, ticks missed just before it)
        self._in_window = 0

    def note(self, index: int, missed: int, period: float) -> None:
        """Tick `index` ran after `missed` skipped ticks; raise DeadlineTrip per the policy."""
        s, p = self.stats, self.policy
        if missed <= 0:
            self.run = 0
            return
        s.missed += missed
        s.late_calls += 1
        self.run += missed
        s.longest_run = max(s.longest_run, self.run)
        if p.max_consecutive is not None and self.run >= p.max_consecutive:
            raise DeadlineTrip(
                f"{self.run} consecutive ticks missed (limit {p.max_consecutive})", index,
                f"{self.what} late by {self.run * period * 1e3:.1f} ms; {s.missed} missed in all")
        if p.window is not None and p.max_rate is not None:
            self._recent.append((index, missed))
            self._in_window += missed
            while self._recent and self._recent[0][0] <= index - p.window:
                self._in_window -= self._recent.popleft()[1]
            if self._in_window > p.max_rate * p.window:
                raise DeadlineTrip(
                    f"{self._in_window} ticks missed in the last {p.window} "
                    f"(limit {p.max_rate:.1%} = {p.max_rate * p.window:g})", index,
                    f"{self.what}: {s.missed} missed in all")


class RealTimeClock(Clock):
    """Fixed-period ticks on absolute monotonic deadlines; period in seconds.

    spin: seconds before each deadline to stop sleeping and busy-wait (0 = sleep only).
    now_ns / sleep: the time source (integer ns) and sleep function (seconds), injectable.
    on_event: called as on_event(tick, "clock", "missed", detail) for each tick() that skipped.
    """

    def __init__(self, period: float, *, policy: OverrunPolicy | None = None, spin: float = 2e-4,
                 now_ns: Callable[[], int] = time.monotonic_ns, sleep: Callable[[float], None] = time.sleep,
                 on_event: EventHook | None = None, keep_lateness: bool = True) -> None:
        super().__init__(period)
        if spin < 0:
            raise ValueError(f"spin must be >= 0 s, got {spin!r}")
        self.policy = policy if policy is not None else OverrunPolicy()
        self.spin_ns = round(spin * 1e9)
        self.period_ns = round(self.period * 1e9)
        self.now_ns = now_ns
        self.sleep = sleep
        self.on_event = on_event
        self.keep_lateness = keep_lateness
        self.stats: TimingStats = TimingStats()
        self._t0 = 0
        self._started = False
        self._misses = MissCounter(self.policy, self.stats)

    def start(self) -> None:
        self._k = 0
        self.stats = TimingStats()
        self._misses = MissCounter(self.policy, self.stats)
        self._t0 = self.now_ns()
        self._started = True

    def deadline_ns(self, k: int) -> int:
        """The monotonic time (ns) at which tick k is due."""
        return self._t0 + k * self.period_ns

    def tick(self) -> int:
        if not self._started:
            raise ClockError("RealTimeClock.tick() before start()")
        nxt = self._k + 1
        deadline = self._t0 + nxt * self.period_ns
        now = self.now_ns()
        if now < deadline:
            if deadline - now > self.spin_ns:
                self.sleep((deadline - now - self.spin_ns) / 1e9)
            now = self.now_ns()
            while now < deadline:
                now = self.now_ns()
            k, missed = nxt, 0
        else:
            k = max(nxt, (now - self._t0) // self.period_ns)
            missed = k - nxt
            deadline = self._t0 + k * self.period_ns
        self._k = k
        self.stats.ticks += 1
        if self.keep_lateness:
            self.stats.lateness_ns.append(now - deadline)
        if missed and self.on_event is not None:
            self.on_event(k, "clock", "missed", f"{missed} tick(s) skipped before tick {k}")
        self._misses.note(k, missed, self.period)
        return k

    def stop(self) -> None:
        self._started = False


def measure_lateness(seconds: float = 10.0, rate: float = 1000.0, *, spin: float = 2e-4,
                     work: Callable[[], None] | None = None,
                     clock: RealTimeClock | None = None) -> dict[str, float | int]:
    """Run an empty (or `work`) loop on a RealTimeClock for `seconds` at `rate` Hz.

    Returns {"rate", "seconds", "ticks", "missed", "late_calls", "longest_run",
    "lateness_p50_us", "lateness_p99_us", "lateness_max_us", "lateness_mean_us"} (the clock's
    own figures: after a skip, lateness is counted from the latest deadline passed, so it
    stays under a period) and "due_lateness_{p50,p99,max,mean}_us": how long after the
    deadline of the tick the loop asked for each tick() returned (a late tick's whole
    lateness), with "overruns": the tick() calls that returned a period or more after it.
    Never trips. clock: a RealTimeClock to measure (default: one at rate with spin).
    """
    if not (seconds > 0 and rate > 0):
        raise ValueError(f"seconds and rate must be > 0, got {seconds!r} s at {rate!r} Hz")
    clock = clock or RealTimeClock(1.0 / rate, policy=OverrunPolicy.never(), spin=spin)
    n = round(seconds * rate)
    due = array("q")
    clock.start()
    deadline, now_ns, tick = clock.deadline_ns, clock.now_ns, clock.tick
    k = 0
    while k < n:
        if work is not None:
            work()
        wanted = deadline(k + 1)
        k = tick()
        due.append(now_ns() - wanted)
    clock.stop()
    late = np.frombuffer(due, dtype=np.int64) / 1e3
    return {"rate": rate, "seconds": seconds, **clock.stats.to_dict(),
            **{f"due_lateness_{name}_us": float(v) for name, v in
               (("p50", np.percentile(late, 50)), ("p99", np.percentile(late, 99)), ("max", late.max()),
                ("mean", late.mean()))},
            "overruns": int(np.count_nonzero(late >= clock.period * 1e6))}
