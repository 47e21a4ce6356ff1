"""The twin's fast paths change nothing: reused forward dynamics, block noise draws, vectorised truth."""

from __future__ import annotations

import numpy as np
import pytest

from srarm_twin.core.params import load_params
from srarm_twin.plant.twin import BatchTwin, Twin


@pytest.mark.parametrize("preset,extra", [("thesis-square", {}), ("lab-arm", {}),
                                          ("lab-arm", {"sim.integrator": "RK4", "gear.backlash": 0.02}),
                                          ("lab-arm", {"sim.integrator": "Euler", "motor.inductance": 1e-3})])
def test_truth_between_steps_leaves_the_trajectory_bit_for_bit(preset, extra):
    params = load_params(preset).with_values(extra)
    plain, probed = Twin(params), Twin(params)
    commands = np.random.default_rng(1).uniform(-10, 10, 400)
    for u in commands:
        for twin in (plain, probed):
            twin.apply_command(float(u))
        probed.truth()  # runs mj_forward; the next advance reuses it
        for twin in (plain, probed):
            twin.advance()
    assert np.array_equal(plain.data.qpos, probed.data.qpos)
    assert np.array_equal(plain.data.qvel, probed.data.qvel)
    assert np.array_equal(plain.data.act, probed.data.act)


def test_batch_truth_and_noise_equal_single_twins():
    base = load_params("lab-arm").with_values({"sensor.noise": 0.01})
    variants = [base, base.with_values({"sensor.seed": 7, "link.mass": 0.2}),
                base.with_values({"sensor.noise": 0.0, "amplifier.mode": "current", "amplifier.gain": 0.5})]
    batch = BatchTwin(variants, control_period=1e-3)
    singles = [Twin(p) for p in variants]
    commands = np.random.default_rng(2).uniform(-3, 3, (1500, len(variants)))
    assert_in_lockstep(batch, singles, commands)


@pytest.mark.parametrize("extra", [{"gear.backlash": 0.02}, {"motor.torque_limit": 0.01}])
def test_batch_with_input_delays_equals_single_twins(extra):
    """The scalar path (Twin) and the batch path (BatchTwin) of the one plant agree bit for bit
    with per-variant input delays (whole ticks, fractions, within a substep) and with extra effects."""
    base = load_params("lab-arm").with_values({"sim.timestep": 2.5e-4, **extra})
    variants = [base.with_values({"amplifier.delay": d}) for d in (0.0, 0.001, 0.0023, 0.0001)]
    batch = BatchTwin(variants, control_period=1e-3)
    singles = [Twin(p, control_period=1e-3) for p in variants]
    assert_in_lockstep(batch, singles, np.random.default_rng(3).uniform(-6, 6, (600, len(variants))))


def test_a_batch_of_every_chain_stage_mixed_equals_single_twins():
    """One BatchTwin holding a potentiometer and a wrapped encoder, mid-tread and mid-riser
    converters, linear, current-mode and PWM drives (braking and coasting), a dead zone and an
    asymmetric gain, input delays on and off the tick and substep grids, and noise: each variant
    reads, drives and reports the truth of its own Twin, bit for bit, every tick."""
    base = load_params("lab-arm").with_values({"sim.timestep": 2.5e-4, "sensor.noise": 0.01})
    pwm = {"amplifier.mode": "pwm", "amplifier.supply": 12.0, "amplifier.pwm_counts": 255, "amplifier.rail": None}
    variants = [
        base,
        base.with_values({"sensor.kind": "encoder", "sensor.cpr": 64, "sensor.wrap": 256, "sensor.seed": 3,
                          "amplifier.delay": 0.0013}),
        base.with_values({**pwm, "daq.transfer": "mid-riser", "daq.adc_bits": 8, "amplifier.delay": 0.00025}),
        base.with_values({**pwm, "amplifier.off_phase": "coast", "amplifier.pwm_counts": 0, "amplifier.delay": 0.001,
                          "sensor.noise": 0.0}),
        base.with_values({"amplifier.mode": "current", "amplifier.gain": 0.5, "amplifier.gain_negative": 0.3,
                          "amplifier.deadband": 0.4}),
        base.with_values({**pwm, "amplifier.off_phase": "coast"}),
    ]
    batch = BatchTwin(variants, control_period=1e-3)
    singles = [Twin(p, control_period=1e-3) for p in variants]
    assert batch._chain.coasts and len({s.chain.encoder for s in singles}) == 2
    assert_in_lockstep(batch, singles, np.random.default_rng(5).uniform(-8, 8, (400, len(variants))))
    assert batch.angle.tolist() == [s.angle for s in singles] and np.ptp(batch.angle) > 0


def test_delay_line_is_the_held_signal_delayed_and_averaged():
    """DelayLine's closed form equals HeldSignal.average (the playback's integral) of the same
    held commands, for delays on and off the tick and substep grids."""
    from srarm_twin.plant.chain import DelayLine, HeldSignal

    period, nsub = 1e-3, 4
    delays = np.array([0.0, 0.00025, 0.001, 0.0013, 0.0037])
    line = DelayLine(delays, period, nsub, before=np.zeros(delays.size))
    ctrl = np.random.default_rng(4).uniform(-1, 1, (50, delays.size))
    blocks = [line.write(c) for c in ctrl[:1]]
    for c in ctrl[1:]:
        line.tick()
        blocks.append(line.write(c))
    held = HeldSignal(np.arange(50) * period, ctrl.T, before=np.zeros(delays.size))
    starts = (np.arange(50)[:, None] * period + np.arange(nsub)[None, :] * period / nsub).ravel()
    expected = held.average(starts, period / nsub, delays).reshape(delays.size, 50, nsub)
    np.testing.assert_allclose(np.stack(blocks, axis=1), expected, rtol=0, atol=1e-12)


def assert_in_lockstep(batch, singles, commands):
    """Drive a BatchTwin and its Twins with commands (ticks, B): the same readings and ground
    truth, bit for bit, every tick."""
    for u in commands:
        assert np.array_equal(batch.measure(), [t.measure() for t in singles])
        batch.apply_command(u)
        for t, ui in zip(singles, u):
            t.apply_command(float(ui))
        truth = batch.truth()
        for i, t in enumerate(singles):
            assert {k: float(v[i]) for k, v in truth.items()} == t.truth()
        batch.advance()
        for t in singles:
            t.advance()
