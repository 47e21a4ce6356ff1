"""The twin: the SR-ARM's MuJoCo model and data, stepped in whole control periods.

  twin = Twin(load_params("lab-arm"), control_period=1e-3)
  twin.apply_command(2.0)        # DAQ volts, held for the period
  twin.advance()                 # substeps x mj_step
  y = twin.measure()             # potentiometer volts through the sensor chain and ADC
  twin.angle, twin.truth()       # ground truth (rad, rad/s, A, N·m)

`BatchTwin` is the same for B variants at once, on `mujoco.batch.Batch`, with each
variant compiled from its own parameter set; arrays of shape (B,) in and out. `Twin` is its
scalar fast path (python floats; the batch test holds the two to the same numbers bit for bit).
This is the one plant: the signal chain (`srarm_twin.plant.chain`), the input delay (`DelayLine`),
the motor law and the link-angle readout (hinge + backlash) are used from here by twin runs,
validation, replay/rerun, calibration and the dm_control environment.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import mujoco
import numpy as np
import numpy.typing as npt
from mujoco import batch as mj_batch

from srarm_twin.plant.chain import DelayLine, SignalChain
from srarm_twin.plant.model import compile_model
from srarm_twin.core.params import TwinParams


class TwinError(ValueError):
    """The twin was asked for something its model cannot do."""


def substeps_per_period(control_period: float, timestep: float) -> int:
    """How many physics steps make one control period; an error unless a whole number."""
    if not (control_period > 0):
        raise TwinError(f"control period must be > 0 s, got {control_period!r}")
    n = round(control_period / timestep)
    if n < 1 or not math.isclose(n * timestep, control_period, rel_tol=1e-9):
        raise TwinError(
            f"control period ({control_period:g} s) must be a whole number of physics timesteps "
            f"(sim.timestep = {timestep:g} s); ratio is {control_period / timestep:g}"
        )
    return n


# mj_step = checks, mj_forward, mj_checkAcc, then the integrator: the last two, by integrator
# (the integrator's function and its arguments after (model, data))
_INTEGRATE = {
    int(mujoco.mjtIntegrator.mjINT_EULER): (mujoco.mj_Euler, ()),
    int(mujoco.mjtIntegrator.mjINT_RK4): (mujoco.mj_RungeKutta, (4,)),
    int(mujoco.mjtIntegrator.mjINT_IMPLICIT): (mujoco.mj_implicit, ()),
    int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST): (mujoco.mj_implicit, ()),
}


class _Layout:
    """Where the link angle, the motor joint and the motor's state live in a model."""

    def __init__(self, model: mujoco.MjModel, params: TwinParams) -> None:
        self.motor_id = model.actuator("motor").id
        self.motor_dof = model.joint("hinge").dofadr[0]
        # link angle = hinge, plus the gear play where backlash is modelled
        self.angle_qpos = [model.joint("hinge").qposadr[0]]
        self.angle_dof = [self.motor_dof]
        if params.gear.backlash > 0:
            self.angle_qpos.append(model.joint("backlash").qposadr[0])
            self.angle_dof.append(model.joint("backlash").dofadr[0])
        # the armature current is an activation state only when inductance is modelled
        act = model.actuator_actadr[self.motor_id]
        self.current_act = act if params.motor.inductance > 0 else -1


def shared_layout(models: Sequence[mujoco.MjModel], variants: Sequence[TwinParams]) -> _Layout:
    """The one layout B models share (variant 0's), or a TwinError naming the odd one out."""
    first = models[0]
    shape0 = (first.nq, first.nv, first.na, first.nu)
    for i, m in enumerate(models):
        if (m.nq, m.nv, m.na, m.nu) != shape0:
            raise TwinError(
                f"variant {i} has model layout (nq, nv, na, nu) = {(m.nq, m.nv, m.na, m.nu)}, variant 0 has "
                f"{shape0}; give every variant backlash, inductance and LuGre friction alike (a zero value "
                "where unused)")
    if len({p.gear.backlash > 0 for p in variants}) > 1:
        raise TwinError("either every variant has gear.backlash > 0 or none (one model layout)")
    return _Layout(first, variants[0])


class _MotorLaw:
    """The dcmotor's current for ground truth, from its terminal law.

    Exact with inductance (the state); otherwise i = (V - K·ω_m)/R clipped at the current
    limit, with V the amplifier's voltage (voltage mode) or the drive voltage that delivers
    the commanded torque within its rail (current mode), as MuJoCo's dcmotor computes it.
    Coefficients are floats for one model, or (B,) arrays after `stack`.
    """

    def __init__(self, params: TwinParams, model: mujoco.MjModel, layout: _Layout) -> None:
        mp, ap = params.motor, params.amplifier
        self.k = mp.k
        self.r = mp.resistance + ap.winding_resistance_extra
        self.gear = params.gear.ratio
        self.current_mode = ap.mode == "current"
        self.rail = ap.rail if ap.rail is not None else math.inf
        self.i_max = (mp.torque_limit / mp.k if mp.torque_limit is not None
                      else mp.current_limit if mp.current_limit is not None else math.inf)
        lo, hi = model.actuator_ctrlrange[layout.motor_id]
        limited = bool(model.actuator_ctrllimited[layout.motor_id])
        self.ctrl_lo, self.ctrl_hi = (float(lo), float(hi)) if limited else (-math.inf, math.inf)

    def current(self, ctrl: float, motor_joint_velocity: float) -> float:
        """Motor current, A, for one model (python floats)."""
        ctrl = min(max(ctrl, self.ctrl_lo), self.ctrl_hi)
        emf = self.k * self.gear * motor_joint_velocity
        volts = min(max(self.r / self.k * ctrl + emf, -self.rail), self.rail) if self.current_mode else ctrl
        return min(max((volts - emf) / self.r, -self.i_max), self.i_max)

    @staticmethod
    def currents(laws: Sequence[_MotorLaw], ctrl: np.ndarray, motor_joint_velocity: np.ndarray) -> np.ndarray:
        """(B,) motor currents, A, one law per variant, by the same arithmetic as `current`."""
        col = lambda name: np.array([getattr(law, name) for law in laws], dtype=float)  # noqa: E731
        k, r, gear, rail, i_max = col("k"), col("r"), col("gear"), col("rail"), col("i_max")
        current_mode = np.array([law.current_mode for law in laws])
        ctrl = np.minimum(np.maximum(ctrl, col("ctrl_lo")), col("ctrl_hi"))
        emf = k * gear * motor_joint_velocity
        volts = np.where(current_mode, np.minimum(np.maximum(r / k * ctrl + emf, -rail), rail), ctrl)
        return np.minimum(np.maximum((volts - emf) / r, -i_max), i_max)


class Twin:
    """One simulated SR-ARM. Time advances only through `advance()`."""

    def __init__(self, params: TwinParams, *, control_period: float | None = None,
                 model: mujoco.MjModel | None = None, data: mujoco.MjData | None = None) -> None:
        self.params = params
        self.model = model if model is not None else compile_model(params)
        self.data = data if data is not None else mujoco.MjData(self.model)
        self.control_period = float(control_period or params.sim.timestep)
        self.substeps = substeps_per_period(self.control_period, self.model.opt.timestep)
        self.chain = SignalChain(params)
        self._layout = _Layout(self.model, params)
        self._law = _MotorLaw(params, self.model, self._layout)
        self._noisy = params.sensor.noise > 0
        self._rigid = len(self._layout.angle_qpos) == 1
        self._encoder_at_hinge = params.sensor.kind == "encoder" and not self._rigid
        self._coast = self.chain.coasts
        self._qadr, self._dadr = self._layout.angle_qpos[0], self._layout.angle_dof[0]
        # views of the MjData buffers (fixed for its life), so the per-tick reads skip the binding
        self._qpos, self._qvel, self._ctrl = self.data.qpos, self.data.qvel, self.data.ctrl
        self._act, self._qfrc_actuator = self.data.act, self.data.qfrc_actuator
        self._integrate, self._integrate_args = (_INTEGRATE.get(int(self.model.opt.integrator), (None, ()))
                                                 if self.model.nhistory == 0 else (None, ()))
        self._delay = (DelayLine(params.amplifier.delay, self.control_period, self.substeps,
                                 self.chain.command_to_ctrl(0.0)) if params.amplifier.delay > 0 else None)
        self.reset()

    def reset(self, angle: float = 0.0, velocity: float = 0.0) -> None:
        """Back to rest (or the given link angle, rad, and velocity, rad/s), command 0 V."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self._layout.angle_qpos[0]] = angle
        self.data.qvel[self._layout.angle_dof[0]] = velocity
        self.data.ctrl[:] = self._drive = self.chain.command_to_ctrl(0.0)
        if self._coast:
            self.data.ctrl[0] = self.chain.coast_drive(self._drive, float(self.data.qvel[self._layout.motor_dof]))
        if self._delay is not None:
            self._delay.reset()
            self._block = [self.data.ctrl[0]] * self.substeps
        self.reset_sensor()
        self._fresh = False
        mujoco.mj_forward(self.model, self.data)
        self._fresh = True

    def state_changed(self) -> None:
        """The state was written from outside (MjData directly): forget the forward dynamics
        `truth()` ran, so the next `advance` runs its own."""
        self._fresh = False

    def reset_sensor(self) -> None:
        """Restart the sensor noise from params.sensor.seed."""
        self._rng = np.random.default_rng(self.params.sensor.seed)

    # -- the DAQ side -------------------------------------------------------------------------
    def apply_command(self, volts: float) -> None:
        """Set the DAQ output, volts; held (zero-order) until the next call, reaching the
        motor amplifier.delay later."""
        ctrl = self._drive = self.chain.command_to_ctrl(float(volts))
        if self._delay is None:
            self._ctrl[0] = ctrl
        else:
            self._block = self._delay.write(np.array([ctrl]))[0].tolist()
            self.data.ctrl[0] = self._block[0]
        if self._coast:
            self.data.ctrl[0] = self.chain.coast_drive(float(self.data.ctrl[0]), float(self.data.qvel[self._layout.motor_dof]))
        self._fresh = False

    def measure(self) -> float:
        """The sensor's reading at this instant, volts (a potentiometer after conditioning and ADC,
        or a motor-shaft encoder's count of the gear output angle)."""
        noise = self._rng.standard_normal() if self._noisy else 0.0
        if self._rigid or self._encoder_at_hinge:  # a motor-shaft encoder sees the gear output, not the play
            return self.chain.angle_to_volts(self._qpos.item(self._qadr), noise)
        return self.chain.angle_to_volts(self.angle, noise)

    def advance(self, periods: int = 1) -> None:
        """Step physics by whole control periods with the command held.

        When `truth()` has just run the forward dynamics on this very state and command,
        the first step reuses them instead of running mj_step's own mj_forward again: the
        same calls in the same order, so the result is bit for bit that of mj_step.
        """
        if self._coast:
            self._advance_coasting(periods)
            return
        if self._delay is None:
            self._steps(self.substeps * periods)
            return
        for _ in range(periods):
            for ctrl in self._block:
                if ctrl != self.data.ctrl[0]:
                    self.data.ctrl[0] = ctrl
                    self._fresh = False
                self._steps(1)
            self._delay.tick()  # the command held: the next period's delayed drive
            self._block = self._delay.block()[0].tolist()
            self.data.ctrl[0] = self._block[0]

    def _advance_coasting(self, periods: int) -> None:
        """A coasting PWM bridge: each physics step's voltage from its drive and the motor's
        velocity at the step's start (`SignalChain.coast_drive`)."""
        d, dof, coast = self.data, self._layout.motor_dof, self.chain.coast_drive
        for _ in range(periods):
            for drive in (self._block if self._delay is not None else [self._drive] * self.substeps):
                d.ctrl[0] = coast(drive, float(d.qvel[dof]))
                self._fresh = False
                self._steps(1)
            if self._delay is not None:
                self._delay.tick()
                self._block = self._delay.block()[0].tolist()
            d.ctrl[0] = coast(self._block[0] if self._delay is not None else self._drive, float(d.qvel[dof]))

    def _steps(self, n: int) -> None:
        m, d = self.model, self.data
        if self._fresh and self._integrate is not None:
            mujoco.mj_checkAcc(m, d)
            self._integrate(m, d, *self._integrate_args)
            n -= 1
        if n:
            mujoco.mj_step(m, d, nstep=n)
        self._fresh = False

    # -- ground truth -------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self.data.time

    @property
    def angle(self) -> float:
        """Link angle, rad (0 hanging down)."""
        qpos = self.data.qpos
        if self._rigid:
            return float(qpos[self._qadr])
        return float(qpos[self._layout.angle_qpos[0]] + qpos[self._layout.angle_qpos[1]])

    @property
    def velocity(self) -> float:
        """Link angular velocity, rad/s."""
        qvel = self.data.qvel
        if self._rigid:
            return float(qvel[self._dadr])
        return float(qvel[self._layout.angle_dof[0]] + qvel[self._layout.angle_dof[1]])

    def truth(self) -> dict[str, float]:
        """{"q" rad, "qdot" rad/s, "current" A, "torque" N·m at the link} at this instant,
        with the command last applied (the forward dynamics run once, reused by `advance`)."""
        m, d = self.model, self.data
        if not self._fresh:
            mujoco.mj_checkPos(m, d)
            mujoco.mj_checkVel(m, d)
            mujoco.mj_forward(m, d)
            self._fresh = True
        layout = self._layout
        motor_dof = layout.motor_dof
        qvel = self._qvel
        if layout.current_act >= 0:
            current = self._act.item(layout.current_act)
        else:
            current = self._law.current(self._ctrl.item(0), qvel.item(motor_dof))
        if self._rigid:  # the angle and velocity properties, inlined (this runs every logged tick)
            q, qdot = self._qpos.item(self._qadr), qvel.item(self._dadr)
        else:
            q, qdot = self.angle, self.velocity
        return {"q": q, "qdot": qdot, "current": current, "torque": self._qfrc_actuator.item(motor_dof)}


class BatchTwin:
    """B variants of the SR-ARM stepped together by `mujoco.batch`; (B,) arrays in and out.

    Every variant is compiled from its own parameter set, so a variant in the batch steps
    exactly as a `Twin` of the same parameters does. Variants must share a model layout
    (all with backlash or none, inductance and LuGre alike); input delays may differ.
    """

    def __init__(self, variants: Sequence[TwinParams], *, control_period: float, nthread: int = 0,
                 models: Sequence[mujoco.MjModel] | None = None) -> None:
        if not variants:
            raise TwinError("a BatchTwin needs at least one parameter set")
        self.variants = list(variants)
        self.models = [compile_model(p) for p in self.variants] if models is None else list(models)
        if len(self.models) != len(self.variants):
            raise TwinError(f"{len(self.variants)} parameter sets but {len(self.models)} models")
        layout = shared_layout(self.models, self.variants)
        self.nsim = len(self.variants)
        self.control_period = float(control_period)
        steps = {substeps_per_period(control_period, m.opt.timestep) for m in self.models}
        if len(steps) != 1:
            raise TwinError(f"variants need different substep counts {sorted(steps)}; use one sim.timestep")
        self.substeps = steps.pop()
        self.batch = mj_batch.Batch(self.models[0], nsim=self.nsim, nthread=nthread)
        if self.nsim > 1:
            self.batch.set_models(self.models)
        self._laws: list[_MotorLaw] | None = None  # built on the first truth()
        self._motor_dof = layout.motor_dof
        self._qpos = self.batch.bind("qpos")
        self._qvel = self.batch.bind("qvel")
        self._ctrl = self.batch.bind("ctrl")
        # derived fields are copied out only after calls made once they are bound: bind them now
        self._qfrc_actuator = self.batch.bind("qfrc_actuator")
        self._act = self.batch.bind("act")
        chains: dict[int, SignalChain] = {}  # variants repeated (replay's segments) share a chain
        self._chain = SignalChain.stack([chains.setdefault(id(p), SignalChain(p)) for p in self.variants])
        delays = np.array([p.amplifier.delay for p in self.variants])
        self._delay = (DelayLine(delays, self.control_period, self.substeps,
                                 self._chain.command_to_ctrl(np.zeros(self.nsim))) if delays.any() else None)
        self._angle_qpos, self._angle_dof = layout.angle_qpos, layout.angle_dof
        self._noise_std = np.array([p.sensor.noise for p in self.variants])
        self._encoder_at_hinge = len(self._angle_qpos) > 1 and bool(np.any(self._chain.encoder))
        self.reset()

    def reset(self, angle: npt.ArrayLike = 0.0, velocity: npt.ArrayLike = 0.0, play: npt.ArrayLike = 0.0) -> None:
        """Every variant back to rest (or the given link angles, rad, and velocities, rad/s),
        command 0 V; play: where the link sits in the gear's backlash, rad (link − gear output,
        0 = centred; backlash models only)."""
        self.batch.reset()
        self._qpos[:, self._angle_qpos[0]] = angle
        if len(self._angle_qpos) > 1:
            self._qpos[:, self._angle_qpos[0]] -= play
            self._qpos[:, self._angle_qpos[1]] = play
        elif np.any(play):
            raise TwinError("play is the gear backlash's position: these variants have no backlash")
        self._qvel[:, self._angle_dof[0]] = velocity
        self._ctrl[:, 0] = self._drive = self._chain.command_to_ctrl(np.zeros(self.nsim))
        if self._delay is not None:
            self._delay.reset()
            self._block = np.repeat(self._ctrl[:, :1], self.substeps, axis=1)
        if self._chain.coasts:
            self._ctrl[:, 0] = self._chain.coast_drive(self._drive, self._qvel[:, self._motor_dof])
        self.batch.forward()
        self._noise = _NoiseBlocks([p.sensor.seed for p in self.variants], self._noise_std > 0)

    def apply_command(self, volts: npt.ArrayLike) -> None:
        u = np.asarray(volts, dtype=float)
        ctrl = self._drive = self._chain.command_to_ctrl(u if u.shape == (self.nsim,) else np.broadcast_to(u, (self.nsim,)))
        if self._delay is None:
            self._ctrl[:, 0] = ctrl
        else:
            self._block = self._delay.write(ctrl)
            self._ctrl[:, 0] = self._block[:, 0]
        if self._chain.coasts:
            self._ctrl[:, 0] = self._chain.coast_drive(self._ctrl[:, 0], self._qvel[:, self._motor_dof])

    def measure(self) -> np.ndarray:
        """(B,) sensor volts; each variant's noise from its own seeded generator (a motor-shaft
        encoder reads the gear output angle, without the backlash play)."""
        if self._encoder_at_hinge:
            angle = np.where(self._chain.encoder > 0, self._qpos[:, self._angle_qpos[0]], self.angle)
            return self._chain.angle_to_volts(angle, self._noise.next())
        return self._chain.angle_to_volts(self.angle, self._noise.next())

    def advance(self, periods: int = 1) -> None:
        if self._chain.coasts:
            for _ in range(periods):
                blocks = self._block if self._delay is not None else np.repeat(self._drive[:, None], self.substeps, 1)
                self._coasting_steps(blocks)
                if self._delay is not None:
                    self._delay.tick()
                    self._block = self._delay.block()
                drive = self._block[:, 0] if self._delay is not None else self._drive
                self._ctrl[:, 0] = self._chain.coast_drive(drive, self._qvel[:, self._motor_dof])
            return
        if self._delay is None:
            self.batch.step(nstep=self.substeps * periods)
            return
        for _ in range(periods):
            if self.substeps == 1:
                self.batch.step(nstep=1)
            else:
                self.batch.rollout(self.substeps, control=self._block[:, :, None], record=())
            self._delay.tick()  # the command held: the next period's delayed drive
            self._block = self._delay.block()
            self._ctrl[:, 0] = self._block[:, 0]

    @property
    def angle(self) -> np.ndarray:
        """(B,) link angles, rad: the hinge, plus the gear play where backlash is modelled."""
        q, adr = self._qpos, self._angle_qpos
        return q[:, adr[0]].copy() if len(adr) == 1 else q[:, adr[0]] + q[:, adr[1]]

    @property
    def velocity(self) -> np.ndarray:
        return self._qvel[:, self._angle_dof].sum(axis=1)

    def rollout(self, drive: np.ndarray) -> np.ndarray:
        """Open loop: drive (B, N) is the motor's control over each of N physics steps as it
        reaches the motor (chain and delay already applied, e.g. by `HeldSignal.average`);
        returns (B, N) the link angle, rad, after each step."""
        drive = np.asarray(drive, dtype=float)
        if self._chain.coasts:
            return self._coasting_steps(drive, record=True)
        qpos = self.batch.rollout(drive.shape[1], control=drive[:, :, None], record=("qpos",))["qpos"]
        return qpos[:, :, self._angle_qpos].sum(axis=2)

    def _coasting_steps(self, drive: np.ndarray, record: bool = False) -> np.ndarray | None:
        """Step drive's (B, N) physics steps one at a time, each step's voltage from its drive and
        the motor velocity at its start (`SignalChain.coast_drive`); record: the (B, N) link angle."""
        out = np.empty(drive.shape) if record else None
        for j in range(drive.shape[1]):
            self._ctrl[:, 0] = self._chain.coast_drive(drive[:, j], self._qvel[:, self._motor_dof])
            self.batch.step(nstep=1)
            if record:
                out[:, j] = self._qpos[:, self._angle_qpos].sum(axis=1)
        return out

    def truth(self) -> dict[str, np.ndarray]:
        """Ground truth per variant ("q", "qdot", "current", "torque" are (B,) arrays)."""
        self.batch.forward()
        if self._laws is None:
            layouts = [_Layout(m, p) for m, p in zip(self.models, self.variants)]
            self._laws = [_MotorLaw(p, m, lay) for p, m, lay in zip(self.variants, self.models, layouts)]
            self._current_act = np.array([lay.current_act for lay in layouts])
        motor_dof = self._motor_dof
        current = _MotorLaw.currents(self._laws, self._ctrl[:, 0], self._qvel[:, motor_dof])
        if (self._current_act >= 0).any():  # inductance modelled: the current is the activation state
            rows = np.flatnonzero(self._current_act >= 0)
            current[rows] = self._act[rows, self._current_act[rows]]
        torque = self._qfrc_actuator[:, motor_dof].copy()
        return {"q": self.angle, "qdot": self.velocity, "current": current, "torque": torque}


class _NoiseBlocks:
    """Standard normal draws, one per variant per call, from each variant's own generator.

    Drawn a block at a time (a Generator's block is the same stream as its single draws);
    variants without noise draw nothing and read 0.
    """

    def __init__(self, seeds: Sequence[int], noisy: np.ndarray, block: int = 1024) -> None:
        self._rngs = [np.random.default_rng(s) if on else None for s, on in zip(seeds, noisy)]
        self._any = bool(np.any(noisy))
        self._block = block
        self._buf = np.zeros((len(self._rngs), block))
        self._i = block

    def next(self) -> np.ndarray | float:
        if not self._any:
            return 0.0
        if self._i == self._block:
            for row, rng in zip(self._buf, self._rngs):
                if rng is not None:
                    row[:] = rng.standard_normal(self._block)
            self._i = 0
        self._i += 1
        return self._buf[:, self._i - 1]
