"""Calibrate the twin to recordings: box-constrained least squares through `mujoco.sysid`.

  fit = parse_fit("amplifier.gain=2:40,joint.frictionloss,amplifier.delay=0:0.02", start)
  result = calibrate([rec1, rec2], start, fit, CalibrationConfig(mode="windows"))
  result.params                       # the calibrated TwinParams
  result.intervals["amplifier.gain"]  # 95 % half-width, from the Jacobian at the optimum
  write_calibration(result, Path("cal.toml"))    # cal.toml + cal.report/ (json, md, plots)

Parameters are normalised (z = x / |start|); the residual per recording is
(twin − real)/(σ·√n), σ the recorded angle's spread, so cost ≈ Σ weight·(1 − fit/100)².
Method (sysid hooks, global stage, identifiability): docs/ARCHITECTURE.md."""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from mujoco import minimize

from srarm_twin.core.jsonout import JsonRecord, write_json
from srarm_twin.fit.compare import (MODES, CompareConfig, CompareError, RecordingLike, _rerun_setup, check_recording,
                                    model_timestep, predict, predict_reruns)
from srarm_twin.core.metrics import nrmse_fit
from srarm_twin.plant.model import build_spec, compile_model
from srarm_twin.core.params import ParameterError, TwinParams
from srarm_twin.fit.playback import model_params
from srarm_twin.core.userinput import did_you_mean


class CalibrationError(ValueError):
    """A calibration that cannot be set up as asked (names, bounds, recordings)."""


# --------------------------------------------------------------------------- what to fit
_LUGRE = ("stiffness", "damping", "coulomb", "static", "stribeck")
_EFFECTIVE = {  # None-valued fields whose effective value is another one's
    "amplifier.gain_negative": lambda p: p.amplifier.gain,
    "link.com": lambda p: p.link.com_distance,
    "link.inertia_com": lambda p: p.link.bar_inertia_com,
    "daq.adc_range": lambda p: p.daq.adc_full_scale,
    "daq.dac_range": lambda p: p.daq.dac_full_scale,
}
_ZERO_BOUNDS = {"amplifier.delay": (0.0, 0.05)}


def fittable_names() -> list[str]:
    """Every name --fit accepts: the numeric TwinParams fields and motor.lugre's elements."""
    skip = {"amplifier.mode", "sim.integrator", "joint.range", "daq.adc_bits", "daq.dac_bits", "sensor.seed",
            "motor.lugre", "amplifier.pwm_counts", "amplifier.off_phase", "sensor.kind", "sensor.cpr", "sensor.wrap",
            "daq.transfer"}
    names = [n for n in TwinParams.field_names() if n not in skip]
    return names + [f"motor.lugre.{e}" for e in _LUGRE]


def get_value(params: TwinParams, name: str) -> float:
    """The value of a fittable name (motor.lugre.coulomb, link.com's effective value, ...)."""
    if name.startswith("motor.lugre."):
        element = name.rsplit(".", 1)[1]
        if element not in _LUGRE:
            raise _unknown(name)
        if params.motor.lugre is None:
            raise CalibrationError(f"cannot fit {name}: motor.lugre is not set in the start parameters; give it "
                                   "five values there (stiffness > 0, damping, coulomb, static, stribeck)")
        return float(params.motor.lugre[_LUGRE.index(element)])
    if name not in fittable_names():
        if name in TwinParams.field_names():
            raise CalibrationError(f"{name} is not a number the fit can vary (a choice, a range, an integer or a tuple)")
        raise _unknown(name)
    value = params.value(name)
    if value is None:
        if name in _EFFECTIVE:
            return float(_EFFECTIVE[name](params))
        raise CalibrationError(f"cannot fit {name}: it is unset (None) in the start parameters; give it a value there")
    return float(value)


def set_values(params: TwinParams, values: Mapping[str, float]) -> TwinParams:
    """A copy with the fitted names set (motor.lugre.* written into the tuple)."""
    plain = {k: (v if isinstance(v, (int, np.integer)) and not isinstance(v, bool) else float(v))
             for k, v in values.items() if not k.startswith("motor.lugre.")}
    lugre = {k: float(v) for k, v in values.items() if k.startswith("motor.lugre.")}
    if lugre:
        current = list(params.motor.lugre)
        for k, v in lugre.items():
            current[_LUGRE.index(k.rsplit(".", 1)[1])] = v
        plain["motor.lugre"] = tuple(current)
    return params.with_values(plain)


def _unknown(name: str) -> CalibrationError:
    return CalibrationError(f"unknown parameter {name!r} to fit{did_you_mean(name, fittable_names(), cutoff=0.5)}")


@dataclass(frozen=True)
class FitParameter:
    """One fitted value: dotted name, start and bounds (low ≤ start ≤ high), field unit; scale: z = x / scale."""

    name: str
    start: float
    low: float
    high: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low < self.high):
            raise CalibrationError(f"bounds for {self.name} must be finite with low < high, got {self.low:g}:{self.high:g}")
        if not (self.low <= self.start <= self.high):
            raise CalibrationError(f"bounds {self.low:g}:{self.high:g} for {self.name} exclude its start value "
                                   f"{self.start:g}; widen them or change the start parameters")

    @property
    def scale(self) -> float:
        return abs(self.start) if self.start != 0 else (self.high - self.low)


def parse_fit(spec: str | Sequence[str], start: TwinParams) -> list[FitParameter]:
    """--fit text "NAME[=lo:hi],..." (or a list of such items) against the start parameters.

    Without bounds: [start/10, 10·start] for a positive start (mirrored for a negative one);
    amplifier.delay 0..0.05 s; any other start of 0 needs bounds (ValueError otherwise)."""
    items = [s for part in ([spec] if isinstance(spec, str) else spec) for s in str(part).split(",")]
    items = [s.strip() for s in items if s.strip()]
    if not items:
        raise CalibrationError("nothing to fit: give --fit NAME[=lo:hi],...")
    out: list[FitParameter] = []
    for item in items:
        name, _, bounds = item.partition("=")
        name = name.strip()
        if name in [f.name for f in out]:
            raise CalibrationError(f"{name} is named twice in --fit")
        try:
            x0 = get_value(start, name)
        except ParameterError as exc:
            raise _unknown(name) from exc
        if bounds:
            lo_text, sep, hi_text = bounds.partition(":")
            try:
                if not sep:
                    raise ValueError
                lo, hi = float(lo_text), float(hi_text)
            except ValueError:
                raise CalibrationError(f"bounds for {name} must look like lo:hi (numbers), got {bounds!r}") from None
        elif x0 > 0:
            lo, hi = x0 / 10, x0 * 10
        elif x0 < 0:
            lo, hi = x0 * 10, x0 / 10
        elif name in _ZERO_BOUNDS:
            lo, hi = _ZERO_BOUNDS[name]
        else:
            raise CalibrationError(f"{name} starts at 0: give its bounds, {name}=lo:hi")
        out.append(FitParameter(name, x0, lo, hi))
    return out


# --------------------------------------------------------------------------- configuration and result
@dataclass(frozen=True)
class CalibrationConfig:
    """How to fit. mode: rerun | replay | windows; window, rate, controller, controller_config,
    velocity_window, initial: as in CompareConfig. global_samples: Latin-hypercube samples of the
    box before the local fits (0: none). starts: local fits, from the start and then the best
    distinct samples within restart_ratio × the best cost (stop once two agree: cost 1 %, values
    5 % of the box). max_iters: per local fit. fd_step: finite-difference step, normalised units
    (None: 1e-4, 1e-2 in rerun). command_weight: rerun's command residual weight (0: angle only).
    ci_threshold: 95 % half-width / value above which a parameter is not identifiable. seed: the
    global samples. loss: "linear" or "soft_l1" (linear beyond loss_scale × the spread).
    stall_evaluations, stall_tol: end a local fit after that many evaluations in a row each
    lowering the best cost by ≤ the fraction stall_tol (0: never)."""

    mode: str = "windows"
    window: float = 1.0
    rate: float | None = None
    controller: str | None = None
    controller_config: str | Mapping[str, Any] | None = None
    velocity_window: float = 0.1
    global_samples: int = 12
    starts: int = 3
    restart_ratio: float = 30.0
    max_iters: int = 25
    fd_step: float | None = None
    command_weight: float = 0.0
    ci_threshold: float = 0.05
    seed: int = 0
    loss: str = "linear"
    loss_scale: float = 0.1
    initial: str = "angle"
    stall_evaluations: int = 6
    stall_tol: float = 1e-3

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            hint = did_you_mean(str(self.mode), MODES)
            raise CalibrationError(f"mode must be one of {', '.join(MODES)}, got {self.mode!r}{hint}")
        for name, ok in (("global_samples", lambda v: v >= 0), ("starts", lambda v: v >= 1),
                         ("max_iters", lambda v: v >= 1), ("stall_evaluations", lambda v: v >= 0)):
            v = getattr(self, name)
            if not (isinstance(v, int) and ok(v)):
                bound = ">= 0" if name in ("global_samples", "stall_evaluations") else ">= 1"
                raise CalibrationError(f"{name} must be an integer ({bound}), got {v!r}")
        if not (0 <= self.stall_tol < 1):
            raise CalibrationError(f"stall_tol must be in [0, 1), got {self.stall_tol!r}")
        if self.fd_step is not None and not (0 < self.fd_step < 1):
            raise CalibrationError(f"fd_step must be in (0, 1), got {self.fd_step!r}")
        if self.loss not in ("linear", "soft_l1"):
            raise CalibrationError(f"loss must be 'linear' or 'soft_l1', got {self.loss!r}")
        if not (self.loss_scale > 0):
            raise CalibrationError(f"loss_scale must be > 0, got {self.loss_scale!r}")
        if not (self.command_weight >= 0):
            raise CalibrationError(f"command_weight must be >= 0, got {self.command_weight!r}")

    def compare_config(self) -> CompareConfig:
        return CompareConfig(mode=self.mode, controller=self.controller, controller_config=self.controller_config,
                             window=self.window, rate=self.rate, velocity_window=self.velocity_window,
                             initial=self.initial)

    def step_for(self, modes: Sequence[str]) -> float:
        """The finite-difference step for recordings driven in `modes` (1e-2 where any is a rerun)."""
        return self.fd_step if self.fd_step is not None else (1e-2 if "rerun" in modes else 1e-4)


@dataclass(frozen=True)
class RecordingSetup:
    """How one recording is driven (a CompareConfig) and weighed: residual × sqrt(weight)."""

    compare: CompareConfig
    weight: float = 1.0

    def __post_init__(self) -> None:
        if not (isinstance(self.weight, (int, float)) and math.isfinite(self.weight) and self.weight > 0):
            raise CalibrationError(f"a recording's weight must be a finite number > 0, got {self.weight!r}")


@dataclass(frozen=True)
class RecordingFit(JsonRecord):
    """One recording of a calibration: mode, weight, held_out, angle fit % before and after, and
    (fitted ones) pins: {name: {"share": 0..1, "alone": bool}} (`_pins`)."""

    name: str
    mode: str
    weight: float
    held_out: bool
    fit_before: float
    fit_after: float
    pins: dict[str, dict[str, Any]] | None = None


@dataclass
class CalibrationResult:
    """What a calibration found. values/intervals: per name, value and 95 % half-width (inf where
    undetermined); identifiable: per name; not_separable: groups along a near-null Jacobian
    direction; correlations: (a, b, ρ) with |ρ| > 0.95; recordings: per recording fit % before and
    after; cost: ½‖r‖² at the start and at the optimum."""

    params: TwinParams
    start: TwinParams
    fit: list[FitParameter]
    values: dict[str, float]
    intervals: dict[str, float]
    identifiable: dict[str, bool]
    at_bound: dict[str, bool]
    not_separable: list[list[str]]
    correlations: list[tuple[str, str, float]]
    singular_values: list[float]
    recordings: list[RecordingFit]
    cost_start: float
    cost: float
    mode: str
    wall_time: float
    starts: list[dict[str, Any]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    predictions: dict[str, dict[str, np.ndarray]] = field(default_factory=dict, repr=False)
    evaluations: int = 0

    def to_dict(self) -> dict[str, Any]:
        """report.json's content (written by core.jsonout: an infinite ci95, a parameter the data
        do not pin, as "inf")."""
        return {
            "mode": self.mode,
            "wall_time": self.wall_time,
            "cost_start": self.cost_start,
            "cost": self.cost,
            "parameters": [{
                "name": f.name, "start": f.start, "low": f.low, "high": f.high, "value": self.values[f.name],
                "ci95": float(self.intervals[f.name]), "identifiable": self.identifiable[f.name],
                "at_bound": self.at_bound[f.name]} for f in self.fit],
            "not_separable": self.not_separable,
            "correlations": [{"a": a, "b": b, "rho": r} for a, b, r in self.correlations],
            "singular_values": self.singular_values,
            "recordings": self.recordings,
            "starts": self.starts,
            "rollouts": self.evaluations,
            "notes": self.notes,
        }

    def report_markdown(self) -> str:
        lines = [f"# Calibration ({self.mode})", "",
                 f"Wall time {self.wall_time:.1f} s; cost {self.cost_start:.4g} → {self.cost:.4g}.", "",
                 "| parameter | start | value | ± 95 % | bounds | identifiable |", "|---|---|---|---|---|---|"]
        for f in self.fit:
            ci = self.intervals[f.name]
            rel = ci / abs(self.values[f.name]) if self.values[f.name] else math.inf
            ci_text = "∞" if not math.isfinite(ci) else f"{ci:.3g} ({100 * rel:.2g} %)"
            ident = "yes" if self.identifiable[f.name] else "**no**"
            if self.at_bound[f.name]:
                ident += " (at a bound)"
            lines.append(f"| {f.name} | {f.start:.5g} | {self.values[f.name]:.5g} | {ci_text} | "
                         f"{f.low:g}:{f.high:g} | {ident} |")
        lines += ["", "| recording | mode | weight | fit before, % | fit after, % |", "|---|---|---|---|---|"]
        for r in self.recordings:
            name = f"{r['name']} (held out)" if r.get("held_out") else r["name"]
            lines.append(f"| {name} | {r.get('mode', self.mode)} | {r.get('weight', 1.0):g} | "
                         f"{r['fit_before']:.2f} | {r['fit_after']:.2f} |")
        pinned = [r for r in self.recordings if r.get("pins")]
        if pinned:
            lines += ["", "Which recordings pin which parameter: each recording's share of the parameter's "
                          "squared relative sensitivity at the optimum; * where that recording alone identifies it.",
                      "", "| parameter | " + " | ".join(r["name"] for r in pinned) + " |",
                      "|---|" + "---|" * len(pinned)]
            for f in self.fit:
                cells = [f"{100 * r['pins'][f.name]['share']:.0f} %" + (" *" if r["pins"][f.name]["alone"] else "")
                         for r in pinned]
                lines.append(f"| {f.name} | " + " | ".join(cells) + " |")
        if self.not_separable:
            lines += ["", "Not separable from these data (they move together along a near-null direction "
                          "of the Jacobian; fix all but one, or add a measurement that tells them apart):"]
            lines += [f"- {', '.join(g)}" for g in self.not_separable]
        if self.correlations:
            lines += ["", "Strongly correlated estimates:"]
            lines += [f"- {a} ~ {b}: ρ = {r:+.3f}" for a, b, r in self.correlations]
        if self.notes:
            lines += ["", *[f"Note: {n}" for n in self.notes]]
        return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- the sysid problem
class _Problem:
    """The recordings, start parameters and fitted names, as mujoco.sysid objects."""

    def __init__(self, recordings: Sequence[RecordingLike], start: TwinParams, fit: Sequence[FitParameter],
                 config: CalibrationConfig, setups: Sequence[RecordingSetup]) -> None:
        from mujoco import sysid

        self.sysid = sysid
        self.recs = list(recordings)
        self.start = start
        self.fit = list(fit)
        self.config = config
        self.cmps = [s.compare for s in setups]
        self.weights = np.array([s.weight for s in setups], dtype=float)
        self.scale = np.array([f.scale for f in self.fit])
        self.pdict = sysid.ParameterDict({
            f.name: sysid.Parameter(f.name, nominal=f.start / s, min_value=f.low / s, max_value=f.high / s)
            for f, s in zip(self.fit, self.scale)})
        self.sequences = []
        self._by_control: dict[int, int] = {}
        self._by_measured: dict[int, int] = {}
        self._by_spec: dict[int, int] = {}
        self._timestep: list[float | None] = []
        for i, rec in enumerate(self.recs):
            h = model_timestep(rec, start, self.cmps[i])
            self._timestep.append(h)
            spec = build_spec(model_params(start, timestep=h))
            model = spec.compile()
            t = np.asarray(rec.time, dtype=float)
            control = sysid.TimeSeries(t, np.asarray(rec.command, dtype=float)[:, None])
            data = np.zeros((t.size, model.nsensordata))
            data[:, 0] = np.asarray(rec.angle, dtype=float)
            if rec.velocity is not None:
                data[:, 1] = np.asarray(rec.velocity, dtype=float)
            data[:, 2] = np.asarray(rec.command, dtype=float)  # the command rides in motor_force's slot
            initial = sysid.create_initial_state(model, np.zeros(model.nq))
            seq = sysid.ModelSequences(rec.name, spec, rec.name, initial, control, sysid.TimeSeries(t, data))
            self.sequences.append(seq)
            self._by_control[id(seq.measured_rollout[0].control)] = i
            self._by_measured[id(seq.measured_rollout[0].sensordata)] = i
            self._by_spec[id(spec)] = i
        # rerun recordings that share a controller, period and model step: a batch of variants
        # (a finite-difference Jacobian, the global samples) is rerun for all of them at once
        self._group = [(c, _rerun_setup(r, c)[:3], sorted(r.inputs), h) if c.mode == "rerun" else i
                       for i, (r, c, h) in enumerate(zip(self.recs, self.cmps, self._timestep))]
        self._ahead: dict[int, tuple[list[bytes], dict]] = {}  # recording -> (its variants, predictions)
        self.residual_fn = sysid.build_residual_fn(
            models_sequences=self.sequences, build_model=self._build_model, custom_rollout=self._rollout,
            modify_residual=self._residual, resample_true=False, n_threads=1)
        self.evaluations = 0

    # -- parameters
    def params_of(self, z: np.ndarray) -> TwinParams:
        return set_values(self.start, {f.name: float(zi * s) for f, zi, s in zip(self.fit, np.ravel(z), self.scale)})

    # -- sysid hooks
    def _build_model(self, pdict: Any, spec: mujoco.MjSpec) -> mujoco.MjModel:
        i = self._by_spec[id(spec)]
        return compile_model(model_params(self.params_of(pdict.as_vector()), timestep=self._timestep[i]))

    def _rollout(self, *, models, datas, control_signal, initial_states, param_dicts, **_: Any):
        i = self._by_control[id(control_signal[0])]
        rec = self.recs[i]
        variants = [self.params_of(pd.as_vector()) for pd in param_dicts]
        self.evaluations += len(variants)
        key, ahead = [pd.as_vector().tobytes() for pd in param_dicts], self._ahead.pop(i, None)
        group = [j for j in range(i, len(self.recs)) if self._group[j] == self._group[i]]
        if ahead is not None and ahead[0] == key:  # rerun with an earlier recording of its group
            pred = ahead[1]
        elif len(variants) > 1 and len(group) > 1:  # one variant runs faster on the scalar twin
            pred, *rest = predict_reruns([self.recs[j] for j in group], self.cmps[i], variants, list(models))
            self._ahead.update({j: (key, p) for j, p in zip(group[1:], rest)})
        else:
            pred = predict(rec, self.start, self.cmps[i], variants=variants, models=list(models))
        t = np.asarray(rec.time, dtype=float)
        out = []
        for k, model in enumerate(models):
            data = np.zeros((t.size, model.nsensordata))
            data[:, 0] = pred["angle"][k]
            if pred["command"] is not None:
                data[:, 2] = pred["command"][k]
            out.append(self.sysid.SystemTrajectory(
                model=model, control=control_signal[k], sensordata=self.sysid.TimeSeries(t, data),
                initial_state=initial_states[k], state=self.sysid.TimeSeries(t, np.column_stack([t, data[:, 0]]))))
        return out

    def _residual(self, params, pred, measured, model, return_pred_all, **_: Any):
        i = self._by_measured[id(measured)]
        y, yhat = measured.data[:, 0], pred.data[:, 0]
        n = y.size
        sigma = float(np.std(y)) or 1.0
        e = (yhat - y) / sigma
        if self.config.loss == "soft_l1":
            # pseudo-Huber in residual form: quadratic below loss_scale, linear above, so a window
            # that falls off an unstable equilibrium does not outweigh all the others
            c = self.config.loss_scale
            e = np.sign(e) * c * np.sqrt(2.0 * (np.sqrt(1.0 + (e / c) ** 2) - 1.0))
        r = e * math.sqrt(self.weights[i] / n)
        if self.cmps[i].mode == "rerun" and self.config.command_weight > 0:
            u, uhat = measured.data[:, 2], pred.data[:, 2]
            su = float(np.std(u)) or 1.0
            r = np.concatenate([r, self.config.command_weight * (uhat - u) * math.sqrt(self.weights[i] / n) / su])
        r = np.where(np.isfinite(r), r, 1e3)  # a diverged candidate is a bad one, not a crash
        return r, pred, measured

    # -- evaluation
    def residuals(self, z: np.ndarray) -> np.ndarray:
        """(N,) for one point or (N, K) for K columns of z (p, K), one batched call per recording;
        `rows` then holds each recording's row count, in order, and `out` residual_fn's answer."""
        self.out = self.residual_fn(np.asarray(z, dtype=float), self.pdict.copy())
        self.rows = [r.shape[0] for r in self.out[0]]
        return np.concatenate(self.out[0], axis=0)


def recording_fits(recs: Sequence[RecordingLike], cmps: Sequence[CompareConfig], p: TwinParams
                   ) -> tuple[list[float], dict[str, dict[str, np.ndarray]]]:
    """Each recording's angle fit % (noise-free sensor view, as fitted) under p, and the arrays."""
    return angle_fits(recs, [predict(rec, p, cmp)["angle"][0] for rec, cmp in zip(recs, cmps)])


def angle_fits(recs: Sequence[RecordingLike], angles: Sequence[np.ndarray]
               ) -> tuple[list[float], dict[str, dict[str, np.ndarray]]]:
    """`recording_fits` from the predicted angles, (n,) rad per recording."""
    return ([nrmse_fit(rec.angle, a) for rec, a in zip(recs, angles)],
            {rec.name: {"time": np.asarray(rec.time), "real": np.asarray(rec.angle), "twin": a}
             for rec, a in zip(recs, angles)})


def _predicted_angles(out: tuple) -> list[np.ndarray]:
    """A single point's residual_fn answer `out`: each recording's predicted angle, (n,) rad (its
    predictions' first sensor column)."""
    return [preds[0].data[:, 0] for preds in out[1]]


def _columns(out: tuple, cols: slice) -> tuple:
    """residual_fn's answer `out` for K columns of points, cut to the columns `cols`."""
    return [r[:, cols] for r in out[0]], *([p[cols] for p in part] for part in out[1:])


def _forward_points(x: np.ndarray, eps: float, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(p, p): the points, a column per parameter, at which mujoco.minimize.jacobian_fd takes its
    forward differences around x (p,) in the box [lo, hi], as jacobian_fd itself asks for them."""
    seen: list[np.ndarray] = []
    x, lo, hi = (np.reshape(a, (-1, 1)) for a in (x, lo, hi))
    minimize.jacobian_fd(lambda xh: seen.append(xh.copy()) or np.zeros((1, xh.shape[1])), x, np.zeros((1, 1)),
                         eps, 0, [lo, hi])
    return seen[0]


class _Stalled(Exception):
    """Raised by _StallGuard to end a local fit whose cost no longer falls."""


class _StallGuard:
    """A sysid residual function that raises _Stalled after `patience` single-point evaluations in
    a row lowering the best cost by ≤ the fraction `tol`; a point asked again at once (the
    optimizer retrying a rejected step with more damping, which can leave it bit for bit the same)
    is answered from the last call. fd_points (p,) -> (p, p): given, each candidate is evaluated
    in one batch with the forward-difference points least_squares asks next (`ahead`: their
    bytes and answer), for a rerun, where a batch's variant costs little beside its Python tick.
    best_z, best_cost, best_out (residual_fn's answer there), evaluations: so far."""

    def __init__(self, residual_fn: Callable[..., Any], patience: int, tol: float,
                 fd_points: Callable[[np.ndarray], np.ndarray] | None = None) -> None:
        self.residual_fn, self.patience, self.tol, self.fd_points = residual_fn, patience, tol, fd_points
        self.best_z: np.ndarray | None = None
        self.best_cost, self.best_out, self.last, self.ahead = math.inf, None, (None, None), (None, None)
        self.misses = 0
        self.evaluations = 0

    def __call__(self, x: np.ndarray, params: Any, **kwargs: Any):
        x = np.asarray(x, dtype=float)
        key = x.tobytes()
        if x.ndim == 2 and x.shape[1] > 1:  # a finite-difference batch, not a candidate
            return self.ahead[1] if self.ahead[0] == key else self.residual_fn(x, params, **kwargs)
        if self.last[0] == key:
            out = self.last[1]
        elif self.ahead[0] == key:  # one parameter: its (1, 1) difference point looks like a candidate
            out = self.ahead[1]
        elif self.fd_points is None:
            out = self.residual_fn(x, params, **kwargs)
        else:
            xh = self.fd_points(x)
            both = self.residual_fn(np.hstack([x.reshape(-1, 1), xh]), params, **kwargs)
            out, self.ahead = _columns(both, slice(0, 1)), (xh.tobytes(), _columns(both, slice(1, None)))
        self.last = (key, out)
        self.evaluations += 1
        c = 0.5 * float(sum(np.sum(np.asarray(r) ** 2) for r in out[0]))
        if c < self.best_cost * (1.0 - self.tol) or self.best_z is None:
            self.misses = 0
        else:
            self.misses += 1
        if c < self.best_cost:
            self.best_cost, self.best_z, self.best_out = c, x.ravel().copy(), out
        if self.patience and self.misses >= self.patience:
            raise _Stalled
        return out


def _lhs(n: int, lo: np.ndarray, hi: np.ndarray, log: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(p, n) Latin-hypercube samples of the box [lo, hi], log-uniform where `log`."""
    p = lo.size
    u = (np.argsort(rng.random((p, n)), axis=1) + rng.random((p, n))) / n
    a = np.where(log, np.log(np.where(log, lo, 1.0)), lo)
    b = np.where(log, np.log(np.where(log, hi, 1.0)), hi)
    x = a[:, None] + u * (b - a)[:, None]
    return np.where(log[:, None], np.exp(x), x)


NULL_RATIO = 1e-4
"""A direction of the Jacobian (in relative units) whose singular value is below this fraction of
the largest is taken as unobservable from the data."""


def _identifiability(J: np.ndarray, names: list[str], values: np.ndarray, scale: np.ndarray, residual: np.ndarray,
                     threshold: float, sysid: Any) -> tuple[dict, dict, list, list, list]:
    """Intervals (field units), identifiable flags, not-separable groups, correlations, singular values.

    J (m, p): the residual's Jacobian in z = x / scale. Directions of the SVD of J·diag(z) below
    NULL_RATIO of the largest are unobservable; parameters loading on one (|v| > 0.3 of its largest
    entry) get interval ∞. Other intervals: the wider of sysid.calculate_intervals' (white
    residuals, on the observable subspace) and the Newey–West one (`_hac_covariance`);
    identifiable is judged on the white-residual interval."""
    import scipy.special

    z = values / scale
    rel = np.where(z != 0, np.abs(z), 1.0)
    Jr = J * rel[None, :]
    _, s, vt = np.linalg.svd(Jr, full_matrices=False)
    smax = s[0] if s.size and s[0] > 0 else 1.0
    null = s / smax < NULL_RATIO
    groups: list[list[str]] = []
    unobservable = np.zeros(len(names), dtype=bool)
    for k in np.flatnonzero(null):
        v = vt[k] / np.abs(vt[k]).max()
        members = [j for j in range(len(names)) if abs(v[j]) > 0.3]
        unobservable[members] = True
        group = [names[j] for j in members]
        if len(group) > 1 and group not in groups:
            groups.append(group)
    dof = max(1, residual.size - J.shape[1])
    s2 = float(residual @ residual) / dof
    inv_s2 = np.where(~null, 1.0 / np.where(~null, s, 1.0) ** 2, 0.0)
    cov_rel = s2 * (vt.T * inv_s2) @ vt                     # pseudo-inverse on the observable subspace
    tq = float(scipy.special.stdtrit(dof, 0.975))
    ci_rel = tq * np.sqrt(np.clip(np.diag(cov_rel), 0.0, None))
    ci = np.where(unobservable, np.inf, ci_rel * rel * scale)
    if not null.any():  # full rank: sysid's own intervals (the same numbers, a cross-check)
        _, ci_z = sysid.calculate_intervals([residual], J)
        ci = np.abs(ci_z) * scale
    # identifiable: how well the data's sensitivities pin a parameter (the white-residual interval);
    # the interval reported also carries the residual's autocorrelation
    relci = np.where(values != 0, ci / np.maximum(np.abs(values), 1e-300), np.inf)
    ident = {n: bool(math.isfinite(r) and r <= threshold and not u) for n, r, u in zip(names, relci, unobservable)}
    pinv = (vt.T * inv_s2) @ vt
    ci_hac = tq * np.sqrt(np.clip(np.diag(pinv @ _hac_covariance(Jr, residual) @ pinv), 0.0, None)) * rel * scale
    ci = np.where(unobservable, np.inf, np.maximum(ci, ci_hac))
    d = np.sqrt(np.clip(np.diag(cov_rel), 1e-300, None))
    rho = cov_rel / np.outer(d, d)
    corr = [(names[a], names[b], float(rho[a, b])) for a in range(len(names)) for b in range(a + 1, len(names))
            if not (unobservable[a] or unobservable[b]) and abs(rho[a, b]) > 0.95]
    return dict(zip(names, ci.tolist())), ident, groups, corr, (s / smax).tolist()


def _hac_covariance(J: np.ndarray, residual: np.ndarray, *, floor: float = 0.05) -> np.ndarray:
    """Newey–West estimate of cov(Jᵀr), (p, p), for residuals r (m,) correlated in time, J (m, p).

    Bartlett weights over lags ≤ L, L = 4 × the first lag where the autocorrelation falls below
    `floor` (at most m/4); white residuals give about Σ r² JᵀJ."""
    m = residual.size
    if m < 4:
        return (J * residual[:, None] ** 2).T @ J
    centred = residual - residual.mean()
    spectrum = np.fft.rfft(centred, 2 * m)
    acf = np.fft.irfft(spectrum * np.conj(spectrum))[:m]
    acf = acf / acf[0] if acf[0] > 0 else np.zeros(m)
    below = np.flatnonzero(acf < floor)
    lag = int(min(m // 4, 4 * (below[0] if below.size else m)))
    g = J * residual[:, None]
    meat = g.T @ g
    for l in range(1, lag + 1):
        cross = g[l:].T @ g[:-l]
        meat += (1.0 - l / (lag + 1)) * (cross + cross.T)
    return meat


def _pins(J: np.ndarray, residual: np.ndarray, rows: Sequence[int], recordings: Sequence[str], names: list[str],
          values: np.ndarray, scale: np.ndarray, threshold: float, sysid: Any) -> dict[str, dict[str, dict]]:
    """Per recording and parameter: `share` of the parameter's squared relative sensitivity
    Σ (∂r/∂ln x)² (0..1) and `alone` (its own Jacobian rows identify the parameter)."""
    z = values / scale
    rel = np.where(z != 0, np.abs(z), 1.0)
    sens = (J * rel[None, :]) ** 2
    total = sens.sum(axis=0)
    out: dict[str, dict[str, dict]] = {}
    edges = np.concatenate([[0], np.cumsum(rows)])
    for rec, a, b in zip(recordings, edges[:-1], edges[1:]):
        part = sens[a:b].sum(axis=0)
        _, alone, _, _, _ = _identifiability(J[a:b], names, values, scale, residual[a:b], threshold, sysid)
        out[rec] = {n: {"share": float(part[j] / total[j]) if total[j] > 0 else 0.0, "alone": bool(alone[n])}
                    for j, n in enumerate(names)}
    return out


def calibrate(recordings: Sequence[RecordingLike], start: TwinParams, fit: Sequence[FitParameter],
              config: CalibrationConfig = CalibrationConfig(), *,
              setups: Sequence[RecordingSetup] | None = None,
              held_out: Sequence[tuple[RecordingLike, RecordingSetup]] = (),
              progress: Callable[[str], None] | None = None) -> CalibrationResult:
    """Fit `fit` to the recordings from `start`; returns a CalibrationResult.

    setups: per recording, its mode, controller, ... and weight (default: config, weight 1).
    held_out: (recording, setup) pairs only reported, never fitted."""
    started = time.perf_counter()
    say = progress or (lambda _msg: None)
    if not recordings:
        raise CalibrationError("calibration needs at least one recording")
    if setups is None:
        setups = [RecordingSetup(config.compare_config())] * len(recordings)
    setups = list(setups)
    if len(setups) != len(recordings):
        raise CalibrationError(f"{len(recordings)} recordings but {len(setups)} setups")
    names = [r.name for r in recordings]
    all_names = names + [r.name for r, _ in held_out]
    if len(set(all_names)) != len(all_names):
        raise CalibrationError(f"recordings must have distinct names, got {all_names}")
    for rec in [*recordings, *(r for r, _ in held_out)]:
        try:
            check_recording(rec)
        except CompareError as exc:
            raise CalibrationError(str(exc)) from None
    modes = sorted({s.compare.mode for s in setups})
    mode = modes[0] if len(modes) == 1 else "+".join(modes)
    step = config.step_for(modes)
    fit = list(fit)
    prob = _Problem(recordings, start, fit, config, setups)
    sysid = prob.sysid
    z0 = prob.pdict.as_vector()
    lo, hi = prob.pdict.get_bounds()
    notes: list[str] = []

    def cost(z: np.ndarray) -> np.ndarray:
        r = prob.residuals(z)
        return 0.5 * np.sum(r * r, axis=0)

    say(f"start: {len(recordings)} recording(s), {len(fit)} parameter(s), mode {mode}")
    # the start as a column, as least_squares asks (its first call is answered), and in a rerun
    # the points of its first Jacobian beside it
    fd_points = functools.partial(_forward_points, eps=step, lo=lo, hi=hi) if "rerun" in modes else None
    z0c = z0[:, None] if fd_points is None else np.hstack([z0[:, None], fd_points(z0)])
    cost0 = float(cost(z0c)[0])
    start_out = _columns(prob.out, slice(0, 1))
    start_ahead = (z0c[:, 1:].tobytes(), _columns(prob.out, slice(1, None))) if fd_points else (None, None)
    before, _ = angle_fits(recordings, _predicted_angles(start_out))
    candidates = [(cost0, z0, "start")]
    if config.global_samples > 0:
        rng = np.random.default_rng(config.seed)
        log = (lo > 0) & (hi / np.where(lo > 0, lo, 1.0) > 10)
        samples = _lhs(config.global_samples, lo, hi, log, rng)
        say(f"global stage: {config.global_samples} samples of the box in one batched rollout")
        costs = cost(samples)
        for j in np.argsort(costs):
            candidates.append((float(costs[j]), samples[:, j], f"sample {j}"))
    # the start always gets a local fit (it is the user's best guess), then the best samples
    starts = [candidates[0]]
    for c in sorted(candidates[1:], key=lambda c: c[0]):
        if len(starts) >= config.starts:
            break
        if all(np.linalg.norm((c[1] - s[1]) / (hi - lo)) > 0.05 for s in starts):
            starts.append(c)
    best: tuple[float, np.ndarray, str, Any] | None = None
    runs = []
    for n, (c0, zs, label) in enumerate(starts):
        if best is not None and c0 > config.restart_ratio * best[0]:
            runs.append({"from": label, "cost_start": c0, "skipped": f"starts above {config.restart_ratio:g}× the best cost"})
            continue
        say(f"local fit {n + 1}/{len(starts)} from {label} (cost {c0:.4g})")
        guard = _StallGuard(prob.residual_fn, config.stall_evaluations, config.stall_tol, fd_points)
        pd = prob.pdict.copy()
        if label == "start":
            guard.last, guard.ahead = (z0.tobytes(), start_out), start_ahead
        stalled = False
        try:  # sysid.optimize's call of least_squares, silent: verbose, it adds a Jacobian at the end
            minimize.least_squares(np.clip(zs, lo, hi), lambda x: np.concatenate(guard(x, pd)[0]), bounds=[lo, hi],
                                   max_iter=config.max_iters, eps=step, xtol=1e-7, gtol=1e-10,
                                   verbose=minimize.Verbosity.SILENT)
        except _Stalled:
            stalled = True
        # the best point evaluated (least_squares returns its best accepted one, never better)
        z, c = np.clip(guard.best_z, lo, hi), guard.best_cost
        runs.append({"from": label, "cost_start": c0, "cost": c, "evaluations": guard.evaluations,
                     "stalled": stalled, "value": (z * prob.scale).tolist()})
        if best is not None and abs(c - best[0]) <= 0.01 * best[0] and \
                np.linalg.norm((z - best[1]) / (hi - lo)) < 0.05:
            runs[-1]["agrees"] = True
            if c < best[0]:
                best = (c, z, label, guard.best_out)
            say("two local fits agree: the minimum is taken as found")
            break
        if best is None or c < best[0]:
            best = (c, z, label, guard.best_out)
    assert best is not None
    c_best, z_best, _, out_best = best
    say("confidence intervals: central-difference Jacobian at the optimum")
    h = np.maximum(step, 1e-3) * np.maximum(1.0, np.abs(z_best))
    cols = []
    for j in range(z_best.size):
        zp, zm = z_best.copy(), z_best.copy()
        zp[j] = min(z_best[j] + h[j], hi[j])
        zm[j] = max(z_best[j] - h[j], lo[j])
        cols += [zp, zm]
    rr = prob.residuals(np.stack(cols, axis=1))
    steps = np.array([cols[2 * j][j] - cols[2 * j + 1][j] for j in range(z_best.size)])
    J = (rr[:, 0::2] - rr[:, 1::2]) / steps[None, :]
    r_best = np.concatenate(out_best[0]).ravel()
    values = z_best * prob.scale
    fit_names = [f.name for f in fit]
    intervals, ident, groups, corr, sv = _identifiability(J, fit_names, values, prob.scale, r_best,
                                                          config.ci_threshold, sysid)
    pins = _pins(J, r_best, prob.rows, names, fit_names, values, prob.scale, config.ci_threshold, sysid)
    span = hi - lo
    at_bound = {f.name: bool(min(z_best[j] - lo[j], hi[j] - z_best[j]) <= 1e-4 * span[j])
                for j, f in enumerate(fit)}
    for f in fit:
        if at_bound[f.name]:
            notes.append(f"{f.name} ended at a bound ({values[fit.index(f)]:.4g}); its interval assumes the bound "
                         "is not active — widen the bounds if that is not physics")
    if "rerun" in modes:
        notes.append("rerun residuals are not smooth in the parameters (quantised feedback, switching "
                     "controllers, the loop compensating plant changes): its intervals are optimistic; "
                     "check them against a windows or replay calibration")
    say("fits before and after")
    after, preds = angle_fits(recordings, _predicted_angles(out_best))
    calibrated = prob.params_of(z_best)
    recs_out = [RecordingFit(n, s.compare.mode, s.weight, False, b, a, pins[n])
                for n, s, b, a in zip(names, setups, before, after)]
    if held_out:
        say(f"held-out recordings ({len(held_out)}): fits before and after, not fitted")
        h_recs, h_cmps = [r for r, _ in held_out], [s.compare for _, s in held_out]
        h_before, _ = recording_fits(h_recs, h_cmps, prob.params_of(z0))
        h_after, h_preds = recording_fits(h_recs, h_cmps, calibrated)
        preds.update(h_preds)
        recs_out += [RecordingFit(r.name, s.compare.mode, s.weight, True, b, a)
                     for (r, s), b, a in zip(held_out, h_before, h_after)]
    sources = dict(calibrated.sources)
    for f, v in zip(fit, values):
        ci = intervals[f.name]
        sources[f.name] = (f"calibrated by srarm-twin calibrate ({mode}) from {', '.join(names)}: "
                           f"{v:.6g} ± {ci:.3g} (95 %)" + ("" if ident[f.name] else "; NOT identifiable from these data"))
    calibrated = dataclasses.replace(calibrated, sources=sources)
    return CalibrationResult(
        params=calibrated, start=start, fit=fit, values=dict(zip([f.name for f in fit], values.tolist())),
        intervals=intervals, identifiable=ident, at_bound=at_bound, not_separable=groups, correlations=corr,
        singular_values=sv,
        recordings=recs_out, cost_start=cost0, cost=c_best, mode=mode, wall_time=time.perf_counter() - started,
        starts=runs, notes=notes, predictions=preds, evaluations=prob.evaluations)


# --------------------------------------------------------------------------- output
def _plot(result: CalibrationResult, folder: Path) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    deg = 180 / math.pi
    for r in result.recordings:
        pred = result.predictions.get(r["name"])
        if pred is None:
            continue
        t = pred["time"] - pred["time"][0]
        fig, ax = plt.subplots(2, 1, figsize=(10, 5), sharex=True, constrained_layout=True)
        ax[0].plot(t, pred["real"] * deg, color="0.2", lw=1.0, label="real")
        ax[0].plot(t, pred["twin"] * deg, color="tab:orange", lw=1.0, label="calibrated twin")
        ax[0].set_ylabel("angle, deg")
        ax[0].legend(loc="upper right")
        ax[0].set_title(f"{r['name']} ({result.mode}): fit {r['fit_before']:.1f} % → {r['fit_after']:.1f} %")
        ax[1].plot(t, (pred["twin"] - pred["real"]) * deg, color="tab:red", lw=0.8)
        ax[1].axhline(0, color="0.5", lw=0.5)
        ax[1].set_ylabel("residual, deg")
        ax[1].set_xlabel("time, s")
        safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in r["name"])
        path = folder / f"residual_{safe}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        paths.append(path)
    return paths


def write_calibration(result: CalibrationResult, out: Path, *, report: Path | None = None,
                      plots: bool = True) -> list[Path]:
    """The calibrated parameters (out, TOML) and out's .report folder (report.json, report.md, plots)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(result.params.to_toml())
    folder = Path(report) if report is not None else out.with_suffix(".report")
    folder.mkdir(parents=True, exist_ok=True)
    write_json(folder / "report.json", result.to_dict())
    (folder / "report.md").write_text(result.report_markdown())
    paths = [out, folder / "report.json", folder / "report.md"]
    if plots:
        paths += _plot(result, folder)
    return paths
