"""The twin: the SR-ARM's MuJoCo model and data, stepped in whole control periods.

  twin = Twin(load_params("lab-arm"), control_period=1e-3)
  twin.apply_command(2.0)        # DAQ volts, held for the period
  twin.advance()                 # substeps x mj_step
  y = twin.measure()             # potentiometer volts through the sensor chain and ADC
  twin.angle, twin.truth()       # ground truth (rad, rad/s, A, N·m)

`BatchTwin` is the same for B variants at once on `mujoco.batch.Batch`, (B,) arrays in and out;
`Twin` is its scalar fast path (python floats, the same numbers bit for bit). The one plant
(docs/ARCHITECTURE.md, "One of each").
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
        raise TwinError(f"control period ({control_period:g} s) must be a whole number of physics timesteps "
                        f"(sim.timestep = {timestep:g} s); ratio is {control_period / timestep:g}")
    return n


# mj_step = checks, mj_forward, mj_checkAcc, then the integrator: its function and arguments after (m, d)
_I = mujoco.mjtIntegrator
_INTEGRATE = {int(_I.mjINT_EULER): (mujoco.mj_Euler, ()), int(_I.mjINT_RK4): (mujoco.mj_RungeKutta, (4,)),
              int(_I.mjINT_IMPLICIT): (mujoco.mj_implicit, ()), int(_I.mjINT_IMPLICITFAST): (mujoco.mj_implicit, ())}


class _Layout:
    """Where the link angle, the motor joint and the motor's state live in a model."""

    def __init__(self, model: mujoco.MjModel, params: TwinParams) -> None:
        self.motor_id = model.actuator("motor").id
        # link angle = hinge, plus the gear play where backlash is modelled
        joints = [model.joint("hinge")] + ([model.joint("backlash")] if params.gear.backlash > 0 else [])
        self.angle_qpos, self.angle_dof = [j.qposadr[0] for j in joints], [j.dofadr[0] for j in joints]
        self.motor_dof = self.angle_dof[0]
        # the armature current is an activation state only when inductance is modelled
        self.current_act = model.actuator_actadr[self.motor_id] if params.motor.inductance > 0 else -1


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


def motor_current_kernel(ctrl: float, motor_joint_velocity: float, k: float, r: float, gear: float,
                         current_mode: float, rail: float, i_max: float, ctrl_lo: float, ctrl_hi: float) -> float:
    """The motor current, A, of `motor_law` for python floats (compiled by `plant.loops`; NaN passes)."""
    ctrl = ctrl_lo if ctrl_lo > ctrl else ctrl
    ctrl = ctrl_hi if ctrl_hi < ctrl else ctrl
    emf = k * gear * motor_joint_velocity
    volts = ctrl
    if current_mode:
        volts = r / k * ctrl + emf
        volts = -rail if -rail > volts else volts
        volts = rail if rail < volts else volts
    i = (volts - emf) / r
    i = -i_max if -i_max > i else i
    return i_max if i_max < i else i


def motor_law(params: TwinParams, model: mujoco.MjModel, layout: _Layout) -> tuple[float, ...]:
    """`motor_current_kernel`'s arguments after (ctrl, velocity) for one model: i = (V - K·ω_m)/R
    clipped at the current limit, V the amplifier's volts (voltage mode) or those that deliver the
    commanded torque within the rail (current mode), as MuJoCo's dcmotor computes it."""
    mp, ap = params.motor, params.amplifier
    i_max = (mp.torque_limit / mp.k if mp.torque_limit is not None
             else mp.current_limit if mp.current_limit is not None else math.inf)
    lo, hi = model.actuator_ctrlrange[layout.motor_id]
    if not model.actuator_ctrllimited[layout.motor_id]:
        lo, hi = -math.inf, math.inf
    return (mp.k, mp.resistance + ap.winding_resistance_extra, params.gear.ratio, 1.0 if ap.mode == "current" else 0.0,
            ap.rail if ap.rail is not None else math.inf, i_max, float(lo), float(hi))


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
        self._law = motor_law(params, self.model, self._layout)
        self._noisy = params.sensor.noise > 0
        self._rigid = len(self._layout.angle_qpos) == 1
        self._encoder_at_hinge = params.sensor.kind == "encoder" and not self._rigid
        self._coast = self.chain.coasts
        self._loops, self._row = self.chain._loops, self.chain._row  # the compiled chain
        self._qadr, self._dadr = self._layout.angle_qpos[0], self._layout.angle_dof[0]
        # views of the MjData buffers (fixed for its life), so the per-tick reads skip the binding
        self._qpos, self._qvel, self._ctrl = self.data.qpos, self.data.qvel, self.data.ctrl
        self._act, self._qfrc_actuator = self.data.act, self.data.qfrc_actuator
        self._integrate, self._integrate_args = (_INTEGRATE.get(int(self.model.opt.integrator), (None, ()))
                                                 if self.model.nhistory == 0 else (None, ()))
        self._delay = (DelayLine(params.amplifier.delay, self.control_period, self.substeps,
                                 self.chain.command_to_ctrl(0.0)) if params.amplifier.delay > 0 else None)
        if self._delay is not None:  # its one variant's (m, w (J,), before) for `loops.delay_write`
            self._delay_terms = (int(self._delay.m[0]), self._delay.w[0], float(self._delay.before[0]))
        self.reset()

    def reset(self, angle: float = 0.0, velocity: float = 0.0) -> None:
        """Back to rest (or the given link angle, rad, and velocity, rad/s), command 0 V."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self._layout.angle_qpos[0]] = angle
        self.data.qvel[self._layout.angle_dof[0]] = velocity
        self.data.ctrl[:] = self._drive = self.chain.command_to_ctrl(0.0)
        if self._coast:
            self.data.ctrl[0] = self._coasting(self._drive)
        if self._delay is not None:
            self._delay.reset()
            self._block = np.full(self.substeps, self.data.ctrl[0])  # the drive over each substep
        self._rng = np.random.default_rng(self.params.sensor.seed)  # the sensor noise restarted
        mujoco.mj_forward(self.model, self.data)
        self._fresh = True

    def state_changed(self) -> None:
        """The state was written from outside (MjData directly): the next `advance` runs its own forward."""
        self._fresh = False

    def apply_command(self, volts: float) -> None:
        """Set the DAQ output, volts; held (zero-order) until the next call, reaching the
        motor amplifier.delay later."""
        ctrl = self._drive = self._loops.drive(float(volts), self._row)
        if self._delay is None:
            self._ctrl[0] = ctrl
        else:  # `DelayLine.write` of this one variant, into the substeps' drives in place
            line = self._delay
            self._loops.delay_write(ctrl, line.hist[0], line.k, *self._delay_terms, self._block)
            self._ctrl[0] = self._block[0]
        if self._coast:
            self._ctrl[0] = self._coasting(self._ctrl.item(0))
        self._fresh = False

    def _coasting(self, drive: float) -> float:
        """A coasting bridge's voltage for drive at the motor's velocity now (`chain.coast_kernel`)."""
        return self._loops.coast(drive, self._qvel.item(self._layout.motor_dof), self._row)

    def measure(self) -> float:
        """The sensor's reading now, volts (a potentiometer through the ADC, or an encoder's gear output count)."""
        noise = self._rng.standard_normal() if self._noisy else 0.0
        angle = self._qpos.item(self._qadr) if self._rigid or self._encoder_at_hinge else self.angle
        return self._loops.reading(angle, noise, self._row)

    def advance(self, periods: int = 1) -> None:
        """Step physics by whole control periods with the command held (the first step reuses the
        forward dynamics `truth()` just ran on this state and command: bit for bit mj_step)."""
        if self._delay is None and not self._coast:
            self._steps(self.substeps * periods)
            return
        delayed = self._delay is not None
        for _ in range(periods):
            # each substep's drive (a coasting bridge's: `coast_kernel` at the step's start velocity)
            for drive in (self._block if delayed else (self._drive,) * self.substeps):
                ctrl = self._coasting(float(drive)) if self._coast else drive
                if ctrl != self._ctrl[0]:
                    self._ctrl[0] = ctrl
                    self._fresh = False
                self._steps(1)
            if delayed:  # the command held: the next period's delayed drive, in place
                line = self._delay
                self._loops.delay_hold(line.hist[0], line.k, *self._delay_terms, self._block)
                line.k += 1
            drive = float(self._block[0]) if delayed else self._drive
            self._ctrl[0] = self._coasting(drive) if self._coast else drive

    def _steps(self, n: int) -> None:
        m, d = self.model, self.data
        if self._fresh and self._integrate is not None:
            mujoco.mj_checkAcc(m, d)
            self._integrate(m, d, *self._integrate_args)
            n -= 1
        if n:
            mujoco.mj_step(m, d, nstep=n)
        self._fresh = False

    @property
    def angle(self) -> float:
        """Link angle, rad (0 hanging down)."""
        q, a = self._qpos, self._layout.angle_qpos
        return q.item(a[0]) if self._rigid else q.item(a[0]) + q.item(a[1])

    @property
    def velocity(self) -> float:
        """Link angular velocity, rad/s."""
        v, a = self._qvel, self._layout.angle_dof
        return v.item(a[0]) if self._rigid else v.item(a[0]) + v.item(a[1])

    def truth(self) -> dict[str, float]:
        """{"q" rad, "qdot" rad/s, "current" A, "torque" N·m at the link} at this instant,
        with the command last applied (the forward dynamics run once, reused by `advance`)."""
        m, d = self.model, self.data
        if not self._fresh:
            mujoco.mj_checkPos(m, d)
            mujoco.mj_checkVel(m, d)
            mujoco.mj_forward(m, d)
            self._fresh = True
        act, motor_dof, qvel = self._layout.current_act, self._layout.motor_dof, self._qvel
        current = (self._act.item(act) if act >= 0
                   else motor_current_kernel(self._ctrl.item(0), qvel.item(motor_dof), *self._law))
        if self._rigid:  # the angle and velocity properties, inlined (this runs every logged tick)
            q, qdot = self._qpos.item(self._qadr), qvel.item(self._dadr)
        else:
            q, qdot = self.angle, self.velocity
        return {"q": q, "qdot": qdot, "current": current, "torque": self._qfrc_actuator.item(motor_dof)}


class BatchTwin:
    """B variants of the SR-ARM stepped together by `mujoco.batch`; (B,) arrays in and out.
    Each variant is compiled from its own parameter set and steps exactly as its `Twin`. Variants
    share a model layout (backlash, inductance and LuGre alike); input delays may differ."""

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
        self._laws: np.ndarray | None = None  # (B, 8) `motor_law`s, built on the first truth()
        self._motor_dof = layout.motor_dof
        # derived fields are copied out only after calls made once they are bound: bind them now
        self._qpos, self._qvel, self._ctrl, self._qfrc_actuator, self._act = (
            self.batch.bind(f) for f in ("qpos", "qvel", "ctrl", "qfrc_actuator", "act"))
        chains: dict[int, SignalChain] = {}  # variants repeated (replay's segments) share a chain
        self._chain = SignalChain.stack([chains.setdefault(id(p), SignalChain(p)) for p in self.variants])
        delays = np.array([p.amplifier.delay for p in self.variants])
        self._delayed = bool(delays.any())  # else the line's drive is the command, at every substep
        self._delay = DelayLine(delays, self.control_period, self.substeps,
                                self._chain.command_to_ctrl(np.zeros(self.nsim)))
        self._angle_qpos, self._angle_dof = layout.angle_qpos, layout.angle_dof
        self._loops, self._coef = self._chain._loops, self._chain.coefficients
        self._play = self._angle_qpos[1] if len(self._angle_qpos) > 1 else -1
        self.reset()

    def reset(self, angle: npt.ArrayLike = 0.0, velocity: npt.ArrayLike = 0.0, play: npt.ArrayLike = 0.0) -> None:
        """Every variant back to rest (or the given link angles, rad, and velocities, rad/s), command 0 V;
        play: the link's place in the gear's backlash, rad (link − gear output, 0 centred; backlash only)."""
        self.batch.reset()
        self._qpos[:, self._angle_qpos[0]] = angle
        if len(self._angle_qpos) > 1:
            self._qpos[:, self._angle_qpos[0]] -= play
            self._qpos[:, self._angle_qpos[1]] = play
        elif np.any(play):
            raise TwinError("play is the gear backlash's position: these variants have no backlash")
        self._qvel[:, self._angle_dof[0]] = velocity
        self._ctrl[:, 0] = drive = self._chain.command_to_ctrl(np.zeros(self.nsim))
        self._delay.reset()
        self._block = np.repeat(self._ctrl[:, :1], self.substeps, axis=1)
        if self._chain.coasts:
            self._loops.coasts(drive, self._coef, self._ctrl, self._qvel, self._motor_dof)
        self.batch.forward()
        self._noise = _NoiseBlocks([p.sensor.seed for p in self.variants], [p.sensor.noise > 0 for p in self.variants])

    def apply_command(self, volts: npt.ArrayLike) -> None:
        """Set the DAQ outputs, volts (B,) (or one for all); held until the next call, each
        reaching its motor amplifier.delay later."""
        u = np.asarray(volts, dtype=float)
        u = u if u.shape == (self.nsim,) else np.broadcast_to(u, (self.nsim,))
        line = self._delay
        self._loops.apply(u, self._coef, line.hist, line.k, line.m, line.w, line.before, self._block, self._ctrl,
                          self._qvel, self._motor_dof)

    def measure(self) -> np.ndarray:
        """(B,) sensor volts; each variant's noise from its own seeded generator (a motor-shaft
        encoder reads the gear output angle, without the backlash play)."""
        out = np.empty(self.nsim)
        self._loops.measure(self._qpos, self._angle_qpos[0], self._play, self._noise.next(), self._coef, out)
        return out

    def advance(self, periods: int = 1) -> None:
        if self._chain.coasts:
            for _ in range(periods):
                self._coasting_steps(self._block)
                self._block = self._delay.tick()
                self._loops.coasts(self._block[:, 0], self._coef, self._ctrl, self._qvel, self._motor_dof)
            return
        if not self._delayed:
            self.batch.step(nstep=self.substeps * periods)
            return
        for _ in range(periods):
            if self.substeps == 1:
                self.batch.step(nstep=1)
            else:
                self.batch.rollout(self.substeps, control=self._block[:, :, None], record=())
            self._block = self._delay.tick()  # the command held: the next period's delayed drive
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
        """Open loop: drive (B, N) the motor's control over each of N physics steps (chain and delay
        applied, e.g. by `HeldSignal.average`); returns (B, N) the link angle, rad, after each step."""
        drive = np.asarray(drive, dtype=float)
        if self._chain.coasts:
            return self._coasting_steps(drive, record=True)
        qpos = self.batch.rollout(drive.shape[1], control=drive[:, :, None], record=("qpos",))["qpos"]
        return qpos[:, :, self._angle_qpos].sum(axis=2)

    def _coasting_steps(self, drive: np.ndarray, record: bool = False) -> np.ndarray | None:
        """Step drive's (B, N) physics steps one at a time, each step's voltage from its drive and
        the motor velocity at its start (`chain.coast_kernel`); record: the (B, N) link angle."""
        out = np.empty(drive.shape) if record else None
        for j in range(drive.shape[1]):
            self._loops.coasts(drive[:, j], self._coef, self._ctrl, self._qvel, self._motor_dof)
            self.batch.step(nstep=1)
            if record:
                out[:, j] = self._qpos[:, self._angle_qpos].sum(axis=1)
        return out

    def truth(self) -> dict[str, np.ndarray]:
        """Ground truth per variant ("q", "qdot", "current", "torque" are (B,) arrays)."""
        self.batch.forward()
        if self._laws is None:
            layouts = [_Layout(m, p) for m, p in zip(self.models, self.variants)]
            self._laws = np.array([motor_law(p, m, lay) for p, m, lay in zip(self.variants, self.models, layouts)])
            self._current_act = np.array([lay.current_act for lay in layouts], dtype=np.int64)
        current = np.empty(self.nsim)
        self._loops.currents(self._ctrl, self._qvel, self._motor_dof, self._laws, self._act, self._current_act, current)
        return {"q": self.angle, "qdot": self.velocity, "current": current,
                "torque": self._qfrc_actuator[:, self._motor_dof].copy()}


class _NoiseBlocks:
    """Standard normal draws, one per variant per call, from each variant's own generator, drawn a
    block at a time (the same stream as single draws); variants without noise read 0."""

    def __init__(self, seeds: Sequence[int], noisy: Sequence[bool], block: int = 1024) -> None:
        self._rngs = [np.random.default_rng(s) if on else None for s, on in zip(seeds, noisy)]
        self._any = bool(np.any(noisy))
        self._block = block
        self._buf = np.zeros((block if self._any else 1, len(self._rngs)))  # (block, B): a call's draws, a row
        self._i = block if self._any else 0

    def next(self) -> np.ndarray:
        """(B,) this call's draws (a view, valid until the next call)."""
        if self._any:
            if self._i == self._block:
                for b, rng in enumerate(self._rngs):
                    if rng is not None:
                        self._buf[:, b] = rng.standard_normal(self._block)
                self._i = 0
            self._i += 1
        return self._buf[self._i - 1]  # no noise: the one row of zeros
