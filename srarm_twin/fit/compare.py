"""Twin against real: one recording, one parameter set, three ways of driving the twin.

  rec = load_recording("real.csv", mapping="rig.toml")
  result = compare(rec, load_params("gkeiel-servo"), CompareConfig(mode="rerun"))
  result.metrics["angle"].fit, result.metrics["command"].lag
  write_comparison(result, Path("runs/cmp"))          # compare.json, compare.png

Modes: rerun (closed loop, the recorded reference into a controller around the twin; the
primary one), replay (the recorded command, held, open loop), windows (short replays from the
measured state). Angles in rad, sensor frame: the recording's offset is kept and the twin's
angle is what its own sensor reads (offset, noise, ADC); calibration fits the noise-free view."""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from controllers import make_controller

from srarm_twin.core.jsonout import JsonRecord, write_json
from srarm_twin.core.metrics import (SignalMetrics, find_steps, hold_level, lowpass, nrmse_fit, signal_metrics,
                                     step_table, uniform_grid)
from srarm_twin.core.params import TwinParams
from srarm_twin.plant.chain import HeldSignal
from srarm_twin.fit.playback import prepare_variants, replay, rerun, rerun_model_timestep, smooth_state, windows
from srarm_twin.fit.recording import Recording
from srarm_twin.core.userinput import did_you_mean

Mode = Literal["rerun", "replay", "windows"]
MODES: tuple[str, ...] = ("rerun", "replay", "windows")
INITIAL: tuple[str, ...] = ("angle", "state", "measured")


class CompareError(ValueError):
    """A recording and a parameter set that cannot be compared as asked."""


RecordingLike = Recording
"""What comparison reads (calibrate's name for it)."""


@dataclass(frozen=True)
class CompareConfig:
    """How to drive the twin. mode: rerun | replay | windows. controller: a registered name or
    "module:Class" for rerun (None: the recording's metadata, then `srarm_twin.rigs`).
    controller_config: TOML file/text or mapping. window: windows' length, s. rate: rerun's
    control rate, Hz (None: the recording's). delay: input delay, s (None: amplifier.delay).
    velocity_window: smoothing span of windows' initial velocity, s. initial: replay/windows
    start "angle" (measured, angle offset fitted to first order), "state" (angle and velocity
    fitted) or "measured". after: s, also report the figures from this instant. command_cutoff:
    Hz, low-pass of the "command_lowpass" fit. restart: s, rerun only: also closed-loop windows
    of this length (`restarted_rerun`)."""

    mode: Mode = "rerun"
    controller: str | None = None
    controller_config: str | Mapping[str, Any] | None = None
    window: float = 1.0
    rate: float | None = None
    delay: float | None = None
    velocity_window: float = 0.1
    initial: str = "angle"
    after: float | None = None
    command_cutoff: float = 10.0
    restart: float | None = None

    def __post_init__(self) -> None:
        if self.after is not None and not math.isfinite(self.after):
            raise CompareError(f"after must be a finite instant, s, got {self.after!r}")
        if self.restart is not None and not (self.restart > 0 and self.mode == "rerun"):
            raise CompareError(f"restart (closed-loop windows, s) must be > 0 and needs mode rerun, got "
                               f"{self.restart!r} with mode {self.mode!r}")
        if not (self.command_cutoff > 0):
            raise CompareError(f"command_cutoff must be > 0 Hz, got {self.command_cutoff!r}")
        if self.initial not in INITIAL:
            raise CompareError(f"initial must be one of {', '.join(INITIAL)}, got {self.initial!r}")
        if self.mode not in MODES:
            hint = did_you_mean(str(self.mode), MODES)
            raise CompareError(f"mode must be one of {', '.join(MODES)}, got {self.mode!r}{hint}")
        if not (self.window > 0):
            raise CompareError(f"window must be > 0 s, got {self.window!r}")
        if self.rate is not None and not (self.rate > 0):
            raise CompareError(f"rate must be > 0 Hz, got {self.rate!r}")
        if self.delay is not None and not (self.delay >= 0):
            raise CompareError(f"delay must be >= 0 s, got {self.delay!r}")
        if not (self.velocity_window > 0):
            raise CompareError(f"velocity_window must be > 0 s, got {self.velocity_window!r}")


@dataclass(frozen=True)
class AfterFigures(JsonRecord):
    """Every signal's figures (`SignalMetrics`) from `time` s of the recording's time on
    (CompareConfig.after), the twin still run from the start."""

    time: float
    metrics: dict[str, SignalMetrics]


@dataclass(frozen=True)
class RestartFit(JsonRecord):
    """Closed-loop windows restarted from one start state: the median angle fit %, NaN when no
    window moves, and each window {t0, t1 (s), fit (%), q0 (rad), qd0 (rad/s)}."""

    fit_median: float
    windows: list[dict[str, float]]


@dataclass(frozen=True)
class Restarted(JsonRecord):
    """CompareConfig.restart's closed-loop windows of `window` s, from the measured and the fitted start."""

    window: float
    measured_start: RestartFit
    fitted_start: RestartFit


@dataclass
class Comparison:
    """The result. time: (n,) the recording's instants, s. real/twin: per signal ("angle",
    rad; "command", the seam's unit, rerun only) the (n,) arrays compared. metrics: per signal.
    steps: real and twin step figures. windows: per window {t0, t1, fit} (windows mode)."""

    name: str
    mode: str
    params: TwinParams
    time: np.ndarray
    real: dict[str, np.ndarray]
    twin: dict[str, np.ndarray]
    metrics: dict[str, SignalMetrics]
    reference: np.ndarray | None = None
    steps: list[dict[str, Any]] = field(default_factory=list)
    windows: list[dict[str, float]] = field(default_factory=list)
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def after(self) -> AfterFigures | None:
        """The figures after CompareConfig.after s (None without it)."""
        return self.info.get("after")

    @property
    def restarted(self) -> Restarted | None:
        """The restarted closed-loop windows (None without CompareConfig.restart)."""
        return self.info.get("restarted")

    @property
    def window_fit_median(self) -> float | None:
        """The median angle fit % of the windows (windows mode; None in other modes)."""
        return self.info.get("window_fit_median")

    def to_dict(self) -> dict[str, Any]:
        """Every figure, JSON-ready (compare.json)."""
        return {
            "recording": self.name,
            "mode": self.mode,
            "params": self.params.name,
            "samples": int(self.time.size),
            "duration": float(self.time[-1] - self.time[0]),
            "metrics": {k: m.to_dict() for k, m in self.metrics.items()},
            "steps": self.steps,
            "windows": self.windows,
            **self.info,
        }


# --------------------------------------------------------------------------- checks
def check_recording(rec: RecordingLike) -> None:
    """CompareError for a recording of fewer than 2 samples (a Recording checks the rest)."""
    if len(rec.time) < 2:
        raise CompareError(f"recording {rec.name!r} needs at least 2 samples, got {len(rec.time)}")


def time_span(rec: RecordingLike, t0: float | None, t1: float | None) -> RecordingLike:
    """The part of rec within [t0, t1] s (None: its own start or end); a clear error where the
    span does not overlap the recording or leaves fewer than 2 samples."""
    if t0 is None and t1 is None:
        return rec
    t = rec.time
    lo = float(t[0]) if t0 is None else float(t0)
    hi = float(t[-1]) if t1 is None else float(t1)
    if not hi > lo:
        raise CompareError(f"time span {lo:g}..{hi:g} s is empty (the end must be after the start)")
    if hi < t[0] or lo > t[-1]:
        raise CompareError(f"time span {lo:g}..{hi:g} s does not overlap recording {rec.name!r}, "
                           f"which spans {t[0]:g}..{t[-1]:g} s")
    if (n := int(np.count_nonzero((t >= lo) & (t <= hi)))) < 2:
        raise CompareError(f"time span {lo:g}..{hi:g} s holds {n} sample(s) of {rec.name!r}; need 2")
    return rec.window(lo, hi)


def _with_delay(params: TwinParams, delay: float | None) -> TwinParams:
    return params if delay is None else params.with_values({"amplifier.delay": float(delay)})


def model_timestep(rec: RecordingLike, params: TwinParams, config: CompareConfig) -> float | None:
    """The physics step the playback models of rec need (None: params' own): a rerun's step
    divides its control period."""
    if config.mode != "rerun":
        return None
    return rerun_model_timestep(rerun_period(rec, config), params.sim.timestep)


def rerun_period(rec: RecordingLike, config: CompareConfig) -> float:
    """A rerun's control period, s: 1/config.rate, else the recording's metadata `period` (or
    1/`rate`), else the median of its time steps."""
    if config.rate:
        return 1.0 / config.rate
    meta = _meta(rec)
    for key, conv in (("period", float), ("rate", lambda v: 1.0 / float(v))):
        try:
            value = conv(meta[key])
        except (KeyError, TypeError, ValueError, ZeroDivisionError):
            continue
        if value > 0 and math.isfinite(value):
            return value
    return rec.period


def _meta(rec: RecordingLike) -> dict[str, Any]:
    """The recording's metadata, with the "srarm" record of an MCAP run of this project
    (controller, controller_config, rate, period, params) merged in."""
    return {**rec.meta.get("srarm", {}), **{k: v for k, v in rec.meta.items() if k != "srarm"}}


def recording_params(rec: RecordingLike) -> TwinParams | None:
    """The parameter set an MCAP run of this project was made with (None for other sources)."""
    text = _meta(rec).get("params")
    return TwinParams.from_toml(text, origin=f"{rec.name} metadata") if isinstance(text, str) else None


def resolve_controller(rec: RecordingLike, config: CompareConfig) -> tuple[str, Any]:
    """(controller name, config) for a rerun: the one asked for, else the recording's metadata
    ("controller", "controller_config"), else a documented rig law (srarm_twin.rigs)."""
    if config.controller:
        return config.controller, config.controller_config
    meta = _meta(rec)
    if meta.get("controller"):
        return str(meta["controller"]), config.controller_config or meta.get("controller_config") or None
    from srarm_twin.rigs.gkeiel import run_controller

    for key in filter(None, (meta.get("source"), meta.get("path"), rec.name)):
        try:
            name, cfg = run_controller(str(key))
        except LookupError:
            continue
        return name, config.controller_config or cfg
    raise CompareError(
        f"rerun needs the controller the rig ran: recording {rec.name!r} names none in its metadata; "
        "give one (--controller NAME or module:Class, with --config FILE)")


# --------------------------------------------------------------------------- the three modes
def measured_state(rec: RecordingLike, window: float) -> tuple[np.ndarray, np.ndarray]:
    """(angle rad, velocity rad/s), (n,) each, at the recording's instants: as recorded where it
    has a velocity, else both from `smooth_state` (Savitzky–Golay) over `window` s."""
    if rec.velocity is not None:
        return rec.angle, rec.velocity
    return smooth_state(rec.time, rec.angle, window=window)


def predict(rec: RecordingLike, params: TwinParams, config: CompareConfig, *,
            variants: list[TwinParams] | None = None, models: list[Any] | None = None) -> dict[str, Any]:
    """The twin's predictions at the recording's instants for one or more variants.

    variants: parameter sets (default [params]); models: their compiled playback models, or None.
    Returns {"angle": (B, n) true angle, sensor frame, no noise/ADC; "measured": (B, n) the twin's
    sensor reading in rerun, else None; "command": (B, n) or None; "windows"; "controller": (name,
    config) or None; "period": rerun period, s, or None}."""
    check_recording(rec)
    out: dict[str, Any] = {"command": None, "measured": None, "windows": None, "controller": None, "period": None}
    if config.mode == "rerun":
        return {**out, **predict_reruns([rec], config, variants or [params], models)[0]}
    vs = [_with_delay(p, config.delay) for p in (variants or [params])]
    vs = vs if models is None else prepare_variants(vs, models=models)
    t, y = rec.time, rec.angle
    if config.mode == "windows":
        segs = windows(t, config.window)
        q0, qd0 = (x[[a for a, _ in segs]] for x in measured_state(rec, config.velocity_window))
    else:
        segs, q0, qd0 = None, y[0], rec.velocity[0] if rec.velocity is not None else 0.0
    out["angle"] = replay(vs, t, rec.command, q0=q0, qd0=qd0, segments=segs, initial_out=out,
                          fit_initial_to=y if config.initial in ("angle", "state") else None,
                          fit_velocity=config.initial == "state")
    out["windows"] = segs
    return out


def predict_reruns(recs: list[RecordingLike], config: CompareConfig, variants: list[TwinParams],
                   models: list[Any] | None = None) -> list[dict[str, Any]]:
    """`predict`'s rerun of recordings of one controller and period, every variant of every
    recording in one batch (a shorter recording's reference and inputs held at their last tick
    up to the longest one's: its own ticks cannot change). models: the variants' compiled
    playback models, or None. Returns per recording `predict`'s rerun entries, (B, n_r) each."""
    setups = [_rerun_setup(rec, config) for rec in recs]
    (period, name, ccfg, *_), nb, nk = setups[0], len(variants), max(s[3].size for s in setups)
    params = [_with_delay(p, config.delay) for p in variants] * len(recs)  # recording r: rows r·B..
    vs = prepare_variants(params, timestep=rerun_model_timestep(period, params[0].sim.timestep),
                          models=None if models is None else list(models) * len(recs))
    held = lambda a: np.repeat(np.append(a, np.full(nk - a.size, a[-1]))[:, None], nb, axis=1)  # noqa: E731
    inputs = {k: np.hstack([held(s[5][k]) for s in setups]) for k in setups[0][5]}
    res = rerun(vs, np.hstack([held(s[4]) for s in setups]), period=period, inputs=inputs,
                q0=np.repeat([r.angle[0] for r in recs], nb),
                controller=lambda b: make_controller(name, ccfg, dt=period, batch=b))
    vpr = np.asarray(vs.chain.volts_per_rad)[:, None]
    out = []
    for r, (rec, (_, _, _, ticks, _, _)) in enumerate(zip(recs, setups)):
        rows, k, t = slice(r * nb, (r + 1) * nb), ticks.size, rec.time
        out.append({"angle": np.array([np.interp(t, ticks, a[:k]) for a in res.angle[rows]]),
                    "command": HeldSignal(ticks, res.command[rows, :k]).at(t),
                    "measured": HeldSignal(ticks, res.measurement[rows, :k] / vpr[rows]).at(t),
                    "controller": (name, ccfg), "period": period})
    return out


def _rerun_setup(rec: RecordingLike, config: CompareConfig) -> tuple[float, str, Any, np.ndarray, np.ndarray, dict]:
    """(period, controller name, its config, tick instants (K,), reference at the ticks (K,) rad,
    the recorded inputs (a firmware's excitation, ...) at the ticks {name: (K,)})."""
    if rec.reference is None:
        raise CompareError(f"rerun needs the recorded reference, and recording {rec.name!r} has none; "
                           "use --mode replay or windows")
    t = rec.time
    period = rerun_period(rec, config)
    name, ccfg = resolve_controller(rec, config)
    nk = int(math.floor((t[-1] - t[0]) / period + 1e-9)) + 1
    ticks = t[0] + period * np.arange(nk)
    ref = HeldSignal(t, rec.reference).at(ticks)[0]
    return period, name, ccfg, ticks, ref, {k: HeldSignal(t, v).at(ticks)[0] for k, v in rec.inputs.items()}


def restarted_rerun(rec: RecordingLike, params: TwinParams, config: CompareConfig) -> Restarted:
    """Closed-loop windows of config.restart s, each a rerun of the recorded reference, in one batch.

    The controller is first stepped (output discarded) on the recorded ticks before its window.
    Starts: measured_start (smoothed recorded state) and fitted_start (angle offset fitted to first
    order). Returns a `Restarted` (compare.json's {"window": s, "measured_start"/"fitted_start":
    {"fit_median": %, "windows": [{t0, t1, fit, q0, qd0}]}}); fit nan where the angle does not move."""
    from srarm_twin.experiments.loop import tick_inputs

    period, name, ccfg, ticks, ref, tick_in = _rerun_setup(rec, config)
    p = _with_delay(params, config.delay)
    segs = windows(ticks, float(config.restart))
    t, y = rec.time, rec.angle
    starts = np.array([ticks[a] for a, _ in segs])
    q0, qd0 = (np.interp(starts, t, x) for x in measured_state(rec, config.velocity_window))
    width = max(b - a for a, b in segs)

    def padded(x: np.ndarray) -> np.ndarray:
        """(width, S): x at each window's ticks, held at its last."""
        return np.stack([np.concatenate([x[a:b], np.full(width - (b - a), x[b - 1])]) for a, b in segs], axis=1)

    refs = padded(ref)
    eq = 1e-3
    vpr = p.sensor.volts_per_rad
    seen = HeldSignal(t, y).at(ticks)[0]                                   # what the firmware read, rad
    lead = max(a for a, _ in segs)
    win_in = {k: padded(v) for k, v in tick_in.items()}

    def warmed(copies: int) -> Any:
        """The controller for `copies` batches of the windows, stepped through each window's history."""
        ctl = make_controller(name, ccfg, dt=period, batch=copies * len(segs))
        ctl.reset()
        reads = tuple(getattr(ctl, "inputs", ()))
        tick_inputs(ctl, tick_in, 0)                                       # a missing recorded input: its error
        hist_r = np.full((lead, len(segs)), seen[0])
        hist_y = hist_r.copy()
        hist_in = {k: np.full((lead, len(segs)), tick_in[k][0]) for k in reads if k in tick_in}
        for s, (a, _) in enumerate(segs):
            hist_r[lead - a:, s], hist_y[lead - a:, s] = ref[:a], seen[:a]
            for k in hist_in:
                hist_in[k][lead - a:, s] = tick_in[k][:a]
        for k in range(lead):
            args = (np.tile(hist_r[k], copies) * vpr, np.tile(hist_y[k], copies) * vpr)
            ctl.step(*args, {n: np.tile(v[k], copies) for n, v in hist_in.items()}) if reads else ctl.step(*args)
        return ctl

    def run(q: np.ndarray, qd: np.ndarray, r: np.ndarray) -> np.ndarray:
        """(B, width): the angle at the windows' ticks."""
        vs = prepare_variants([p] * q.size, timestep=rerun_model_timestep(period, p.sim.timestep))
        copies = q.size // len(segs)
        return rerun(vs, r, period=period, q0=q, qd0=qd, controller=warmed(copies), reset_controller=False,
                     inputs={k: np.tile(v, copies) for k, v in win_in.items()}).angle

    def at_instants(angle: np.ndarray, s: int) -> tuple[np.ndarray, np.ndarray]:
        a, b = segs[s]
        sel = (t >= ticks[a]) & (t <= ticks[b - 1])
        return sel, np.interp(t[sel], ticks[a] + period * np.arange(width), angle)

    ns = len(segs)
    base = run(np.concatenate([q0, q0 + eq]), np.concatenate([qd0, qd0]), np.tile(refs, 2))
    dq = np.zeros(ns)
    for s in range(ns):
        sel, y0 = at_instants(base[s], s)
        a = (at_instants(base[ns + s], s)[1] - y0) / eq
        dq[s] = float(a @ (y[sel] - y0)) / max(float(a @ a), 1e-12)
    fitted = run(q0 + dq, qd0, refs)

    def report(angles: np.ndarray, qs: np.ndarray, qds: np.ndarray) -> RestartFit:
        rows = []
        for s, (a, b) in enumerate(segs):
            sel, pred = at_instants(angles[s], s)
            fit = nrmse_fit(y[sel], pred) if np.ptp(y[sel]) > 0 else math.nan
            rows.append({"t0": float(ticks[a]), "t1": float(ticks[b - 1]), "fit": fit, "q0": float(qs[s]),
                         "qd0": float(qds[s])})
        fits = [r["fit"] for r in rows if math.isfinite(r["fit"])]
        return RestartFit(float(np.median(fits)) if fits else math.nan, rows)

    return Restarted(float(config.restart), report(base[:ns], q0, qd0), report(fitted, q0 + dq, qd0))


def sensor_reading(params: TwinParams, angle: np.ndarray) -> np.ndarray:
    """The angle (n,) rad as the twin's sensor reports it: seeded noise, ADC, offset kept."""
    from srarm_twin.plant.chain import SignalChain

    s = params.sensor
    noise = np.random.default_rng(s.seed).standard_normal(angle.size) if s.noise > 0 else 0.0
    volts = SignalChain(params).angle_to_volts(np.asarray(angle, dtype=float) - s.offset / s.volts_per_rad, noise)
    return np.asarray(volts) / s.volts_per_rad


def compare(rec: RecordingLike, params: TwinParams, config: CompareConfig = CompareConfig()) -> Comparison:
    """Drive the twin of params as config says and measure it against the recording."""
    started = time.perf_counter()
    pred = predict(rec, params, config)
    t = rec.time
    real = {"angle": rec.angle}
    p = _with_delay(params, config.delay)
    # like for like: the twin's angle as its own sensor reads it (noise, ADC), as the recording's is
    twin = {"angle": pred["measured"][0] if pred["measured"] is not None else sensor_reading(p, pred["angle"][0])}
    if pred["command"] is not None:
        real["command"], twin["command"] = rec.command, pred["command"][0]
        for side in (real, twin):
            side["command_lowpass"] = lowpass(t, side["command"], config.command_cutoff)
    for name in real:
        if not np.all(np.isfinite(twin[name])):
            raise CompareError(f"the twin's {name} is not finite (it diverged): check the parameters")
    metrics = {name: signal_metrics(t, real[name], twin[name]) for name in real}
    steps = step_table(t, rec.reference, real["angle"], twin["angle"]) if rec.reference is not None else []
    if steps and "command" in real:
        for row, step in zip(steps, find_steps(t, rec.reference)):
            row["hold_command"] = {side: hold_level(t, sig["command"], step) for side, sig in
                                   (("real", real), ("twin", twin))}
    wins = []
    for a, b in pred["windows"] or ():
        m = signal_metrics(t[a:b], real["angle"][a:b], twin["angle"][a:b])
        fit = m.fit if np.ptp(real["angle"][a:b]) > 0 else math.nan       # a still window: nothing to explain
        wins.append({"t0": float(t[a]), "t1": float(t[b - 1]), "fit": fit, "rmse": m.rmse})
    info: dict[str, Any] = {
        "config": {k: v for k, v in dataclasses.asdict(config).items() if not isinstance(v, Mapping)},
        "delay": p.amplifier.delay,
        "physics_timestep": p.sim.timestep,
        "initial_angle": float(real["angle"][0]),
        "wall_time": time.perf_counter() - started,
    }
    if pred["controller"] is not None:
        name, ccfg = pred["controller"]
        ccfg = ccfg if isinstance(ccfg, (Mapping, str, type(None))) else str(ccfg)
        info.update(controller=name, controller_config=ccfg, rate=1.0 / pred["period"])
    if "dq" in pred:
        info.update(initial=config.initial, initial_correction_rad=float(np.max(np.abs(pred["dq"][0]))),
                    initial_correction_rad_s=float(np.max(np.abs(pred["dv"][0]))))
    if config.after is not None:
        sel = t >= config.after
        if sel.sum() < 3:
            raise CompareError(f"after {config.after:g} s leaves {int(sel.sum())} sample(s) of {rec.name!r} "
                               f"(it spans {t[0]:g}..{t[-1]:g} s); need 3")
        info["after"] = AfterFigures(float(config.after),
                                     {name: signal_metrics(t[sel], real[name][sel], twin[name][sel]) for name in real})
    if config.restart is not None:
        info["restarted"] = restarted_rerun(rec, params, config)
    if wins:
        fits = [w["fit"] for w in wins if math.isfinite(w["fit"])]
        info["window_fit_median"] = float(np.median(fits)) if fits else math.nan
    return Comparison(rec.name, config.mode, params, t, real, twin, metrics, rec.reference, steps, wins, info)


# --------------------------------------------------------------------------- output
def plot_comparison(result: Comparison, path: Path) -> Path:
    """Overlay (real vs twin), residual, and the commands (rerun): one PNG."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = result.time - result.time[0]
    rows = 3 if "command" in result.real else 2
    fig, ax = plt.subplots(rows, 1, figsize=(10, 2.6 * rows), sharex=True, constrained_layout=True)
    deg = 180 / math.pi
    m = result.metrics["angle"]
    panels = [(ax[0], "angle", deg, 1.0)] + ([(ax[2], "command", 1.0, 0.8)] if rows == 3 else [])
    for a, key, scale, lw in panels:
        a.plot(t, result.real[key] * scale, color="0.2", lw=lw, label="real")
        a.plot(t, result.twin[key] * scale, color="tab:orange", lw=lw, label="twin")
        a.legend(loc="upper right")
    for w in result.windows:
        ax[0].axvline(w["t0"] - result.time[0], color="0.85", lw=0.6, zorder=0)
    ax[0].set_ylabel("angle, deg")
    lag = f", RMSE {m.rmse * deg:.2f}°, lag {1e3 * m.lag:.1f} ms" if math.isfinite(m.lag) else ""
    ax[0].set_title(f"{result.name}: {result.mode} on {result.params.name} — angle fit {m.fit:.1f} %{lag}")
    ax[1].plot(t, (result.twin["angle"] - result.real["angle"]) * deg, color="tab:red", lw=0.8)
    ax[1].axhline(0, color="0.5", lw=0.5)
    ax[1].set_ylabel("twin − real, deg")
    if rows == 3:
        ax[2].set_ylabel("command")
        ax[2].set_title(f"command fit {result.metrics['command'].fit:.1f} %", fontsize=9)
    ax[-1].set_xlabel("time, s")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_comparison(result: Comparison, out: Path, *, plots: bool = True) -> list[Path]:
    """compare.json, compare.npz (time (n,) s, reference (n,) rad where recorded, real_NAME and
    twin_NAME (n,)) and compare.png under out."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "compare.json", out / "compare.npz"]
    write_json(paths[0], result.to_dict())
    arrays = {"time": result.time, **{f"real_{k}": v for k, v in result.real.items()},
              **{f"twin_{k}": v for k, v in result.twin.items()}}
    if result.reference is not None:
        arrays["reference"] = result.reference
    np.savez(paths[1], **arrays)
    if plots:
        paths.append(plot_comparison(result, out / "compare.png"))
    return paths


def twin_run_log(result: Comparison, path: Path) -> Path:
    """The twin's side of a comparison as a run log (MCAP, /srarm/twin q) on a uniform grid at the
    recording's median period, for the renderer and Foxglove."""
    from srarm_twin.logs.runlog import RunLogger

    t = result.time
    grid, period = uniform_grid(t)
    p = result.params
    vpr, off = p.sensor.volts_per_rad, p.sensor.offset
    angle = np.interp(grid, t, result.twin["angle"])
    held = lambda x: HeldSignal(t, np.asarray(x, dtype=float)[None, :]).at(grid)[0]  # noqa: E731
    command = held(result.twin.get("command", result.real.get("command", np.zeros_like(t))))
    reference = held(result.reference) if result.reference is not None else angle
    meta = {"params": p.to_toml(), "period": repr(period), "rate": repr(1.0 / period), "scenario": "compare",
            "controller": str(result.info.get("controller", "replay")), "recording": result.name,
            "mode": result.mode}
    with RunLogger(path, period=period, metadata=meta, params=p, writer="inline") as log:
        for k in range(grid.size):
            log.record(k, float(reference[k] * vpr), float(angle[k] * vpr), float(command[k]), {},
                       {"q": float(angle[k] - off / vpr), "qdot": 0.0, "current": 0.0, "torque": 0.0})
        log.stopped(grid.size, "completed", f"twin side of compare ({result.mode})")
    return path


def render_comparison_video(result: Comparison, out: Path, **options: Any) -> Path:
    """The ghost-arm video: the twin's arm with the recording as the green "compare" ghost
    (`render_run`)."""
    from srarm_twin.render.run import render_run
    from srarm_twin.render.source import Trajectory

    out = Path(out)
    log = twin_run_log(result, out / "compare_twin.mcap")
    real = Trajectory(result.time - result.time[0], result.real["angle"], label="real")
    return Path(render_run(log, out / "compare.mp4", compare=real, strip_chart=True, **options))
