"""The real-time clock's deadline and overrun logic, on an injected fake time source.

No assertion here depends on the machine's timing: the clock reads a FakeTime whose sleep
advances it exactly, and a test makes it "jump" to stand for a stall of the loop.
"""

from __future__ import annotations

import gc
import os

import numpy as np
import pytest

from hardware import (ClockError, DeadlineTrip, DeviceClock, OverrunPolicy, PacedDAQ, RealTimeClock, SafetyTrip,
                      TuningRequest, measure_lateness, realtime_tuning)
from benchmarks.clock import benchmark_clock

MS = 1_000_000  # ns


class FakeTime:
    """now_ns / sleep for a RealTimeClock: sleep advances time exactly; `jump` adds a stall."""

    def __init__(self, start: int = 10**12) -> None:
        self.t = start
        self.sleeps: list[float] = []

    def now_ns(self) -> int:
        self.t += 1000  # every look at the clock costs a microsecond, so a spin loop terminates
        return self.t

    def sleep(self, seconds: float) -> None:
        self.sleeps.append(seconds)
        self.t += round(seconds * 1e9)

    def jump(self, ms: float) -> None:
        self.t += round(ms * MS)


def clock(policy: OverrunPolicy | None = None, **kw) -> tuple[RealTimeClock, FakeTime]:
    ft = FakeTime()
    c = RealTimeClock(1e-3, policy=policy or OverrunPolicy.never(), spin=2e-4, now_ns=ft.now_ns, sleep=ft.sleep, **kw)
    return c, ft


def test_on_time_ticks_sleep_then_spin_to_absolute_deadlines():
    c, ft = clock()
    c.start()
    t0 = c.deadline_ns(0)
    ks = [c.tick() for _ in range(5)]
    assert ks == [1, 2, 3, 4, 5]
    assert c.stats.missed == 0 and c.stats.ticks == 5
    # it slept until the spin window before each deadline (a little less than 0.8 ms each)
    assert all(0.7e-3 < s <= 0.8e-3 for s in ft.sleeps)
    # the deadlines are on the absolute grid: tick 5 returned at t0 + 5 ms, not later
    assert 0 <= ft.t - (t0 + 5 * MS) < 2000
    # work inside a tick does not shift the grid
    ft.jump(0.6)
    assert c.tick() == 6 and 0 <= ft.t - (t0 + 6 * MS) < 2000


def test_a_5ms_jump_is_skipped_and_counted_never_run_as_a_burst():
    events = []
    c, ft = clock(on_event=lambda *e: events.append(e))
    c.start()
    for _ in range(10):
        k = c.tick()
    assert k == 10
    ft.jump(5.0)                      # the loop stalls 5 ms inside tick 10 (due again at tick 15)
    k = c.tick()
    assert k == 15                    # ticks 11..14 were missed, 15 runs now
    assert c.stats.missed == 4
    assert c.stats.longest_run == 4
    assert events == [(15, "clock", "missed", "4 tick(s) skipped before tick 15")]
    # and then back on the grid, one tick per call, sleeping again
    n_sleeps = len(ft.sleeps)
    assert [c.tick() for _ in range(3)] == [16, 17, 18]
    assert len(ft.sleeps) == n_sleeps + 3
    assert c.stats.missed == 4
    lat = np.frombuffer(c.stats.lateness_ns, dtype=np.int64)
    assert lat.max() < 1 * MS         # lateness is measured against the tick actually returned


@pytest.mark.parametrize("limit, trips", [(4, True), (5, False)])
def test_a_5ms_jump_escalates_per_the_consecutive_limit(limit, trips):
    c, ft = clock(OverrunPolicy(max_consecutive=limit, window=None))
    c.start()
    for _ in range(3):
        c.tick()
    ft.jump(5.0)
    if trips:
        with pytest.raises(DeadlineTrip, match=r"4 consecutive ticks missed \(limit 4\)") as err:
            c.tick()
        assert isinstance(err.value, SafetyTrip) and isinstance(err.value, ClockError)
        assert err.value.tick == 8
    else:
        assert c.tick() == 8
        assert c.stats.missed == 4


def test_miss_rate_over_a_window_escalates():
    # a stall of J ms right after a tick misses J - 1 ticks; here 25 % over a 100-tick window
    c, ft = clock(OverrunPolicy(max_consecutive=None, window=100, max_rate=0.10))
    c.start()
    with pytest.raises(DeadlineTrip, match=r"missed in the last 100") as err:
        for i in range(1000):
            if i % 3 == 2:
                ft.jump(2.0)   # one tick missed in every four
            c.tick()
    assert c.stats.missed > 10
    assert err.value.tick < 100
    # the same misses under a 50 % limit never trip
    c, ft = clock(OverrunPolicy(max_consecutive=None, window=100, max_rate=0.5))
    c.start()
    for i in range(300):
        if i % 3 == 2:
            ft.jump(2.0)
        c.tick()
    assert c.stats.missed == 100


def test_isolated_misses_reset_the_consecutive_count():
    c, ft = clock(OverrunPolicy(max_consecutive=3, window=None))
    c.start()
    for i in range(50):
        if i % 5 == 0:
            ft.jump(3.0)   # two ticks missed, then on time again
        c.tick()
    assert c.stats.missed == 20 and c.stats.longest_run == 2


def test_misuse_is_loud():
    c, _ = clock()
    with pytest.raises(ClockError, match="before start"):
        c.tick()
    with pytest.raises(ValueError, match="max_consecutive"):
        OverrunPolicy(max_consecutive=0)
    with pytest.raises(ValueError, match="max_rate"):
        OverrunPolicy(max_rate=1.5)


class ScriptedDevice(PacedDAQ):
    """A PacedDAQ whose device ticks come from a script (ticks it 'sent')."""

    def __init__(self, ticks: list[int]) -> None:
        self.ticks = list(ticks)
        self.rate = 1000.0
        self.timeout = 0.01
        self.begun = 0

    def _begin(self, period):
        self.begun += 1

    def _end(self):
        pass

    def _await(self, timeout):
        if not self.ticks:
            return None
        t = self.ticks.pop(0)
        return float(t) / 1000, t

    def _write(self, volts):
        pass


def test_device_clock_follows_the_device_ticks_and_counts_skips():
    dev = ScriptedDevice([100, 101, 102, 106, 107])
    c = DeviceClock(dev, 1e-3, policy=OverrunPolicy(max_consecutive=10, window=None))
    c.start()
    assert dev.begun == 1 and dev.read() == pytest.approx(0.1)
    assert [c.tick() for _ in range(4)] == [1, 2, 6, 7]
    assert c.stats.missed == 3
    with pytest.raises(DeadlineTrip, match="no sample from the device"):
        c.tick()  # the device fell silent: the software side is the watchdog


def test_device_clock_escalates_like_the_software_clock():
    dev = ScriptedDevice([0, 1, 9])
    c = DeviceClock(dev, 1e-3, policy=OverrunPolicy(max_consecutive=5, window=None))
    c.start()
    c.tick()
    with pytest.raises(DeadlineTrip, match="7 consecutive ticks missed"):
        c.tick()


def test_measure_lateness_reports_its_figures():
    m = measure_lateness(0.05, 1000.0)
    assert m["ticks"] >= 1 and m["rate"] == 1000.0
    for key in ("lateness_p50_us", "lateness_p99_us", "lateness_max_us", "missed"):
        assert key in m and np.isfinite(m[key])
    b = benchmark_clock(quick=True)
    assert set(b) >= {"p50_us", "p99_us", "max_us", "overruns", "what"}


def test_measured_lateness_counts_a_stall_from_the_tick_the_loop_asked_for():
    """A 5 ms stall in the work of tick 10: the clock's own lateness stays under a period
    (counted from tick 15's deadline), the due lateness is the 4 ms past tick 11's deadline,
    and it is one overrun with 4 ticks missed."""
    c, ft = clock()
    calls = []

    def work():
        calls.append(1)
        if len(calls) == 11:
            ft.jump(5.0)

    m = measure_lateness(0.05, 1000.0, work=work, clock=c)
    assert m["missed"] == 4 and m["overruns"] == 1
    assert m["lateness_max_us"] < 1000.0
    assert 4000.0 <= m["due_lateness_max_us"] < 4100.0
    assert m["due_lateness_p50_us"] < 10.0  # on-time ticks: the fake clock's microsecond looks


def test_tuning_is_reported_never_fatal_and_undone():
    was = gc.isenabled()
    policy = os.sched_getscheduler(0)
    with realtime_tuning(TuningRequest(gc_freeze=True, fifo=1, dma_latency=0)) as report:
        assert report.ok("gc") and not gc.isenabled()
        for name in ("SCHED_FIFO", "cpu_dma_latency"):
            assert report.results[name].startswith(("ok", "failed"))
        assert len(report.lines()) == 3
    assert gc.isenabled() == was
    assert os.sched_getscheduler(0) == policy
    with realtime_tuning(TuningRequest()) as report:
        assert report.lines() == ["no real-time tuning requested"]
