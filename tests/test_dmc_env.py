"""The dm_control environment of the twin: dm_env's own contract checks, and the same twin
as `srarm-twin run` (angle from the run's log), MuJoCo's dcmotor and `Twin` tick for tick."""

from __future__ import annotations

import math
import unittest

import mujoco
import numpy as np
import pytest
from dm_env import specs, test_utils

from controllers import make_controller
from srarm_twin.envs.dmc import OBSERVATIONS, SRArmPhysics, Tracking, TrackingConfig, make_env
from srarm_twin.experiments.experiment import RunConfig, run_experiment
from srarm_twin.core.params import load_params
from srarm_twin.logs.reader import load_run
from srarm_twin.core.scenarios import scenario
from srarm_twin.plant.twin import Twin


class DmEnvContract(test_utils.EnvironmentTestMixin, unittest.TestCase):
    """dm_env.test_utils: reset/step contract, specs, FIRST after LAST (10-tick episodes)."""

    def make_object_under_test(self):
        return make_env("step", preset="lab-arm", duration=0.01, seed=1)

    def make_action_sequence(self):
        for k in range(25):  # more than one 10-tick episode: LAST, then FIRST
            yield np.array([(-1.0) ** k * 3.0])


def test_specs_and_timesteps():
    env = make_env("square", preset="thesis-square", duration=0.05)
    spec = env.action_spec()
    assert isinstance(spec, specs.BoundedArray)
    assert spec.shape == (1,) and spec.dtype == np.float64
    assert float(spec.minimum) == -10.0 and float(spec.maximum) == 10.0
    obs_spec = env.observation_spec()
    assert tuple(obs_spec) == OBSERVATIONS
    ts = env.reset()
    for name, value in ts.observation.items():
        obs_spec[name].validate(value)
    assert env.control_timestep() == pytest.approx(1e-3)
    assert env.physics.timestep() == pytest.approx(1e-3)


def test_episode_length_and_tick_order():
    """reset() shows r(0); step(u(k)) returns state k+1 with r(k+1); LAST after n ticks."""
    env = make_env("square", preset="thesis-square", duration=0.02)
    refs = scenario("square").reference(np.arange(21) * 1e-3)
    ts = env.reset()
    assert ts.first() and ts.observation["reference"][0] == refs[0]
    assert ts.observation["angle"][0] == 0.0
    steps = 0
    while not ts.last():
        ts = env.step([1.0])
        steps += 1
        assert ts.observation["reference"][0] == refs[steps]
        assert ts.observation["error"][0] == refs[steps] - ts.observation["measurement"][0]
        assert 0.0 <= ts.reward <= 1.0
    assert steps == 20 and ts.discount == 1.0
    assert env.physics.data.time == pytest.approx(0.02)


def test_afir_episode_matches_srarm_twin_run(tmp_path):
    """The docstring's AFIR loop equals `srarm-twin run` of the same scenario and seed."""
    env = make_env("square", preset="thesis-square", duration=5.0, seed=0)
    ctl = make_controller("afir", {"seed": 0}, dt=env.control_timestep())
    ts = env.reset()
    angles = [ts.observation["angle"][0]]
    while not ts.last():
        obs = ts.observation
        u = ctl.step(float(obs["reference"][0]), float(obs["measurement"][0]))
        ts = env.step([u])
        angles.append(ts.observation["angle"][0])

    out = run_experiment(RunConfig(scenario="square", params="thesis-square", duration=5.0, seed=0,
                                   out=tmp_path / "run", plots=False))
    q = load_run(out.log_path)["/srarm/twin"]["q"]
    assert len(q) == 5000 and len(angles) == 5001  # the log has states 0..n-1; the env also n
    assert np.max(np.abs(np.array(angles[:5000]) - q)) <= 1e-9
    assert np.max(np.abs(q)) > 1.0  # the arm really moved (±4 V ≈ ±1.26 rad)


def test_same_twin_as_twin_with_noise_and_quantisation():
    """lab-arm (12-bit DAC/ADC, sensor noise, friction, limits): measurements and angles equal
    a `Twin` driven by the same commands, bit for bit."""
    env = make_env("step", preset="lab-arm", duration=0.3, seed=7)
    twin = Twin(load_params("lab-arm").with_values({"sensor.seed": 7}), control_period=1e-3)
    ts = env.reset()
    for u in np.linspace(-4.0, 6.0, 300):
        assert ts.observation["measurement"][0] == twin.measure()
        assert ts.observation["angle"][0] == twin.angle
        twin.apply_command(float(u))
        twin.advance()
        ts = env.step([u])
    assert ts.last()


def test_current_is_mujocos_dcmotor_current():
    """current() from the terminal law equals MuJoCo's own dcmotor force / Kt."""
    env = make_env("step", preset="lab-arm", duration=0.2)
    physics = env.physics
    env.reset()
    for _ in range(100):
        env.step([5.0])
    mujoco.mj_forward(physics.model.ptr, physics.data.ptr)
    kt = physics.params.motor.kt
    assert physics.current() == pytest.approx(physics.data.actuator_force[0] / kt, rel=1e-12)
    assert physics.angular_velocity() == physics.named.data.qvel["hinge"][0]
    assert physics.angle() == physics.named.data.qpos["hinge"][0]


def test_action_clamped_to_output_range_and_nan_refused():
    a, b = make_env("step", preset="thesis-square", duration=0.05), make_env("step", preset="thesis-square",
                                                                              duration=0.05)
    a.reset(), b.reset()
    for _ in range(10):
        ta, tb = a.step([50.0]), b.step(np.array([10.0]))
    assert ta.observation["angle"][0] == tb.observation["angle"][0]
    with pytest.raises(ValueError, match="finite"):
        a.step([math.nan])
    with pytest.raises(ValueError, match="shape"):
        a.step([1.0, 2.0])


def test_render_front_camera():
    env = make_env("square", preset="thesis-square", duration=0.01)
    env.reset()
    image = env.physics.render(48, 64, camera_id="front")
    assert image.shape == (48, 64, 3) and image.dtype == np.uint8
    assert image.std() > 1.0  # not a blank frame


def test_task_and_config_validation():
    with pytest.raises(ValueError, match="non-empty finite"):
        Tracking(np.array([]), 0.0)
    with pytest.raises(ValueError, match="low < high"):
        Tracking(np.zeros(3), 0.0, output_range=(1.0, -1.0))
    with pytest.raises(ValueError, match="tolerance"):
        TrackingConfig(tolerance=-1.0)
    physics = SRArmPhysics.from_params(load_params("thesis-square"))
    assert physics.angle() == 0.0 and physics.copy().angle() == 0.0


def test_current_with_a_torque_limit_equals_the_twins_and_mujocos():
    """With motor.torque_limit active the env's current is the twin's and MuJoCo's dcmotor's
    (force / Kt), saturated at torque_limit / K (issue 13: it used to ignore the limit)."""
    params = load_params("lab-arm").with_values({"motor.torque_limit": 0.005, "sensor.noise": 0.0})
    physics = SRArmPhysics.from_params(params, 1e-3)
    twin = Twin(params, control_period=1e-3)
    physics.twin.reset()
    limit = 0.005 / params.motor.k
    saturated = 0
    for u in np.concatenate([np.full(50, 8.0), np.full(50, -8.0), np.linspace(-1, 1, 50)]):
        physics.apply_command(float(u))
        twin.apply_command(float(u))
        i_env, i_twin = physics.current(), twin.truth()["current"]
        assert i_env == i_twin
        assert i_env == pytest.approx(physics.data.actuator_force[0] / params.motor.kt, rel=1e-9, abs=1e-12)
        saturated += abs(i_env) == pytest.approx(limit, rel=1e-12)
        physics.step(1)
        twin.advance()
    assert saturated >= 50
