"""The safety supervisor, the e-stop and the loop's 0 V on every way out, with scripted DAQs."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from hardware import DAQ, EStop, SafetyLimits, SafetySupervisor, SafetyTrip, StepClock, VoltageRange
from srarm_twin.experiments.loop import run_loop

FS = VoltageRange(-10.0, 10.0)


class ScriptedDAQ(DAQ):
    """Reads from a script (last value repeated), records every write."""

    def __init__(self, readings) -> None:
        self.readings = list(readings)
        self.writes: list[float] = []
        self.output_range = FS
        self.input_range = FS

    def _read(self):
        return self.readings.pop(0) if len(self.readings) > 1 else self.readings[0]

    def _write(self, volts):
        self.writes.append(float(volts))


class Const:
    """A controller commanding a constant; `fail_at` raises inside step, `hook` runs at a tick."""

    def __init__(self, value=1.0, *, fail_at=None, hook=None) -> None:
        self.dt, self.value, self.fail_at, self.hook, self.k = 1e-3, value, fail_at, hook, 0
        self.state = {}

    def step(self, r, y):
        if self.fail_at is not None and self.k == self.fail_at:
            raise ZeroDivisionError("controller bug")
        if self.hook is not None:
            self.hook(self.k)
        self.k += 1
        return self.value


def sup(**limits) -> tuple[SafetySupervisor, list]:
    events: list = []
    return SafetySupervisor(SafetyLimits(output_range=FS, **limits), period=1e-3,
                            on_event=lambda *e: events.append(e)), events


# -- commands -------------------------------------------------------------------------------------
def test_clamp_scalar_and_batch():
    s, events = sup()
    assert s.filter_command(0, 12.0) == 10.0
    assert s.filter_command(1, -3.0) == -3.0
    np.testing.assert_array_equal(s.filter_command(2, np.array([-20.0, 0.5, 11.0])), [-10.0, 0.5, 10.0])
    assert s.clamped == 2
    assert [e[2] for e in events] == ["command clamped"]  # reported once, counted after
    with pytest.raises(SafetyTrip, match="NaN"):
        s.filter_command(3, float("nan"))


def test_slew_limit_scalar_batch_and_across_skipped_ticks():
    s, _ = sup(slew=50.0)              # 0.05 V per 1 ms tick
    assert s.filter_command(0, 4.0) == pytest.approx(0.05)   # from 0 V before the first command
    assert s.filter_command(1, 4.0) == pytest.approx(0.10)
    assert s.filter_command(4, 4.0) == pytest.approx(0.25)   # three ticks later: three steps
    assert s.filter_command(5, 0.2) == pytest.approx(0.2)
    b, _ = sup(slew=50.0)
    out = b.filter_command(0, np.array([1.0, -1.0, 0.01]))
    np.testing.assert_allclose(out, [0.05, -0.05, 0.01])
    np.testing.assert_allclose(b.filter_command(1, np.array([1.0, -1.0, 0.01])), [0.10, -0.10, 0.01])
    assert b.slew_limited == 2


# -- measurements ---------------------------------------------------------------------------------
@pytest.mark.parametrize("limits, readings, match", [
    ({"soft_limits": (-8.0, 8.0)}, [0.0, 7.9, 8.1], "soft angle limit"),
    ({}, [0.0, float("nan")], "not finite"),
    ({"input_range": FS}, [0.0, 10.5], "out of range"),
    ({"input_range": FS, "stuck_ticks": 5}, [0.0] + [9.999] * 5, "stuck at a rail"),
    ({"max_rate": 2000.0}, [0.0, 1.0, 3.5], "implausible sensor jump"),
])
def test_implausible_or_unsafe_readings_trip(limits, readings, match):
    s, events = sup(**limits)
    with pytest.raises(SafetyTrip, match=match) as err:
        for k, y in enumerate(readings):
            s.check_measurement(k, y)
    assert err.value.tick == len(readings) - 1
    assert events[-1][1:3] == ("trip", err.value.reason)


def test_jump_limit_scales_with_skipped_ticks_and_batches():
    s, _ = sup(max_rate=2000.0)
    s.check_measurement(0, 0.0)
    s.check_measurement(3, 5.0)        # 5 V in 3 ticks is within 2 V/tick
    b, _ = sup(max_rate=2000.0, soft_limits=(-8, 8))
    b.check_measurement(0, np.zeros(3))
    with pytest.raises(SafetyTrip, match="soft angle"):
        b.check_measurement(1, np.array([0.0, 8.5, 0.0]))


def test_deadline_watchdog_on_an_injected_clock():
    now = [0.0]
    s = SafetySupervisor(SafetyLimits(output_range=FS, watchdog=0.05), period=1e-3, now=lambda: now[0])
    for k in range(3):
        now[0] += 0.001
        s.check_measurement(k, 0.0)
    now[0] += 0.2
    with pytest.raises(SafetyTrip, match=r"deadline watchdog.*200\.\d ms"):
        s.check_measurement(3, 0.0)


# -- the loop's 0 V paths -------------------------------------------------------------------------
def run(controller, daq, n=50, **kw):
    return run_loop(controller, daq, StepClock(1e-3), np.zeros(n), **kw)


def test_zero_volts_before_enabling_and_at_the_end():
    daq = ScriptedDAQ([0.0])
    result = run(Const(2.0), daq)
    assert result.completed
    assert daq.writes[0] == 0.0 and daq.writes[1] == 2.0 and daq.writes[-1] == 0.0


def test_soft_limit_trip_through_the_loop_stops_at_zero_volts():
    daq = ScriptedDAQ([0.0] * 10 + [9.0])
    s, events = sup(soft_limits=(-8.0, 8.0))
    result = run(Const(2.0), daq, safety=s)
    assert result.reason == "safety" and "soft angle limit" in result.detail and result.ticks == 10
    assert daq.writes[-1] == 0.0
    assert events[-1][0] == 10 and events[-1][1] == "trip"


def test_exception_in_the_controller_leaves_zero_volts():
    daq = ScriptedDAQ([0.0])
    with pytest.raises(ZeroDivisionError):
        run(Const(3.0, fail_at=7), daq)
    assert daq.writes[-1] == 0.0 and 3.0 in daq.writes


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_sigint_and_sigterm_stop_cleanly_at_zero_volts(signum):
    daq = ScriptedDAQ([0.0])
    result = run(Const(1.5, hook=lambda k: k == 20 and os.kill(os.getpid(), signum)), daq, n=1000)
    assert result.reason == "interrupted" and signal.Signals(signum).name in result.detail
    assert result.ticks < 1000 and daq.writes[-1] == 0.0


def test_estop_signal_trips_at_the_next_tick():
    daq = ScriptedDAQ([0.0])
    estop = EStop()
    s = SafetySupervisor(SafetyLimits(output_range=FS), period=1e-3, estop=estop)
    with estop.armed(signals=(signal.SIGUSR1,), keys=None):
        result = run(Const(1.0, hook=lambda k: k == 30 and os.kill(os.getpid(), signal.SIGUSR1)), daq, n=1000,
                     safety=s)
    assert result.reason == "safety" and "e-stop by signal SIGUSR1" in result.detail
    assert result.ticks == 31 and daq.writes[-1] == 0.0
    assert signal.getsignal(signal.SIGUSR1) == signal.SIG_DFL  # handler restored


def test_estop_key_in_a_terminal():
    master, slave = os.openpty()
    estop = EStop()
    with open(slave, "rb", buffering=0, closefd=False) as tty_in:
        with estop.armed(signals=(), keys="e", stream=tty_in):
            os.write(master, b"x")
            time.sleep(0.3)
            assert not estop.triggered
            os.write(master, b"e")
            for _ in range(50):
                if estop.triggered:
                    break
                time.sleep(0.05)
    os.close(master)
    os.close(slave)
    assert estop.triggered == "e-stop by key 'e'"


def test_limits_are_validated():
    with pytest.raises(ValueError, match="soft limits"):
        SafetyLimits(soft_limits=(5.0, -5.0))
    with pytest.raises(ValueError, match="slew"):
        SafetyLimits(slew=0.0)
    hw = SafetyLimits.for_hardware(FS, FS, soft_limits=(-9, 9))
    assert hw.slew == 50.0 and hw.watchdog == 0.05 and hw.soft_limits == (-9.0, 9.0)


# -- the float fast path ------------------------------------------------------------------------
def _drive(supervisor, readings, commands, ticks, as_array):
    """Feed a supervisor tick by tick; (outputs, (tick, reason) of the trip or None)."""
    wrap = (lambda v: np.full(3, v)) if as_array else (lambda v: v)
    outputs = []
    for k, y, u in zip(ticks, readings, commands):
        try:
            supervisor.check_measurement(k, wrap(y))
            out = supervisor.filter_command(k, wrap(u))
        except SafetyTrip as trip:
            return outputs, (trip.tick, trip.reason)
        outputs.append(out if not as_array else out[0])
        if as_array:
            assert np.all(out == out[0])
    return outputs, None


@pytest.mark.parametrize("seed", range(12))
def test_scalar_and_batch_paths_agree_bit_for_bit_including_trips(seed):
    """The plain-float path of check_measurement/filter_command against the (B,) numpy path on
    the same random readings and commands: the same outputs (bit for bit), counts, events and
    trips (tick and reason). Readings wander near the rails and jump now and then; commands
    overshoot the range and step faster than the slew limit; ticks skip sometimes."""
    rng = np.random.default_rng(seed)
    n = 600
    y = 9.995 * np.sin(np.cumsum(rng.normal(0.01, 0.01, n)) + rng.uniform(0, 6)) + rng.normal(0, 0.003, n)
    hazard = rng.integers(n // 3, n)
    kind = seed % 5           # 0: NaN, 1: out of range, 2: a jump, 3: beyond the soft limit, 4: rails only
    if kind == 0:
        y[hazard] = np.nan
    elif kind == 1:
        y[hazard] = -10.3
    elif kind == 2:
        y[hazard:] += 2.5 * np.sign(-y[hazard])
    u = rng.normal(0, 8, n)
    ticks = np.cumsum(rng.choice([1, 1, 1, 2, 5], n))
    limits = dict(slew=float(rng.choice([50.0, 5000.0])), soft_limits=(-9.0, 9.0) if kind == 3 else None,
                  input_range=FS, stuck_ticks=int(rng.integers(3, 40)), max_rate=2000.0, watchdog=None)
    (a, ea), (b, eb) = sup(**limits), sup(**limits)
    out_a, trip_a = _drive(a, y.tolist(), u.tolist(), ticks.tolist(), as_array=False)
    out_b, trip_b = _drive(b, y.tolist(), u.tolist(), ticks.tolist(), as_array=True)
    assert all(type(v) is float for v in out_a)                  # the fast path ran
    assert out_a == [float(v) for v in out_b]
    assert trip_a == trip_b
    assert a.counts() == b.counts()
    assert [e[:3] for e in ea] == [e[:3] for e in eb]


def test_float_fast_path_trips_like_the_array_path_on_each_check():
    cases = [(dict(input_range=FS), [1.0, float("inf")], "not finite"),
             (dict(input_range=FS), [1.0, -10.2], "out of range"),
             (dict(input_range=FS, stuck_ticks=3), [9.99, 9.99, 9.99], "stuck at a rail"),
             (dict(soft_limits=(-1.0, 1.0)), [0.5, 1.5], "soft angle limit"),
             (dict(max_rate=1000.0), [0.0, 0.9, 2.1], "implausible sensor jump")]
    for limits, readings, match in cases:
        for wrap in (float, lambda v: np.array([v])):
            s, _ = sup(**limits)
            with pytest.raises(SafetyTrip, match=match):
                for k, v in enumerate(readings):
                    s.check_measurement(k, wrap(v))


def test_the_float_path_never_imports_numba_and_the_array_path_clamps_and_trips_like_it():
    """A bench's per-tick path (floats) leaves numba unimported; the (B,) path (compiled) then
    gives the float path's commands, clamp count, first-clamp event and refusal."""
    script = """
import sys
from hardware import SafetyStage
s = SafetyStage()
s.check_measurement(0, 1.0); s.filter_command(0, 12.0)
print("numba" in sys.modules)
"""
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["False"]
    from hardware import SafetyStage
    commands = [0.5, 11.0, -10.5, 3.0, -20.0, 999.0, 1000.5, float("nan")]
    (fa, ea), (fb, eb) = ([], []), ([], [])
    a, b = SafetyStage(on_event=lambda *e: ea.append(e)), SafetyStage(on_event=lambda *e: eb.append(e))
    for k, u in enumerate(commands):
        for stage, out, wrap in ((a, fa, float), (b, fb, lambda v: np.array([0.0, v, -1.0]))):
            try:
                stage.check_measurement(k, wrap(u))
                out.append(stage.filter_command(k, wrap(u)))
            except SafetyTrip as trip:
                out.append((trip.tick, trip.reason))
    assert [v if isinstance(v, tuple) else v[1] for v in fb] == fa
    assert fa == [0.5, 10.0, -10.0, 3.0, -10.0, 10.0, (6, "controller command is absurd"),
                  (7, "sensor reading is not finite")]
    assert a.counts() == b.counts() == {"clamped": 4, "trips": 2}
    assert [e[:3] for e in ea] == [e[:3] for e in eb] == [(1, "safety", "command clamped"),
                                                          (6, "trip", "controller command is absurd"),
                                                          (7, "trip", "sensor reading is not finite")]


def test_default_soft_limits_stop_short_of_the_stops_in_sensor_volts_of_either_sign():
    from hardware import SOFT_LIMITS_FROM_PARAMS, default_soft_limits, soft_limits_volts

    assert default_soft_limits((-3.0, 2.0)) == pytest.approx((-2.7, 1.8))
    assert default_soft_limits(None) == pytest.approx((-0.9 * np.pi, 0.9 * np.pi))   # the potentiometer's span
    # a sensor wired the other way round (negative scale) and offset: the volts still come out (low, high)
    lo, hi = soft_limits_volts(SOFT_LIMITS_FROM_PARAMS, (-3.0, 2.0), -2.0, 0.5)
    assert (lo, hi) == pytest.approx((-2.0 * 1.8 + 0.5, -2.0 * -2.7 + 0.5))
    assert soft_limits_volts((-1.0, 1.0), (-3.0, 2.0), -2.0, 0.5) == (-1.0, 1.0)
    assert soft_limits_volts(None, (-3.0, 2.0), 1.0) is None
    with pytest.raises(ValueError, match=r"inside the hard stops of rig: \[-3, 2\] rad = \[-3.5, 6.5\] V"):
        soft_limits_volts((-4.0, 1.0), (-3.0, 2.0), -2.0, 0.5, plant="rig")
    with pytest.raises(ValueError, match=r"sensor's ±π span \(no hard stops\)"):
        soft_limits_volts((-10.5, 1.0), None, 10 / np.pi)
