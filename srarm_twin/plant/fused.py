"""The fused tick: a twin run's ticks in compiled chunks (numba), for `run_loop`.

  ticks = fused_ticks(controller, daq, clock, safety, recorder)   # None: not this run
  k, failure = ticks.run(k, end, references)   # ticks k..end-1 in one compiled call

What it covers and why it is the same tick: docs/ARCHITECTURE.md ("A tick"). Without numba
(`AVAILABLE` False; also with $SRARM_NO_FUSED set, or inside `per_tick()`) run_loop runs every
tick in Python. Kernels are cached beside their modules.
"""

from __future__ import annotations

import contextlib
import ctypes
import glob
import os
from collections.abc import Callable, Iterator
from typing import Any

import mujoco
import numpy as np

from controllers.afir import AFIRController, compiled_afir_kernel
from controllers.conditioning import NAN_COMMAND, condition_kernel
from hardware import SafetyStage
from hardware.safety import COMMAND_CLAMPED, COMMAND_REFUSED, command_kernel

from srarm_twin.plant.twin import Twin
from srarm_twin.plant.daq import LockstepClock, TwinDAQ

try:
    import numba
    from llvmlite import ir
    from numba.extending import intrinsic
except ImportError:  # pragma: no cover - exercised by test_fused's no-numba subprocess
    numba = None

#: whether twin runs use the fused path ($SRARM_NO_FUSED set to anything: never; see `per_tick`)
AVAILABLE = numba is not None and os.environ.get("SRARM_NO_FUSED", "") == ""
#: ticks per compiled call at most (the log's chunk at 1 kHz; the progress callback's default)
CHUNK = 1000

# the chunk's stop codes (`FusedTicks.run` raises for each what the per-tick path raises)
_DONE, _MEASUREMENT, _CONTROLLER_INPUT, _CONTROLLER_NAN, _COMMAND = 0, 1, 2, 3, 4


def _mujoco_functions() -> dict[str, int]:
    """Addresses of the MuJoCo C functions the chunk calls, from the library the bindings load."""
    here = os.path.dirname(mujoco.__file__)
    found = sorted(glob.glob(os.path.join(here, "libmujoco.so*")) + glob.glob(os.path.join(here, "libmujoco*.dylib")))
    if not found:
        raise ImportError(f"libmujoco not found beside {mujoco.__file__}")
    lib = ctypes.CDLL(found[0])
    names = ("mj_step", "mj_checkPos", "mj_checkVel", "mj_checkAcc", "mj_forward", "mj_Euler", "mj_RungeKutta",
             "mj_implicit")
    return {name: ctypes.cast(getattr(lib, name), ctypes.c_void_p).value for name in names}


if AVAILABLE:
    @intrinsic
    def _c_call(typingctx, fn, m, d):
        """fn(m, d): a void C function of (mjModel*, mjData*) at address fn."""
        def codegen(context, builder, signature, args):
            i64 = ir.IntType(64)
            f = builder.inttoptr(args[0], ir.FunctionType(ir.VoidType(), [i64, i64]).as_pointer())
            builder.call(f, [args[1], args[2]])
            return context.get_dummy_value()
        return numba.types.void(numba.types.int64, numba.types.int64, numba.types.int64), codegen

    @intrinsic
    def _c_call_n(typingctx, fn, m, d, n):
        """fn(m, d, (int) n): mj_RungeKutta's signature."""
        def codegen(context, builder, signature, args):
            i64, i32 = ir.IntType(64), ir.IntType(32)
            f = builder.inttoptr(args[0], ir.FunctionType(ir.VoidType(), [i64, i64, i32]).as_pointer())
            builder.call(f, [args[1], args[2], builder.trunc(args[3], i32)])
            return context.get_dummy_value()
        return numba.types.void(*(numba.types.int64,) * 4), codegen

    from srarm_twin.plant.loops import delay_hold as _delay_hold, delay_write as _delay_write, drive as _drive
    from srarm_twin.plant.loops import reading as _reading
    from srarm_twin.plant.loops import motor_current as _current

    _jit = numba.njit(cache=True)
    _afir, _condition, _command = compiled_afir_kernel(), _jit(condition_kernel), _jit(command_kernel)

    @numba.njit(cache=True, nogil=True)
    def _physics_step(fn, m, d, fresh):
        """One physics step (Twin._steps): the rest of mj_step after its mj_forward where truth
        has just run it on this state and command (fresh), else mj_step."""
        if fresh and fn[7] != 0:
            _c_call(fn[6], m, d)
            if fn[8] > 0:
                _c_call_n(fn[7], m, d, fn[8])
            else:
                _c_call(fn[7], m, d)
        else:
            _c_call(fn[2], m, d)

    @numba.njit(cache=True, nogil=True)  # the GIL released: the log's hand-over threads run meanwhile
    def _chunk(k0, k1, refs, fn, lay, ch, law, qpos, qvel, ctrl, act, qfrc, noise,
               theta, theta_used, x, ctl, safe, log, rec, rec_w, out, hist, dk, dw, block):
        """Ticks k0..k1-1 of a twin run, refs (k1 - k0,) their references; returns the first tick not completed.

        fn: int64 [m, d, mj_step, checkPos, checkVel, forward, checkAcc, integrator, rk4_n].
        lay: int64 [qpos a, qpos b (-1: rigid), dof a, dof b, motor dof, current act (-1: law),
        substeps, read the hinge only, noisy, input delay]. ch: the chain's coefficients (K,)
        (`SignalChain.coefficients`' row). law: `twin.motor_law`. noise: the ticks' standard normal
        draws (when noisy). theta, theta_used, x: the AFIR state (`afir_kernel`). ctl: float64
        [alpha, gamma, eps, u_max, max_change, u_prev, error]. safe: [low, high, bound]. log:
        record and read ground truth. rec: (8, CHUNK) rows r, y, u, error, q, qdot, current,
        torque by tick - k0; rec_w: (CHUNK, N) the weights that computed u. hist, dk, dw,
        block: the input delay's (`DelayLine`, one variant: its ring (depth,), [its tick, m]
        int64, [before] + each substep's weight, the drive over each substep (J,)), when lay[9].
        out: float64 [stop code, tick, the reading or command that stopped it, clamps, first
        clamp's tick, its volts, noise draws used]."""
        m, d, substeps = fn[0], fn[1], lay[6]
        nz = clamps = code = 0
        k = k0
        while k < k1:
            i = k - k0
            # read: the twin's sensor through its chain (Twin.measure)
            angle = qpos[lay[0]] if lay[7] or lay[1] < 0 else qpos[lay[0]] + qpos[lay[1]]
            w = 0.0
            if lay[8]:
                w = noise[nz]
                nz += 1
            y = _reading(angle, w, ch)
            out[2] = y
            if y - y != 0.0:  # SafetyStage.check_measurement
                code = _MEASUREMENT
                break
            # the controller: AFIRController.step
            r = refs[i]
            e = r - y
            if e - e != 0.0:
                code = _CONTROLLER_INPUT
                break
            u_raw = _afir(theta, theta_used, x, e, ctl[0], ctl[1], ctl[2])
            ctl[6] = e
            if u_raw != u_raw:
                code = _CONTROLLER_NAN
                break
            c = _condition(u_raw, ctl[5], ctl[3], ctl[4])
            ctl[5] = c
            # the safety stage's command policy (SafetyStage.filter_command)
            verdict, u = _command(c, safe[0], safe[1], safe[2])
            if verdict == COMMAND_REFUSED:
                out[2] = c
                code = _COMMAND
                break
            if verdict == COMMAND_CLAMPED:
                if clamps == 0:
                    out[4], out[5] = k, c
                clamps += 1
            # write: Twin.apply_command (no coasting bridge)
            drive = _drive(u, ch)
            if lay[9]:  # DelayLine.write, one variant
                _delay_write(drive, hist, dk[0], dk[1], dw[1:], dw[0], block)
                ctrl[0] = block[0]
            else:
                ctrl[0] = drive
            fresh = False
            if log:
                rec[0, i], rec[1, i], rec[2, i], rec[3, i] = r, y, u, e
                rec_w[i, :] = theta_used
                # ground truth (Twin.truth): the step's own forward dynamics, run here
                _c_call(fn[3], m, d)
                _c_call(fn[4], m, d)
                _c_call(fn[5], m, d)
                if lay[1] < 0:
                    rec[4, i], rec[5, i] = qpos[lay[0]], qvel[lay[2]]
                else:
                    rec[4, i], rec[5, i] = qpos[lay[0]] + qpos[lay[1]], qvel[lay[2]] + qvel[lay[3]]
                rec[6, i] = act[lay[5]] if lay[5] >= 0 else _current(ctrl[0], qvel[lay[4]], law[0], law[1], law[2],
                                                                     law[3], law[4], law[5], law[6], law[7])
                rec[7, i] = qfrc[lay[4]]
                fresh = True
            if lay[9]:  # Twin.advance with a delay: each substep's drive
                for j in range(substeps):
                    if block[j] != ctrl[0]:
                        ctrl[0] = block[j]
                        fresh = False
                    _physics_step(fn, m, d, fresh)
                    fresh = False
                _delay_hold(hist, dk[0], dk[1], dw[1:], dw[0], block)  # DelayLine.tick
                dk[0] += 1
                ctrl[0] = block[0]
            else:
                _physics_step(fn, m, d, fresh)
                for _ in range(substeps - 1):
                    _c_call(fn[2], m, d)
            k += 1
        out[0] = code
        out[1] = k
        out[3] = clamps
        out[6] = nz
        return k


@contextlib.contextmanager
def per_tick() -> Iterator[None]:
    """Within the block, runs take the per-tick Python path (the benchmark's baseline lever)."""
    global AVAILABLE
    was, AVAILABLE = AVAILABLE, False
    try:
        yield
    finally:
        AVAILABLE = was


def fused_ticks(controller: Any, daq: TwinDAQ, clock: Any, safety: Any, recorder: Any,
                feeds: Any = None) -> FusedTicks | None:
    """The fused path for this run, or None where a part is not one the chunk knows (another DAQ, clock,
    safety stage or controller, a batch, recorded inputs, a coasting bridge, angle-only truth, a
    recorder without `record_block`, no numba)."""
    twin = getattr(daq, "twin", None)
    known = (AVAILABLE and feeds is None and type(daq) is TwinDAQ and type(twin) is Twin and not daq._angle_only
             and type(clock) is LockstepClock and clock.twin is twin and type(safety) is SafetyStage
             and type(controller) is AFIRController and controller.batch is None
             and (recorder is None or hasattr(recorder, "record_block")) and not twin._coast
             and twin.model.nhistory == 0)
    return FusedTicks(controller, twin, clock, safety, recorder) if known else None


class FusedTicks:
    """Chunks of one run's ticks (see the module docstring); `run` is what run_loop calls."""

    def __init__(self, controller: AFIRController, twin: Twin, clock: LockstepClock, safety: SafetyStage,
                 recorder: Any) -> None:
        self.controller, self.twin, self.clock, self.safety, self.recorder = controller, twin, clock, safety, recorder
        # the chunk's view of the twin (see `_chunk`)
        f, layout, d = _FUNCTIONS, twin._layout, twin.data
        qa, da = layout.angle_qpos, layout.angle_dof
        integ, rk4_n = twin._integrate, twin._integrate_args[0] if twin._integrate_args else 0  # twin._INTEGRATE's
        self._fn = np.array([twin.model._address, d._address, f["mj_step"], f["mj_checkPos"], f["mj_checkVel"],
                             f["mj_forward"], f["mj_checkAcc"], f[integ.__name__] if integ else 0, rk4_n], np.int64)
        self._lay = np.array([qa[0], qa[1] if len(qa) > 1 else -1, da[0], da[1] if len(da) > 1 else -1,
                              layout.motor_dof, layout.current_act, twin.substeps, twin._encoder_at_hinge,
                              twin._noisy, twin._delay is not None], dtype=np.int64)
        self._ch, self._law = twin._row, np.array(twin._law, dtype=np.float64)
        self._views = (d.qpos, d.qvel, d.ctrl, d.act, d.qfrc_actuator)
        cfg, out, rng = controller.config, controller._out, safety.output_range
        self._ctl = np.array([cfg.step_size, cfg.leakage, cfg.eps, out.u_max, out.max_change, 0.0, 0.0])
        self._safe = np.array([rng.low, rng.high, safety.command_bound])
        self._rec, self._rec_w = np.empty((8, CHUNK)), np.empty((CHUNK, cfg.taps))
        self._out = np.zeros(7)
        self._no_noise = np.zeros(0)
        self._no_delay = (np.zeros(1), np.zeros(2, np.int64), np.zeros(2), np.zeros(1))

    def run(self, k: int, end: int, references: Any) -> tuple[int, Callable[[], None] | None]:
        """Ticks k..end-1 (at most CHUNK) of the run's references (n,) (a sequence that slices to an array).
        Returns (the first tick not completed, None) or, where tick j tripped or the controller failed,
        (j, a function that raises what the per-tick path raises there)."""
        ctl, twin, out = self.controller, self.twin, self._out
        end = min(end, k + CHUNK)
        refs = np.ascontiguousarray(references[k:end], dtype=np.float64)
        if refs.shape != (end - k,):
            raise ValueError(f"references must be one value per tick, got {refs.shape} for ticks {k}..{end - 1}")
        self._ctl[5], self._ctl[6] = ctl._out._u_prev, ctl._error
        noise = self._no_noise
        if twin._noisy:
            saved = twin._rng.bit_generator.state
            noise = twin._rng.standard_normal(end - k)
        out[:] = 0.0
        qpos, qvel, ctrl, act, qfrc = self._views
        line = twin._delay  # its arrays as they are now (a reset replaces them)
        hist, dk, dw, block = self._no_delay if line is None else (
            line.hist[0], np.array([line.k, line.m[0]], np.int64),
            np.concatenate([line.before[:1], line.w[0]]), twin._block)
        reached = _chunk(k, end, refs, self._fn, self._lay, self._ch, self._law, qpos, qvel, ctrl, act, qfrc,
                         noise, ctl._theta, ctl._theta_used, ctl._x, self._ctl, self._safe, self.recorder is not None,
                         self._rec, self._rec_w, out, hist, dk, dw, block)
        if line is not None:
            line.k = int(dk[0])
        code, used = int(out[0]), int(out[6])
        if twin._noisy and used < end - k:  # the stream as far as the ticks read it
            twin._rng.bit_generator.state = saved
            twin._rng.standard_normal(used)
        ctl._out._u_prev, ctl._error = float(self._ctl[5]), float(self._ctl[6])
        twin._drive = float(ctrl[0])
        twin._fresh = False
        self.clock._k = reached  # the lockstep clock's count, as its tick() keeps it
        self.clock.stats.ticks += reached - k
        if out[3]:
            self.safety.note_clamps(int(out[4]), float(out[5]), int(out[3]))
        if self.recorder is not None and reached > k:
            c = reached - k
            rec = self._rec
            self.recorder.record_block(k, {
                "reference": rec[0, :c], "measurement": rec[1, :c], "command": rec[2, :c],
                "s.error": rec[3, :c], "s.weights": self._rec_w[:c],
                "t.q": rec[4, :c], "t.qdot": rec[5, :c], "t.current": rec[6, :c], "t.torque": rec[7, :c]})
        if code == _DONE:
            return reached, None
        return reached, self._failure(code, reached, float(refs[reached - k]), float(out[2]))

    def _failure(self, code: int, tick: int, r: float, value: float) -> Callable[[], None]:
        """What the per-tick path raises at tick for a chunk's stop code."""
        safety, controller = self.safety, self.controller

        def fail() -> None:
            if code == _MEASUREMENT:
                safety.check_measurement(tick, value)
            elif code == _COMMAND:
                safety.filter_command(tick, value)
            else:
                try:
                    if code == _CONTROLLER_INPUT:
                        controller.step(r, value)
                    raise ValueError(NAN_COMMAND)
                except BaseException as exc:
                    exc.add_note(f"raised by the controller at tick {tick}")
                    raise
            raise AssertionError(f"fused chunk stop code {code} at tick {tick} raised nothing")

        return fail


_FUNCTIONS = _mujoco_functions() if AVAILABLE else {}
