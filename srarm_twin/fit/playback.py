"""The twin driven by a recording: open-loop replay, restarted windows, and closed-loop rerun.

  angles = replay(variants, t, u, q0=y[0], qd0=0.0)                         # (B, n), rad
  angles = replay(variants, t, u, segments=windows(t, 1.0), q0=..., qd0=...)  # restarted windows
  out = rerun(variants, reference_rad, period=2e-3, controller=ctl, q0=0.0)  # closed loop

B parameter variants run together on `mujoco.batch.Batch` (one compiled model each). A recorded
command is held from its instant to the next (0 V before the first); each physics step gets its
mean (`HeldSignal.average`, with the input delay). Predicted angles are the sensor's view without
noise or ADC: q + sensor.offset / sensor.volts_per_rad, rad (docs/ARCHITECTURE.md, "Fitting")."""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
import numpy.typing as npt

from srarm_twin.core.metrics import uniform_grid
from srarm_twin.plant.chain import HeldSignal, SignalChain
from srarm_twin.plant.model import compile_model
from srarm_twin.core.params import TwinParams
from srarm_twin.experiments.loop import TickArrays, run_loop
from srarm_twin.plant.twin import BatchTwin, Twin, TwinError, shared_layout
from srarm_twin.plant.daq import TwinDAQ

class PlaybackError(ValueError):
    """A recording or variant set the playback cannot run."""


# --------------------------------------------------------------------------- variants
@dataclass
class Variants:
    """B parameter sets compiled for playback, their chains stacked into (B,) coefficients."""

    params: list[TwinParams]
    models: list[mujoco.MjModel]
    chain: SignalChain
    delay: np.ndarray           # (B,) s
    offset_rad: np.ndarray      # (B,) sensor.offset / volts_per_rad
    timestep: float

    @property
    def size(self) -> int:
        return len(self.params)


def model_params(params: TwinParams, *, timestep: float | None = None) -> TwinParams:
    """The parameters a playback model is compiled from: sim.timestep replaced by `timestep`
    when given."""
    return params if timestep is None else params.with_values({"sim.timestep": timestep})


def prepare_variants(variants: Sequence[TwinParams], *, timestep: float | None = None,
                     models: Sequence[mujoco.MjModel] | None = None) -> Variants:
    """Compile every parameter set (see `model_params`; or take `models`, one per set,
    compiled from `model_params(p, timestep=...)`) and check they share one model layout."""
    if not variants:
        raise PlaybackError("playback needs at least one parameter set")
    params = list(variants)
    models = [compile_model(model_params(p, timestep=timestep)) for p in params] if models is None else list(models)
    if len(models) != len(params):
        raise PlaybackError(f"{len(params)} parameter sets but {len(models)} models")
    steps = {m.opt.timestep for m in models}
    if len(steps) != 1:
        raise PlaybackError(f"variants have different sim.timestep {sorted(steps)}; use one")
    try:
        shared_layout(models, params)
    except TwinError as exc:
        raise PlaybackError(str(exc)) from None
    return Variants(params, models, SignalChain.stack([SignalChain(p) for p in params]),
                    np.array([p.amplifier.delay for p in params]),
                    np.array([p.sensor.offset / p.sensor.volts_per_rad for p in params]), float(steps.pop()))


# --------------------------------------------------------------------------- open loop
def windows(times: npt.ArrayLike, length: float) -> list[tuple[int, int]]:
    """Consecutive index ranges [i0, i1) of about `length` s each covering times (n,);
    a short remainder joins the last window."""
    t = np.asarray(times, dtype=float)
    if not length > 0:
        raise PlaybackError(f"window length must be > 0 s, got {length!r}")
    edges = np.searchsorted(t, t[0] + length * np.arange(1, int((t[-1] - t[0]) / length) + 1), side="left")
    bounds = sorted({0, t.size, *(int(e) for e in edges if 0 < e < t.size)})
    segs = list(zip(bounds[:-1], bounds[1:]))
    if len(segs) > 1 and (t[segs[-1][1] - 1] - t[segs[-1][0]]) < 0.5 * length:
        segs[-2:] = [(segs[-2][0], segs[-1][1])]
    return [s for s in segs if s[1] - s[0] >= 2]


def replay(variants: Sequence[TwinParams] | Variants, times: npt.ArrayLike, command: npt.ArrayLike, *,
           q0: npt.ArrayLike, qd0: npt.ArrayLike = 0.0, segments: Sequence[tuple[int, int]] | None = None,
           fit_initial_to: npt.ArrayLike | None = None, fit_velocity: bool = False,
           initial_out: dict | None = None) -> np.ndarray:
    """Open-loop predictions of the measured angle at the recorded instants, rad.

    times, command: (n,) the recording's instants (s) and commands at the DAQ seam, each
    held until the next instant. segments: index ranges [i0, i1); each is simulated from
    its own initial state (q0[s], qd0[s]): measured angle (rad) and velocity (rad/s) at
    t[i0] (scalars broadcast). Default: one segment over the whole recording.

    fit_initial_to: the measured angle (n,) rad; then each segment's initial angle (with
    fit_velocity its velocity too) is corrected by the δq (δv) that fits it best to first order
    (one more rollout each gives the sensitivity). With gear backlash the play's start position
    is chosen among centred and either contact, by the residual after the correction.
    initial_out, a dict, receives "dq", "dv": (B, S) the corrections.
    Returns (B, n): predictions at every instant inside a segment, nan elsewhere.
    """
    v = variants if isinstance(variants, Variants) else prepare_variants(variants)
    t = np.asarray(times, dtype=float)
    u = np.asarray(command, dtype=float)
    if t.ndim != 1 or u.shape != t.shape or t.size < 2:
        raise PlaybackError(f"replay needs (n,) times and commands, n >= 2, got shapes {t.shape} and {u.shape}")
    segs = [(0, t.size)] if segments is None else list(segments)
    ns = len(segs)
    q0, qd0 = (np.broadcast_to(np.asarray(x, dtype=float), (ns,)) for x in (q0, qd0))
    fit = fit_initial_to is not None
    eq, ev = 1e-4, 1e-3
    groups = (3 if fit_velocity else 2) if fit else 1       # the state, then its perturbations
    plays = (0.0, -0.5, 0.5) if fit and any(p.gear.backlash > 0 for p in v.params) else (0.0,)
    sim_q0 = np.tile(np.concatenate([q0, q0 + eq, q0][:groups]), len(plays))
    sim_qd0 = np.tile(np.concatenate([qd0, qd0, qd0 + ev][:groups]), len(plays))
    sim_play = np.repeat(plays, groups * ns)                 # fraction of each variant's backlash
    sim_segs = segs * groups * len(plays)
    nsim = len(sim_segs)
    h = v.timestep
    starts = np.array([t[a] for a, _ in sim_segs])
    nstep = max(1, int(max(math.ceil((t[b - 1] - t[a]) / h - 1e-9) for a, b in segs)))
    # each variant's drive at the instants, (B, n); before the first one 0 V, the DAQ's safe state
    drive = v.chain.command_to_ctrl(np.broadcast_to(u[:, None], (u.size, v.size))).T
    held = HeldSignal(t, drive, before=v.chain.command_to_ctrl(np.zeros(v.size)))
    # control (B, S, N): the mean drive over each physics step of each segment
    step_starts = (starts[:, None] + np.arange(nstep)[None, :] * h).ravel()
    control = held.average(step_starts, h, v.delay).reshape(v.size, nsim, nstep)
    threads = min(os.cpu_count() or 1, v.size * nsim)
    twin = BatchTwin([p for p in v.params for _ in range(nsim)], control_period=h, nthread=threads,
                     models=[m for m in v.models for _ in range(nsim)])
    initial = np.tile(sim_q0, v.size) - np.repeat(v.offset_rad, nsim)
    backlash = np.array([p.gear.backlash for p in v.params])
    twin.reset(angle=initial, velocity=np.tile(sim_qd0, v.size), play=np.outer(backlash, sim_play).ravel())
    angle = twin.rollout(control.reshape(v.size * nsim, nstep))           # (B·S, N): at t0 + (j+1)h
    traj = np.concatenate([initial[:, None], angle], axis=1) + np.repeat(v.offset_rad, nsim)[:, None]
    tgrid = np.arange(nstep + 1)

    def at(k: int, s: int) -> np.ndarray:
        a, e = sim_segs[s]
        return np.interp((t[a:e] - starts[s]) / h, tgrid, traj[k * nsim + s])

    out = np.full((v.size, t.size), np.nan)
    dq, dv = np.zeros((2, v.size, ns))
    y = None if not fit else np.asarray(fit_initial_to, dtype=float)
    for s, (a, e) in enumerate(segs):
        for k in range(v.size):
            tries = []
            for i in range(len(plays)):
                first = i * groups * ns + s
                base = at(k, first)
                d = np.zeros(2)
                if fit:
                    cols = [(at(k, first + j * ns) - base) / step for j, step in ((1, eq), (2, ev))[:groups - 1]]
                    A = np.stack(cols, axis=1)
                    r = y[a:e] - base
                    if np.isfinite(A).all() and np.isfinite(r).all():
                        ata = A.T @ A
                        ata += 1e-9 * max(float(np.trace(ata)), 1e-12) * np.eye(A.shape[1])
                        d[: A.shape[1]] = np.linalg.solve(ata, A.T @ r)
                        base = base + A @ d[: A.shape[1]]
                miss = float(np.sum((y[a:e] - base) ** 2)) if fit else 0.0
                tries.append((miss, base, d))
            _, out[k, a:e], (dq[k, s], dv[k, s]) = min(tries, key=lambda x: x[0])     # the first best play
    if initial_out is not None:
        initial_out["dq"], initial_out["dv"] = dq, dv
    return out


# --------------------------------------------------------------------------- closed loop
@dataclass(frozen=True)
class RerunResult:
    """A closed-loop rerun at the tick instants k·period, s. angle: (B, K) the twin's
    angle (noise-free sensor view, rad); measurement: (B, K) what the controller read (V);
    command: (B, K) what it wrote (V); reference: (K,) or (K, B) the reference angle, rad."""

    time: np.ndarray
    angle: np.ndarray
    measurement: np.ndarray
    command: np.ndarray
    reference: np.ndarray


def rerun_model_timestep(period: float, timestep: float) -> float | None:
    """The `timestep` argument of `model_params` for a rerun at period: None where timestep
    divides the period, else the largest step below timestep that does, s."""
    h = period / max(1, math.ceil(period / timestep - 1e-9))
    return None if math.isclose(h, timestep, rel_tol=1e-12) else h


def rerun(variants: Sequence[TwinParams] | Variants, reference: npt.ArrayLike, *, period: float,
          controller: object, q0: npt.ArrayLike = 0.0, qd0: npt.ArrayLike = 0.0,
          inputs: Mapping[str, npt.ArrayLike] | None = None, reset_controller: bool = True) -> RerunResult:
    """The recorded reference drives `controller` around each variant through `run_loop`.

    reference: (K,) reference angle at the ticks, rad, shared, or (K, B) one per variant (given
    to the controller in the sensor's volts, volts_per_rad · r, per variant). q0, qd0: the
    initial measured angle (sensor frame, rad) and velocity (rad/s), scalars or (B,).
    reset_controller: False keeps the controller's state as given (e.g. warmed up on a
    recording's history). controller: a batched Controller (batch = B, dt = period) or a callable
    B -> such a controller (called with None for one variant: a single-copy controller on the
    scalar `Twin`, bit for bit a batch of one). inputs: name -> (K,) recorded signals at the
    ticks, for a controller that reads them (`Controller.inputs`). Raises PlaybackError: a
    reference, batch or dt that does not fit, or a loop that stopped early."""
    v = variants if isinstance(variants, Variants) else prepare_variants(
        variants, timestep=rerun_model_timestep(period, variants[0].sim.timestep))
    factory = callable(controller) and not hasattr(controller, "step")
    r_rad = np.asarray(reference, dtype=float)
    if not (r_rad.ndim == 1 or (r_rad.ndim == 2 and r_rad.shape[1] == v.size)):
        raise PlaybackError(f"rerun reference must be (K,) or (K, {v.size}), got shape {r_rad.shape}")
    nk = r_rad.shape[0]
    single = factory and v.size == 1
    ctl = controller(None if single else v.size) if factory else controller
    if getattr(ctl, "batch", None) != (None if single else v.size):
        raise PlaybackError(f"the rerun controller must be a batch of {v.size} copies, "
                            f"got batch={getattr(ctl, 'batch', None)}")
    if not math.isclose(ctl.dt, period, rel_tol=1e-9):
        raise PlaybackError(f"controller dt ({ctl.dt:g} s) must equal the rerun period ({period:g} s)")
    angle0 = np.broadcast_to(np.asarray(q0, dtype=float) - v.offset_rad, (v.size,))
    velocity0 = np.broadcast_to(np.asarray(qd0, dtype=float), (v.size,))
    refs = (r_rad if r_rad.ndim == 2 else r_rad[:, None]) * np.asarray(v.chain.volts_per_rad)      # (K, B) V
    if single:
        twin: Twin | BatchTwin = Twin(v.params[0], control_period=period, model=v.models[0])
        twin.reset(angle=float(angle0[0]), velocity=float(velocity0[0]))
        refs = refs[:, 0]
        inputs = None if inputs is None else {k: (a if np.ndim(a) == 1 else np.asarray(a)[:, 0])
                                              for k, a in inputs.items()}
    else:
        threads = 1 if v.size < 8 else min(os.cpu_count() or 1, v.size)   # the batch's hand-off pays from a few
        twin = BatchTwin(v.params, control_period=period, nthread=threads, models=v.models)
        twin.reset(angle=angle0, velocity=velocity0)
    trace = TickArrays(nk, v.size)
    if reset_controller:
        ctl.reset()
    with TwinDAQ(twin, url="twin://rerun", truth="angle") as daq:
        result = run_loop(ctl, daq, daq.native_clock(period), refs, recorder=trace, inputs=inputs)
    if not result.completed:
        raise PlaybackError(f"the rerun stopped at tick {result.ticks} of {nk}: {result.detail}")
    return RerunResult(np.arange(nk) * period, trace.q.T + v.offset_rad[:, None], trace.y.T, trace.u.T, r_rad)


# --------------------------------------------------------------------------- state estimates
def smooth_state(times: npt.ArrayLike, angle: npt.ArrayLike, *, window: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """(angle rad, velocity rad/s), (n,) each, at times (n,) from a quantised, noisy angle (n,): a
    Savitzky–Golay fit (quadratic over `window` s, centred) on a uniform grid at the median period."""
    from scipy.signal import savgol_filter

    t = np.asarray(times, dtype=float)
    y = np.asarray(angle, dtype=float)
    grid, dt = uniform_grid(t)
    m = grid.size
    yg = np.interp(grid, t, y)
    npts = min(max(5, int(round(window / dt)) | 1), m if m % 2 else m - 1)      # odd, at most the grid
    if npts < 3:
        return y.copy(), np.gradient(y, t)
    pos, vel = (savgol_filter(yg, npts, 2, deriv=d, delta=dt, mode="interp") for d in (0, 1))
    return np.interp(t, grid, pos), np.interp(t, grid, vel)
