"""The twin driven by a recording: replay and rerun agree with the twin's own loop, commands are
held at the recorded instants, the input delay is MuJoCo's, the drive's asymmetry and dead zone."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from controllers import make_controller
from srarm_twin.plant.chain import SignalChain
from srarm_twin.experiments.loop import run_loop
from srarm_twin.core.params import load_params
from srarm_twin.plant.chain import HeldSignal
from srarm_twin.fit.playback import prepare_variants, replay, rerun, smooth_state, windows
from srarm_twin.plant.twin import Twin
from srarm_twin.plant.daq import open_twin_daq


@pytest.fixture(scope="module")
def arm():
    return load_params("lab-arm").with_values({"sensor.noise": 0.0})


def _twin_run(params, t_period, u):
    tw = Twin(params, control_period=t_period)
    out = []
    for v in u:
        out.append(tw.angle)
        tw.apply_command(float(v))
        tw.advance()
    return np.array(out)


def _staircase(n, hold, seed=0, first_zero=0):
    u = np.repeat(np.random.default_rng(seed).uniform(-6, 6, n // hold + 1), hold)[:n]
    u[:first_zero] = 0.0
    return u


@pytest.mark.parametrize("period", [1e-3, 2e-3, 5e-3, 1e-2])
def test_replay_equals_the_twin_holding_each_command(arm, period) -> None:
    n = int(2.0 / period)
    u = _staircase(n, 20)
    expected = _twin_run(arm, period, u)
    got = replay([arm], np.arange(n) * period, u, q0=0.0)
    np.testing.assert_allclose(got[0], expected, atol=1e-12)


def test_replay_input_delay_is_mujocos_actuator_delay(arm) -> None:
    # MuJoCo samples a delayed control at RK4's intermediate stages; with Euler the two
    # implementations of a whole-step delay agree exactly
    p = arm.with_values({"sim.integrator": "Euler"})
    u = _staircase(2000, 100, first_zero=100)
    for delay in (0.001, 0.003):
        pd = p.with_values({"amplifier.delay": delay})
        np.testing.assert_allclose(replay([pd], np.arange(2000) * 1e-3, u, q0=0.0)[0],
                                   _twin_run(pd, 1e-3, u), atol=1e-12)


def test_replay_holds_commands_at_irregular_instants(arm) -> None:
    rng = np.random.default_rng(2)
    t = np.concatenate([[0.0], np.sort(rng.uniform(0, 1.2, 120))])
    u = rng.uniform(-5, 5, t.size)
    coarse = replay([arm], t, u, q0=0.0)[0]
    fine = replay([arm.with_values({"sim.timestep": 2e-5})], t, u, q0=0.0)[0]
    # 1 ms against 20 µs physics steps: under one count of the 12-bit potentiometer reading
    assert np.abs(coarse - fine).max() < 2 * np.pi / 4096 and np.abs(fine).max() > 0.03
    # the twin on a 20 µs control grid holding each command from its own instant
    grid = np.arange(0, t[-1], 2e-5)
    held = u[np.searchsorted(t, grid + 1e-12, side="right") - 1]
    truth = _twin_run(arm.with_values({"sim.timestep": 2e-5}), 2e-5, held)
    np.testing.assert_allclose(fine, np.interp(t, grid, truth), atol=5e-4)  # the grid delays each switch by < 20 µs


def test_held_average_is_the_integral_of_the_held_signal() -> None:
    t = np.array([0.0, 0.3, 0.35, 1.0])
    v = np.array([[1.0, -2.0, 4.0, 0.5]])
    held = HeldSignal(t, v)
    fine = np.arange(-0.5, 1.5, 1e-5)
    value = v[0][np.clip(np.searchsorted(t, fine, side="right") - 1, 0, 3)]
    for start, d in ((0.25, 0.0), (0.31, 0.02), (0.0, 0.1), (0.9, 0.2)):
        sel = (fine >= start - d) & (fine < start - d + 0.1)
        assert held.average(np.array([start]), 0.1, d)[0, 0] == pytest.approx(value[sel].mean(), abs=1e-3)
    assert held.average(np.array([0.3]), 0.05)[0, 0] == -2.0  # inside one hold: exactly the value


def test_rerun_equals_run_loop_bit_for_bit() -> None:
    p = load_params("lab-arm")  # sensor noise and 12-bit converters on
    period, n = 1e-3, 3000
    refs = np.where((np.arange(n) * period) % 2 < 1, 3.0, -3.0)
    daq = open_twin_daq(p, period)
    rows = []

    class Rec:
        def record(self, k, r, y, u, state, truth):
            rows.append((y, u, truth["q"]))

        def stopped(self, *a):
            pass

    with daq:
        run_loop(make_controller("afir", None, dt=period), daq, daq.native_clock(period), refs, recorder=Rec())
    y, u, q = map(np.array, zip(*rows))
    res = rerun([p, p], refs / p.sensor.volts_per_rad, period=period,
                controller=lambda b: make_controller("afir", None, dt=period, batch=b))
    assert np.array_equal(res.command[1], u) and np.array_equal(res.measurement[0], y)
    assert np.array_equal(res.angle[0], q)


@pytest.mark.parametrize("preset, name, cfg", [
    ("lab-arm", "afir", None),
    ("gkeiel-servo", f"{Path(__file__).resolve().parents[1] / 'examples/rigs/gkeiel.py'}:GkeielPID",
     {"kp": 30.0, "ki": 20.0, "kd": 0.5}),
])
def test_rerun_of_one_variant_on_the_scalar_twin_is_the_batch_of_one(preset, name, cfg) -> None:
    # a factory and one variant run on Twin + a single-copy controller: the same numbers as a
    # batch of one on BatchTwin (noise, ADC, delay, a start off rest and a per-tick input included)
    p = load_params(preset).with_values({"sensor.noise": 0.002, "amplifier.delay": 0.0013})
    period, n = 2e-3, 1500
    ref = 0.8 * np.sign(np.sin(2 * np.pi * 0.7 * np.arange(n) * period))
    kw = dict(period=period, q0=0.1, qd0=-0.3)
    scalar = rerun([p], ref, controller=lambda b: make_controller(name, cfg, dt=period, batch=b), **kw)
    batch = rerun([p], ref, controller=make_controller(name, cfg, dt=period, batch=1), **kw)
    assert np.abs(scalar.command).max() > 0.5                   # the loop acts
    for field in ("angle", "measurement", "command"):
        np.testing.assert_array_equal(getattr(scalar, field), getattr(batch, field), err_msg=field)


def test_recordings_rerun_together_equal_each_rerun_alone() -> None:
    # calibration reruns a batch of variants for every recording of one controller at once: each
    # recording's rows must be its own rerun bit for bit, a shorter one held past its end included
    from benchmarks.calibrate import twin_recordings
    from srarm_twin.fit.compare import CompareConfig, predict, predict_reruns

    p = load_params("gkeiel-servo").with_values({"sensor.noise": 0.002, "amplifier.delay": 0.0013})
    recs = twin_recordings(p, [0.6, 0.9], seed=4)
    variants = [p, p.with_values({"amplifier.gain": 1.3, "sensor.seed": 9})]
    cfg = CompareConfig(mode="rerun")
    together = predict_reruns(recs, cfg, variants)
    for rec, got in zip(recs, together):
        alone = predict(rec, p, cfg, variants=variants)
        assert got["angle"].shape == (2, len(rec.time)) and np.ptp(got["command"]) > 0.5
        for field in ("angle", "command", "measured"):
            np.testing.assert_array_equal(got[field], alone[field], err_msg=field)


def test_rerun_refuses_a_wrong_controller_rate(arm) -> None:
    with pytest.raises(ValueError, match="must equal the rerun period"):
        rerun([arm], np.zeros(10), period=2e-3, controller=make_controller("pid", None, dt=1e-3, batch=1))


def test_windows_restarted_from_the_true_state_reproduce_the_replay(arm) -> None:
    n = 3000
    t = np.arange(n) * 1e-3
    u = _staircase(n, 150)
    full = replay([arm], t, u, q0=0.0)[0]
    segs = windows(t, 0.5)
    assert segs[0] == (0, 500) and segs[-1][1] == n and len(segs) == 6
    vel = np.gradient(full, t)
    starts = [a for a, _ in segs]
    win = replay([arm], t, u, q0=full[starts], qd0=vel[starts], segments=segs)[0]
    assert np.abs(win - full).max() < 5e-3 * np.abs(full).max()


def test_smooth_velocity_of_a_quantised_ramp() -> None:
    t = np.arange(0, 4, 2e-3)
    angle = np.round(1.5 * t / 0.0614) * 0.0614   # 1.5 rad/s through 3.5 degree steps
    v = smooth_state(t, angle, window=0.3)[1]
    assert np.abs(v[200:-200] - 1.5).max() < 0.1


def test_variants_must_share_a_layout(arm) -> None:
    with pytest.raises(ValueError, match="layout"):
        prepare_variants([arm, arm.with_values({"motor.inductance": 1e-3})])


def test_direction_asymmetric_gain_and_dead_zone() -> None:
    base = load_params("lab-arm")
    p = base.with_values({"amplifier.gain_negative": 0.6, "amplifier.deadband": 0.5, "daq.dac_bits": 0})
    ch = SignalChain(p)
    assert ch.command_to_ctrl(2.0) == pytest.approx(1.2 * 1.5)
    assert ch.command_to_ctrl(-2.0) == pytest.approx(-0.6 * 1.5)
    assert ch.command_to_ctrl(0.3) == 0.0 and ch.command_to_ctrl(-0.4) == 0.0
    np.testing.assert_allclose(ch.command_to_ctrl(np.array([2.0, -2.0, 0.3])), [1.8, -0.9, 0.0])
    neutral = SignalChain(base.with_values({"daq.dac_bits": 0}))
    assert neutral.command_to_ctrl(-2.0) == pytest.approx(-2.4)  # defaults: symmetric, no dead zone
    with pytest.raises(ValueError, match="gain_negative"):
        base.with_values({"amplifier.gain_negative": -1.0})
    # a dead zone the size of the command stops the arm (stiction-like), in the twin and in replay
    t = np.arange(1000) * 1e-3
    dead = base.with_values({"amplifier.deadband": 3.0, "joint.frictionloss": 0.0})
    assert np.abs(replay([dead], t, np.full(1000, 2.9), q0=0.0)).max() < 1e-9
    assert np.abs(_twin_run(dead, 1e-3, np.full(1000, 2.9))).max() < 1e-9


@pytest.mark.parametrize("delay", [0.002, 0.0035])
def test_rerun_input_delay_matches_the_loop_and_the_replay(delay) -> None:
    # whole steps: run_loop on a twin with MuJoCo's actuator delay (Euler: exact); any delay:
    # the closed loop's commands replayed open loop give the same angles
    p = load_params("lab-arm").with_values({"sensor.noise": 0.0, "sim.integrator": "Euler",
                                             "sim.timestep": 5e-4, "amplifier.delay": delay})
    period, n = 1e-3, 2000
    refs = np.where((np.arange(n) * period) % 1 < 0.5, 2.0, -2.0)
    res = rerun([p], refs / p.sensor.volts_per_rad, period=period,
                controller=lambda b: make_controller("pid", None, dt=period, batch=b))
    again = replay([p], res.time, res.command[0], q0=0.0)[0]
    np.testing.assert_allclose(again, res.angle[0], atol=1e-12)
    if delay == 0.002:
        daq = open_twin_daq(p, period)
        rows = []

        class Rec:
            def record(self, k, r, y, u, state, truth):
                rows.append(truth["q"])

            def stopped(self, *a):
                pass

        with daq:
            run_loop(make_controller("pid", None, dt=period), daq, daq.native_clock(period), refs, recorder=Rec())
        np.testing.assert_allclose(res.angle[0], rows, atol=1e-12)
