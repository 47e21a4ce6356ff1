"""The twin as a dm_control environment: bring your own controller or learner::

    from controllers import make_controller
    from srarm_twin.envs.dmc import make_env

    env = make_env("square", preset="thesis-square", duration=5.0, seed=0)
    ctl = make_controller("afir", {"seed": 0}, dt=env.control_timestep())
    ts = env.reset()                  # dm_env.TimeStep, observation at t = 0
    while not ts.last():
        u = ctl.step(float(ts.observation["reference"][0]), float(ts.observation["measurement"][0]))
        ts = env.step([u])            # command volts, held for one 1 ms period

That episode is `srarm-twin run --scenario square --preset thesis-square --duration 5 --seed 0`
tick for tick: reset() returns state 0, step(u(k)) returns state k+1, LAST (discount 1.0) after n ticks."""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass

import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.mujoco import wrapper
from dm_control.rl import control
from dm_control.suite import base
from dm_control.utils import rewards
from dm_env import specs

from srarm_twin.plant.model import compile_model
from srarm_twin.core.params import TwinParams
from srarm_twin.plant.twin import Twin

__all__ = ["SRArmPhysics", "Tracking", "TrackingConfig", "make_env"]

OBSERVATIONS = ("angle", "velocity", "measurement", "reference", "error")


class SRArmPhysics(dm_mujoco.Physics):
    """The SR-ARM's MuJoCo physics stepped by `plant.twin.Twin` (its chain, delay and motor law);
    `from_params(params)`: the arm on its bench (cameras "front", "oblique", "close")."""

    @classmethod
    def from_params(cls, params: TwinParams, control_period: float | None = None) -> SRArmPhysics:
        """The compiled scene model at rest, 0 V; control_period, s (default one physics step) per env step."""
        physics = cls.from_model(wrapper.MjModel(compile_model(params, scene=True)))
        physics._attach(params, control_period)
        return physics

    def _attach(self, params: TwinParams, control_period: float | None) -> None:
        self.params = params
        self.twin = Twin(params, control_period=control_period, model=self.model.ptr, data=self.data.ptr)

    def copy(self, share_model: bool = False) -> SRArmPhysics:
        new = super().copy(share_model=share_model)
        new._attach(self.params, self.twin.control_period)
        new.twin._rng.bit_generator.state = self.twin._rng.bit_generator.state
        return new

    def step(self, nstep: int = 1) -> None:
        """nstep physics steps (whole control periods) through the plant, its input delay included."""
        periods, rest = divmod(nstep, self.twin.substeps)
        if rest:
            raise ValueError(f"step({nstep}): steps must come in whole periods of {self.twin.substeps}")
        self.twin.state_changed()  # the state may have been set through physics.data
        with self.check_invalid_state():
            self.twin.advance(periods)

    def angle(self) -> float:
        """Link angle, rad (0 hanging down); hinge plus the gear play where backlash is modelled."""
        return self.twin.angle

    def angular_velocity(self) -> float:
        """Link angular velocity, rad/s."""
        return self.twin.velocity

    def current(self) -> float:
        """Motor current, A (`Twin.truth`)."""
        return self.twin.truth()["current"]

    def measure(self) -> float:
        """The sensor reading now, volts (`Twin.measure`; one noise draw)."""
        return self.twin.measure()

    def apply_command(self, volts: float) -> None:
        """Set the DAQ output, volts, through the DAC and the amplifier; held until changed."""
        self.twin.apply_command(volts)


@dataclass(frozen=True)
class TrackingConfig:
    """`Tracking`'s reward: 1 while |error| <= tolerance V, Gaussian to value_at_margin at margin V beyond."""

    tolerance: float = 0.1
    margin: float = 2.0
    value_at_margin: float = 0.1

    def __post_init__(self) -> None:
        for name in ("tolerance", "margin"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"TrackingConfig.{name} must be a finite number of volts >= 0, got {value!r}")
        if not (0 < self.value_at_margin < 1):
            raise ValueError(f"TrackingConfig.value_at_margin must be in (0, 1), got {self.value_at_margin!r}")


class Tracking(base.Task):
    """Follow a reference (volts) with the arm. references: (n,) r(k), V; final_reference: r(n), V.

    output_range: (low, high) DAQ volts. Action: (1,) volts, clamped into output_range. Observation:
    (1,) float64 each of OBSERVATIONS (truth: angle rad, velocity rad/s; measurement V, reference V,
    error V = r − y). Reward: `TrackingConfig`."""

    def __init__(self, references: np.ndarray, final_reference: float, *,
                 output_range: tuple[float, float] = (-10.0, 10.0),
                 reward: TrackingConfig = TrackingConfig(), random: int | None = None) -> None:
        refs = np.asarray(references, dtype=float)
        if refs.ndim != 1 or refs.size == 0 or not np.isfinite(refs).all():
            raise ValueError(f"references must be a non-empty finite (n,) array of volts, got shape {refs.shape}")
        low, high = float(output_range[0]), float(output_range[1])
        if not low < high:
            raise ValueError(f"output_range must be (low, high) with low < high, got {output_range!r}")
        super().__init__(random=random)
        self._refs = np.append(refs, float(final_reference)).tolist()
        self.ticks = len(refs)
        self.output_range = (low, high)
        self.reward_config = reward
        self._k = 0
        self._y = 0.0

    def initialize_episode(self, physics: SRArmPhysics) -> None:
        """At rest, hanging down, command 0 V, sensor noise restarted; reads y(0)."""
        physics.twin.reset()
        self._k = 0
        self._y = physics.measure()
        base.Task.after_step(self, physics)  # base's initialize_episode would call our after_step

    def action_spec(self, physics: SRArmPhysics) -> specs.BoundedArray:
        low, high = self.output_range
        return specs.BoundedArray((1,), np.float64, low, high, name="command")

    def before_step(self, action, physics: SRArmPhysics) -> None:
        """Clamp the command volts into the output range and write it through the DAC/amplifier."""
        u = np.asarray(getattr(action, "continuous_actions", action), dtype=float)
        if u.size != 1:
            raise ValueError(f"action must be one command in volts, shape (1,), got shape {u.shape}")
        volts = float(u.reshape(()))
        if not math.isfinite(volts):
            raise ValueError(f"action must be a finite number of volts, got {volts!r}")
        low, high = self.output_range
        physics.apply_command(min(max(volts, low), high))

    def after_step(self, physics: SRArmPhysics) -> None:
        """The period has passed: tick k+1, read y(k+1) once (one noise draw)."""
        self._k += 1
        self._y = physics.measure()
        super().after_step(physics)

    def get_observation(self, physics: SRArmPhysics) -> collections.OrderedDict:
        r = self._refs[self._k]
        values = (physics.angle(), physics.angular_velocity(), self._y, r, r - self._y)   # as OBSERVATIONS
        return collections.OrderedDict((name, np.array([v])) for name, v in zip(OBSERVATIONS, values))

    def observation_spec(self, physics: SRArmPhysics) -> collections.OrderedDict:
        return collections.OrderedDict((name, specs.Array((1,), np.float64, name=name)) for name in OBSERVATIONS)

    def get_reward(self, physics: SRArmPhysics) -> float:
        cfg = self.reward_config
        return float(rewards.tolerance(self._refs[self._k] - self._y, bounds=(-cfg.tolerance, cfg.tolerance),
                                       margin=cfg.margin, sigmoid="gaussian", value_at_margin=cfg.value_at_margin))

    def get_termination(self, physics: SRArmPhysics) -> float | None:
        """1.0 (a time limit: the future still counts) once the scenario's n ticks ran."""
        return 1.0 if self._k >= self.ticks else None


def make_env(scenario: str = "square", preset: str | None = None, duration: float | None = None,
             seed: int = 0, *, rate: float = 1000.0, reward: TrackingConfig = TrackingConfig()) -> control.Environment:
    """The twin of `srarm-twin run --scenario S [--preset P] [--duration T] --seed N` as an environment.

    scenario, preset: name or TOML file (preset, duration s: default the scenario's); seed: sensor
    noise seed and the task's random state; rate: Hz, a whole number of physics steps per period."""
    from srarm_twin.experiments.experiment import RunConfig, prepare  # deferred: experiment pulls in plotting

    prep = prepare(RunConfig(scenario=scenario, params=preset, duration=duration, rate=rate, seed=seed,
                             plots=False, command_line=""))
    physics = SRArmPhysics.from_params(prep.params, prep.period)
    n = len(prep.references)
    final = float(prep.scenario.reference(np.array([n * prep.period]))[0])
    full_scale = prep.params.daq.dac_full_scale
    task = Tracking(prep.references, final, output_range=(-full_scale, full_scale), reward=reward, random=seed)
    return control.Environment(physics, task, n_sub_steps=physics.twin.substeps)
