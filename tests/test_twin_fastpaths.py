"""The twin's fast paths change nothing: reused forward dynamics, block noise draws, vectorised truth."""

from __future__ import annotations

import numpy as np
import pytest

from srarm_twin.params import load_params
from srarm_twin.twin import BatchTwin, Twin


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
    for u in commands:
        y = batch.measure()
        assert np.array_equal(y, [t.measure() for t in singles])
        batch.apply_command(u)
        for t, ui in zip(singles, u):
            t.apply_command(float(ui))
        truth = batch.truth()
        for i, t in enumerate(singles):
            assert {k: float(v[i]) for k, v in truth.items()} == t.truth()
        batch.advance()
        for t in singles:
            t.advance()
