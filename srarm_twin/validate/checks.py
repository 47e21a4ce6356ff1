"""The checks of one run over B variants: per-variant figures, then pass/fail with the worst case.

  figures = measure(batch_run, scenario, thresholds, limits)     # {name: Figure of (B,) values}
  checks = judge(figures, variants, scope="sweep/square")        # [Check, ...], worst variant named

A check passes when every variant meets its threshold. e = r − y in V (10 V = π rad); angles rad."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hardware import default_soft_limits

from srarm_twin.core.jsonout import json_number
from srarm_twin.core.metrics import (hysteresis_changes, hysteresis_cycles, last40, rms, settling_time, slew_rates,
                                     steady_state_error)
from srarm_twin.core.params import TwinParams
from srarm_twin.core.scenarios import Scenario
from srarm_twin.validate.harness import BatchRun
from srarm_twin.validate.spreads import Variant
from srarm_twin.validate.thresholds import Thresholds

CHECKS: dict[str, str] = {
    "command_range": "command within the DAQ range",
    "slew": "command slew within the limit",
    "soft_limits": "angle inside the soft limits",
    "hard_stops": "angle never reaching the hard stops",
    "steady_state": "steady-state error at the end of constant segments",
    "rms_last40": "RMS error over the last 40 % (sine-like references)",
    "settling": "settling time after reference jumps",
    "oscillation": "no sustained oscillation in the steady part",
    "divergence": "no divergence (finite signals, bounded controller state)",
    "stability": "closed loop of the linearised twin stable (converged controller)",
    "gain_margin": "gain margin of the linearised loop (converged controller)",
    "phase_margin": "phase margin of the linearised loop (converged controller)",
}


@dataclass(frozen=True)
class Limits:
    """Where the arm may go and what the DAQ can give: soft (low, high) and hard (low, high)
    angles in rad (hard None: no stops modelled), command range V, slew V/s."""

    soft: tuple[float, float]
    hard: tuple[float, float] | None
    command_range: float
    slew: float

    @classmethod
    def of(cls, params: TwinParams, th: Thresholds) -> Limits:
        hard = params.joint.range
        soft = th.soft_limits if th.soft_limits is not None else default_soft_limits(hard)  # as `hw run`
        rng = th.command_range if th.command_range is not None else params.daq.dac_full_scale
        return cls(tuple(soft), hard, float(rng), th.slew_limit)


@dataclass
class Figure:
    """One check's per-variant values (B,), its threshold and how they compare.

    relation: "<=", "<" or ">=". where: (B,) strings, each variant's worst instant (optional).
    applicable: False when the check does not apply (`note` says why)."""

    values: np.ndarray
    threshold: float
    relation: str
    unit: str
    where: list[str] | None = None
    applicable: bool = True
    note: str = ""

    def passed_each(self) -> np.ndarray:
        meets = {"<=": np.less_equal, "<": np.less, ">=": np.greater_equal}[self.relation]
        with np.errstate(invalid="ignore"):
            return meets(self.values, self.threshold) & ~np.isnan(self.values)

    def worst_index(self) -> int:
        v = np.where(np.isnan(self.values), np.inf if self.relation != ">=" else -np.inf, self.values)
        return int(np.argmin(v) if self.relation == ">=" else np.argmax(v))


@dataclass(frozen=True)
class Check:
    """One check's verdict over a run's variants: the worst value against the threshold."""

    name: str
    scope: str
    passed: bool
    value: float
    threshold: float
    relation: str
    unit: str
    worst_variant: int | None
    worst_values: Mapping[str, Any] = field(default_factory=dict)
    failing_variants: int = 0
    variants: int = 1
    detail: str = ""
    applicable: bool = True

    @property
    def key(self) -> str:
        return f"{self.scope}/{self.name}"

    def to_mapping(self) -> dict[str, Any]:
        return {"name": self.name, "scope": self.scope, "description": CHECKS.get(self.name, self.name),
                "passed": self.passed, "applicable": self.applicable, "value": json_number(self.value),
                "threshold": json_number(self.threshold), "relation": self.relation, "unit": self.unit,
                "variants": self.variants, "failing_variants": self.failing_variants,
                "worst": {"variant": self.worst_variant, "values": dict(self.worst_values)}, "detail": self.detail}


@dataclass(frozen=True)
class Segment:
    """A constant stretch of the reference, ticks [start, end); jump: the step into it, V."""

    start: int
    end: int
    jump: float


def scored_segments(reference: np.ndarray, scenario: Scenario, period: float, th: Thresholds) -> list[Segment]:
    """The constant segments ending after the transient, each at least steady_window long."""
    n, duration = len(reference), len(reference) * period
    out = []
    for t_end in scenario.segment_ends(duration):
        end = min(n, int(round(t_end / period)))
        if end <= 0 or t_end < th.transient_of(duration) - 1e-9:
            continue
        level = reference[end - 1]
        differs = np.flatnonzero(reference[:end] != level)
        start = int(differs[-1] + 1) if differs.size else 0
        if (end - start) * period < th.steady_window - 1e-12:
            continue
        out.append(Segment(start, end, float(level - (reference[start - 1] if start > 0 else 0.0))))
    return out


def measure(run: BatchRun, scenario: Scenario, th: Thresholds, limits: Limits) -> dict[str, Figure]:
    """Every tracking, limit and divergence figure of a run, per variant."""
    rec, dt = run.recorder, run.period
    k = max(0, min(run.result.ticks, rec.n))
    r = np.asarray(run.references, dtype=float)
    r2 = (r[:k, None] if r.ndim == 1 else r[:k]) * np.ones((1, rec.batch))
    y, u, raw, q = rec.y[:k], rec.u[:k], rec.raw[:k], rec.q[:k]
    e = r2 - y
    figs: dict[str, Figure] = {}
    t_of = lambda i: f"t = {i * dt:.3f} s"  # noqa: E731

    # the command: raw (before the safety stage) against the DAQ range and the slew limit
    absraw = np.abs(raw)
    figs["command_range"] = Figure(absraw.max(axis=0, initial=0.0), limits.command_range, "<=", "V",
                                   [t_of(i) for i in _argmax0(absraw)])
    t = np.arange(k) * dt
    slew = slew_rates(t, raw, dt, against=u)  # the raw command against the one written before it
    figs["slew"] = Figure(slew.max(axis=0, initial=0.0), limits.slew * (1 + 1e-9), "<=", "V/s",
                          [t_of(i) for i in _argmax0(slew)])

    figs["soft_limits"] = _reached(q, limits.soft, "<=", "× limit", "soft limits", t_of)
    figs["hard_stops"] = (_reached(q, limits.hard, "<", "× stop", "stops", t_of) if limits.hard is not None else
                          Figure(np.zeros(rec.batch), 1.0, "<", "× stop", applicable=False,
                                 note="the twin has no hard stops (joint.range unset)"))

    segments = scored_segments(r2[:, 0], scenario, dt, th)
    figs.update(_tracking(t, e, segments, dt, th, scenario, k))
    figs["oscillation"] = _oscillation(e, segments, dt, th)
    figs["divergence"] = _divergence(run, y, u, raw, q, th)
    return figs


def _reached(q: np.ndarray, limits: tuple[float, float], relation: str, unit: str, label: str, t_of) -> Figure:
    """The fraction of the angle limits (low, high) rad that q (k, B) reaches, 1 = on a limit."""
    lo, hi = limits
    used = np.maximum(q / hi, q / lo)
    where = [f"{t_of(i)}, q = {q[i, j]:.3f} rad, {label} [{lo:.3f}, {hi:.3f}] rad"
             for j, i in enumerate(_argmax0(used))]
    return Figure(_nanmax0(used), 1.0, relation, unit, where)


def _argmax0(a: np.ndarray) -> np.ndarray:
    if a.shape[0] == 0:
        return np.zeros(a.shape[1], dtype=int)
    return np.argmax(np.where(np.isnan(a), -np.inf, a), axis=0)


def _nanmax0(a: np.ndarray) -> np.ndarray:
    if a.shape[0] == 0:
        return np.zeros(a.shape[1])
    return np.where(np.isnan(a).any(axis=0), np.inf, np.max(np.where(np.isnan(a), -np.inf, a), axis=0))


def _tracking(t: np.ndarray, e: np.ndarray, segments: Sequence[Segment], dt: float, th: Thresholds,
              scenario: Scenario, k: int) -> dict[str, Figure]:
    b = e.shape[1]
    na = lambda thr, unit, note: Figure(np.zeros(b), thr, "<=", unit, applicable=False, note=note)  # noqa: E731
    figs: dict[str, Figure] = {}
    t0 = th.transient_of(k * dt)
    if segments:
        ss = np.stack([np.abs(steady_state_error(t, e, s.end * dt, max(th.steady_window, dt)))
                       for s in segments])  # (S, B)
        worst = np.argmax(np.where(np.isnan(ss), np.inf, ss), axis=0)
        figs["steady_state"] = Figure(_nanmax0(ss), th.steady_state, "<=", "V",
                                      [f"segment ending at {segments[i].end * dt:g} s" for i in worst])
        jumps = [s for s in segments if s.start > 0 and s.start * dt >= t0 - 1e-9 and s.jump != 0.0]
        if jumps:
            bands = [max(th.settling_band * abs(s.jump), th.steady_state) for s in jumps]
            settle = np.stack([settling_time(np.arange(s.end - s.start) * dt, e[s.start:s.end], band)
                               for s, band in zip(jumps, bands)])  # (J, B)
            worst = np.argmax(settle, axis=0)
            figs["settling"] = Figure(
                settle.max(axis=0), th.settling_time, "<=", "s",
                [f"jump of {jumps[i].jump:+.2f} V at {jumps[i].start * dt:g} s, band ±{bands[i]:.3g} V"
                 + (" (never settled)" if not np.isfinite(settle[i, j]) else "") for j, i in enumerate(worst)])
        else:
            figs["settling"] = na(th.settling_time, "s", f"no reference jump after the transient ({t0:g} s)")
    else:
        why = ("the reference has no constant segments" if not hasattr(scenario.signal, "segment_ends")
               else f"no constant segment ends after the transient ({t0:g} s)")
        figs["steady_state"], figs["settling"] = na(th.steady_state, "V", why), na(th.settling_time, "s", why)
    if not hasattr(scenario.signal, "segment_ends") and k:  # a reference without constant segments
        tail = last40(k)
        figs["rms_last40"] = Figure(rms(e[tail], axis=0), th.rms_last40, "<=", "V",
                                    [f"over {tail.start * dt:g}–{k * dt:g} s"] * b)
    else:
        figs["rms_last40"] = na(th.rms_last40, "V", "the reference has constant segments (scored by steady_state)")
    return figs


def _frequency(x: np.ndarray, h: float, dt: float) -> float:
    """Hz of the oscillation in x (m,): half-periods between its first and last `hysteresis_changes`."""
    ticks = np.flatnonzero(hysteresis_changes(np.asarray(x, dtype=float)[:, None], h)[:, 0])
    if len(ticks) < 2:
        return 0.0
    return (len(ticks) - 1) / 2.0 / ((ticks[-1] - ticks[0]) * dt)


def _moving_average(x: np.ndarray, w: int) -> np.ndarray:
    """Centred moving average over w rows of (m, B), 'valid' part: (m − w + 1, B)."""
    c = np.cumsum(np.vstack([np.zeros((1, x.shape[1])), x]), axis=0)
    return (c[w:] - c[:-w]) / w


def _oscillation(e: np.ndarray, segments: Sequence[Segment], dt: float, th: Thresholds) -> Figure:
    """Amplitude (√2·RMS, V) of a sustained oscillation in the steady windows; 0 where none."""
    k, b = e.shape
    windows: list[tuple[np.ndarray, str]] = []  # (residual, label)
    for s in segments:
        a = s.start + (s.end - s.start) // 2
        if s.end - a > 2:
            windows.append((e[a:s.end] - e[a:s.end].mean(axis=0), f"{a * dt:g}–{s.end * dt:g} s"))
    if not segments and k:
        a = last40(k).start
        w = max(1, int(round(th.oscillation_highpass / dt)))
        win = e[a:]
        if len(win) > w + 2:
            res = win[w // 2: w // 2 + len(win) - w + 1] - _moving_average(win, w)
            windows.append((res, f"{a * dt:g}–{k * dt:g} s"))
    value = np.zeros(b)
    where = ["none" if windows else "no steady window"] * b
    for res, label in windows:
        amp = np.sqrt(2.0 * np.mean(res**2, axis=0))
        cycles = hysteresis_cycles(res, th.oscillation_amplitude / 2)
        amp = np.where(np.isfinite(amp), amp, np.inf)
        sustained = np.where(cycles >= th.oscillation_cycles, amp, 0.0)
        for j in np.flatnonzero(sustained > value):
            hz = _frequency(res[:, j], th.oscillation_amplitude / 2, dt)
            where[j] = f"{cycles[j]:g} cycles ≈ {hz:.2f} Hz in {label}"
        value = np.maximum(value, sustained)
    return Figure(value, th.oscillation_amplitude, "<=", "V", where,
                  note=f"sustained: ≥ {th.oscillation_cycles} cycles beyond ±{th.oscillation_amplitude / 2:g} V")


def _divergence(run: BatchRun, y, u, raw, q, th: Thresholds) -> Figure:
    rec, b = run.recorder, run.recorder.batch
    keys = sorted(rec.state_max)
    state = np.stack([rec.state_max[kk] for kk in keys]) if keys else np.zeros((1, b))
    value = state.max(axis=0)
    where = [f"|{keys[i]}| largest" if keys else "no controller state" for i in np.argmax(state, axis=0)]
    bad = ~np.all([np.isfinite(x).all(axis=0) for x in (y, u, raw, q)], axis=0) | rec.nonfinite_state
    value = np.where(bad, np.inf, value)
    for j in np.flatnonzero(bad):
        where[j] = "a signal or the controller state is not finite"
    if not run.result.completed:
        value = np.full(b, np.inf)
        where = [f"run stopped at tick {run.result.ticks}: {run.result.reason} ({run.result.detail})"] * b
    return Figure(value, th.state_bound, "<=", "", where)


def judge(figures: Mapping[str, Figure], variants: Sequence[Variant], *, scope: str) -> list[Check]:
    """One Check per figure: passed when every variant passes; the worst variant named."""
    out = []
    for name, fig in figures.items():
        n = len(fig.values)
        if not fig.applicable:
            out.append(Check(name, scope, True, math.nan, fig.threshold, fig.relation, fig.unit, None, {},
                             0, n, fig.note or "not applicable", applicable=False))
            continue
        ok, i = fig.passed_each(), fig.worst_index()
        v = variants[i]
        detail = "; ".join(x for x in (fig.where[i] if fig.where else "", fig.note) if x)
        ties = int(np.sum(fig.values == fig.values[i]))
        if n > 1 and ties > 1:
            detail += f"; {ties} of {n} variants reach this value"
        out.append(Check(name, scope, bool(ok.all()), float(fig.values[i]), fig.threshold, fig.relation,
                         fig.unit, v.id, dict(v.values), int((~ok).sum()), n, detail))
    return out
