"""The figures of merit, defined once: steady state, last 40 %, steps, sign changes, slew, trends, fit.

  m = signal_metrics(t, y_real, y_twin)          # SignalMetrics(fit=97.1, rmse=..., lag=0.004, ...)
  e_ss = steady_state_error(t, e, end=10.0)      # mean error over the last 0.1 s before 10 s
  e[last40(len(e))]                              # the last 40 % of a run

Signals (n,) at the same instants t (s, strictly increasing, irregular allowed)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from srarm_twin.core.jsonout import JsonRecord


class MetricsError(ValueError):
    """Signals that cannot be compared (lengths, too few samples, non-finite values)."""


@dataclass(frozen=True)
class SignalMetrics(JsonRecord):
    """Real against twin: fit (`nrmse_fit`, %), rmse and max_error (signal's unit), lag (s), n samples."""

    fit: float
    rmse: float
    max_error: float
    lag: float
    n: int


def _pair(y: npt.ArrayLike, yhat: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    y, yhat = np.asarray(y, dtype=float), np.asarray(yhat, dtype=float)
    if y.shape != yhat.shape or y.ndim != 1:
        raise MetricsError(f"real and twin signals must be (n,) arrays of one length, got shapes {y.shape} and {yhat.shape}")
    if y.size < 2:
        raise MetricsError(f"need at least 2 samples to compare, got {y.size}")
    if not (np.isfinite(y).all() and np.isfinite(yhat).all()):
        raise MetricsError("signals to compare must be finite (the twin may have diverged)")
    return y, yhat


def nrmse_fit(y: npt.ArrayLike, yhat: npt.ArrayLike) -> float:
    """100·(1 − ‖y − ŷ‖/‖y − ȳ‖), %; 100 when y is constant and ŷ equals it, else −inf for constant y."""
    y, yhat = _pair(y, yhat)
    err = float(np.linalg.norm(y - yhat))
    spread = float(np.linalg.norm(y - y.mean()))
    if spread == 0.0:
        return 100.0 if err == 0.0 else -math.inf
    return 100.0 * (1.0 - err / spread)


def rmse(y: npt.ArrayLike, yhat: npt.ArrayLike) -> float:
    """Root mean square of y − ŷ, y's unit; MetricsError as `_pair`."""
    y, yhat = _pair(y, yhat)
    return float(np.sqrt(np.mean((y - yhat) ** 2)))


def max_error(y: npt.ArrayLike, yhat: npt.ArrayLike) -> float:
    y, yhat = _pair(y, yhat)
    return float(np.max(np.abs(y - yhat)))


def uniform_grid(t: npt.ArrayLike) -> tuple[np.ndarray, float]:
    """A uniform grid over t at its median sample period (s): (grid (m,), period)."""
    t = np.asarray(t, dtype=float)
    dt = float(np.median(np.diff(t)))
    if not dt > 0:
        raise MetricsError("sample times must be strictly increasing")
    m = int(math.floor((t[-1] - t[0]) / dt + 1e-9)) + 1
    return t[0] + dt * np.arange(m), dt


def estimate_lag(t: npt.ArrayLike, y: npt.ArrayLike, yhat: npt.ArrayLike) -> float:
    """Delay of yhat behind y, s (positive: yhat late), at the peak of the Pearson correlation over
    each overlap, on `uniform_grid`, shifts within ±min(duration/4, 1 s), sub-sample by a parabola
    through the peak; nan when either is constant."""
    t = np.asarray(t, dtype=float)
    y, yhat = _pair(y, yhat)
    grid, dt = uniform_grid(t)
    a, b = (v - v.mean() for v in (np.interp(grid, t, y), np.interp(grid, t, yhat)))
    if not (np.ptp(a) > 0 and np.ptp(b) > 0):
        return math.nan
    n = len(grid)
    kmax = max(1, min(n - 3, int(round(min((grid[-1] - grid[0]) / 4, 1.0) / dt))))
    nfft = 1 << int(math.ceil(math.log2(2 * n)))
    # cross[k] = sum_i a[i] b[i + k] (b delayed by k samples matches a at k)
    cross = np.fft.irfft(np.conj(np.fft.rfft(a, nfft)) * np.fft.rfft(b, nfft), nfft)
    lags = np.arange(-kmax, kmax + 1)
    m = (n - np.abs(lags)).astype(float)
    ca, ca2 = np.concatenate([[0.0], np.cumsum(a)]), np.concatenate([[0.0], np.cumsum(a * a)])
    cb, cb2 = np.concatenate([[0.0], np.cumsum(b)]), np.concatenate([[0.0], np.cumsum(b * b)])
    # overlap for lag k: a[i0:i1] with b[i0 + k:i1 + k]
    i0 = np.maximum(0, -lags)
    i1 = np.minimum(n, n - lags)
    sa, sa2 = ca[i1] - ca[i0], ca2[i1] - ca2[i0]
    sb, sb2 = cb[i1 + lags] - cb[i0 + lags], cb2[i1 + lags] - cb2[i0 + lags]
    cov = cross[lags % nfft] - sa * sb / m
    var = np.maximum(sa2 - sa * sa / m, 0.0) * np.maximum(sb2 - sb * sb / m, 0.0)
    rho = np.where(var > 0, cov / np.sqrt(np.where(var > 0, var, 1.0)), -np.inf)
    i = int(np.argmax(rho))
    shift = float(lags[i])
    if 0 < i < len(rho) - 1 and np.isfinite(rho[i - 1]) and np.isfinite(rho[i + 1]):
        y0, y1, y2 = rho[i - 1], rho[i], rho[i + 1]
        denom = y0 - 2 * y1 + y2
        if denom < 0:
            shift += 0.5 * (y0 - y2) / denom
    return shift * dt


def signal_metrics(t: npt.ArrayLike, y: npt.ArrayLike, yhat: npt.ArrayLike) -> SignalMetrics:
    """Fit, RMSE, max error and lag of yhat (twin) against y (real), sampled at t (s)."""
    y, yhat = _pair(y, yhat)
    return SignalMetrics(fit=nrmse_fit(y, yhat), rmse=rmse(y, yhat), max_error=max_error(y, yhat),
                         lag=estimate_lag(t, y, yhat), n=int(y.size))


# --------------------------------------------------------------------------- steps
@dataclass(frozen=True)
class StepResponse(JsonRecord):
    """One step of a response. rise_time: 10 → 90 % of the step, s (nan: level never reached).
    overshoot: % of the step size. settling_time: s to stay within ±band of the step size of the
    final value (inf: never). steady_state_error: reference − mean over the segment's last 10 %."""

    rise_time: float
    overshoot: float
    settling_time: float
    steady_state_error: float


@dataclass(frozen=True)
class Step:
    """A jump of the reference at time t (s) from level `before` to `after`, held until `end` (s)."""

    time: float
    before: float
    after: float
    end: float


def find_steps(t: npt.ArrayLike, reference: npt.ArrayLike, *, min_hold: float = 0.2) -> list[Step]:
    """The reference's jumps: changes between consecutive samples over 5 % of its full span,
    followed by a level held (within 0.5 % of the span) for at least min_hold s."""
    t, r = np.asarray(t, dtype=float), np.asarray(reference, dtype=float)
    span = float(np.ptp(r)) if r.size else 0.0
    if span == 0.0:
        return []
    jumps = np.flatnonzero(np.abs(np.diff(r)) > 0.05 * span) + 1
    steps: list[Step] = []
    for n, j in enumerate(jumps):
        stop = jumps[n + 1] if n + 1 < len(jumps) else len(r)
        level = r[j]
        held = np.abs(r[j:stop] - level) <= 0.005 * span
        k = j + (int(np.argmin(held)) if not held.all() else stop - j)
        end = t[k - 1]
        if end - t[j] >= min_hold:
            steps.append(Step(time=float(t[j]), before=float(r[j - 1]), after=float(level), end=float(end)))
    return steps


def settling_time(since: np.ndarray, deviation: np.ndarray, band: float | np.ndarray) -> float | np.ndarray:
    """Time from a step until |deviation| stays within band, s (0: never outside; inf: still outside
    at the end; NaN counts as outside). since: (m,) s since the step; deviation: (m,) or (m, B);
    band: scalar or (B,)."""
    outside = ~(np.abs(deviation) <= band)
    m = outside.shape[0]
    last = m - 1 - np.argmax(outside[::-1], axis=0)
    after = np.minimum(last + 1, m - 1)
    settled = np.where(outside.any(axis=0), np.asarray(since)[after], 0.0)
    out = np.where(outside[-1], np.inf, settled)
    return float(out) if out.ndim == 0 else out


def step_response(t: npt.ArrayLike, y: npt.ArrayLike, step: Step, *, band: float = 0.02) -> StepResponse:
    """Rise time, overshoot, settling time and steady-state error of y over one step."""
    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    sel = (t >= step.time) & (t <= step.end)
    ts, ys = t[sel], y[sel]
    size = step.after - step.before
    if ts.size < 3 or size == 0:
        return StepResponse(math.nan, math.nan, math.nan, math.nan)
    sign = 1.0 if size > 0 else -1.0
    progress = sign * (ys - step.before) / abs(size)       # 0 at the old level, 1 at the new
    tail = max(1, ts.size // 10)
    final = float(ys[-tail:].mean())

    def first(level: float) -> float:
        idx = np.flatnonzero(progress >= level)
        return float(ts[idx[0]]) if idx.size else math.nan

    return StepResponse(rise_time=first(0.9) - first(0.1), overshoot=max(0.0, 100.0 * (float(progress.max()) - 1.0)),
                        settling_time=settling_time(ts - step.time, ys - final, band * abs(size)),
                        steady_state_error=step.after - final)


def step_table(t: npt.ArrayLike, reference: npt.ArrayLike, y: npt.ArrayLike,
               yhat: npt.ArrayLike) -> list[dict[str, object]]:
    """For each reference step: its time and levels, and the real and twin step figures side by side."""
    return [{"time": step.time, "from": step.before, "to": step.after,
             "real": step_response(t, y, step).to_dict(), "twin": step_response(t, yhat, step).to_dict()}
            for step in find_steps(t, reference)]


def lowpass(t: npt.ArrayLike, y: npt.ArrayLike, cutoff: float, *, order: int = 2) -> np.ndarray:
    """y (n,) low-passed at `cutoff` Hz (zero-phase Butterworth of `order` on `uniform_grid`, read
    back at t); unchanged at or above the grid's Nyquist frequency or with too few samples."""
    from scipy.signal import butter, sosfiltfilt

    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    if not cutoff > 0:
        raise MetricsError(f"low-pass cutoff must be > 0 Hz, got {cutoff!r}")
    grid, dt = uniform_grid(t)
    if cutoff >= 0.5 / dt:
        return y.copy()
    sos = butter(order, cutoff, fs=1.0 / dt, output="sos")
    yg = np.interp(grid, t, y)
    if yg.size <= 3 * (2 * len(sos) + 1):
        return y.copy()
    return np.interp(t, grid, sosfiltfilt(sos, yg))


def hold_level(t: npt.ArrayLike, y: npt.ArrayLike, step: Step) -> float:
    """The mean of y over the last quarter of a reference step's hold, y's unit; nan with no sample there."""
    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    start = step.end - 0.25 * (step.end - step.time)
    sel = (t >= start) & (t <= step.end)
    return float(y[sel].mean()) if sel.any() else math.nan


# --------------------------------------------------------------------------- a run's figures
FULL_SCALE = 10.0  # V: the potentiometer's and the DAQ's span (±10 V = ±π rad); 1 % is 0.1 V
STEADY_WINDOW = 0.1  # s: a constant segment's steady state is the mean error over its last 0.1 s
TAIL_START = 0.6  # the "last 40 %" of a run starts at sample int(0.6·n)
ADAPTATION = 40.0  # s: two AFIR leak time constants 1/(1 − γ) at the thesis's γ; converged figures after it


def last40(n: int) -> slice:
    """The samples of the last 40 % of a run of n samples: [int(0.6·n), n)."""
    return slice(int(TAIL_START * n), n)


def rms(x: np.ndarray, axis: int = 0) -> float | np.ndarray:
    """Root mean square over axis (nan for no samples)."""
    x = np.asarray(x, dtype=float)
    if x.shape[axis] == 0:
        return math.nan
    out = np.sqrt(np.mean(x**2, axis=axis))
    return float(out) if np.ndim(out) == 0 else out


def steady_state_error(t: np.ndarray, e: np.ndarray, end: float,
                       window: float = STEADY_WINDOW) -> float | np.ndarray | None:
    """Mean of e over end − window ≤ t < end (1e-9 s slack), e's unit; None with no sample there.
    t: (n,) s; e: (n,) or (n, B)."""
    mask = (t < end - 1e-9) & (t >= end - window - 1e-9)
    if not mask.any():
        return None
    out = np.mean(e[mask], axis=0)
    return float(out) if np.ndim(out) == 0 else out


def steady_state_errors(t: np.ndarray, e: np.ndarray, segment_ends: np.ndarray) -> list[dict[str, float]]:
    """`steady_state_error` at each segment end that has samples: [{"t_end", "error"}], s and V."""
    return [{"t_end": float(end), "error": v} for end in segment_ends
            if (v := steady_state_error(t, e, float(end))) is not None]


def hysteresis_changes(x: np.ndarray, h: float) -> np.ndarray:
    """Where x (m, B) changes sign between excursions beyond ±h: (m − 1, B) bool, True at k for a
    change between samples k and k + 1."""
    m = x.shape[0]
    s = np.where(x > h, 1, np.where(x < -h, -1, 0)).astype(np.int8)
    idx = np.where(s != 0, np.arange(m)[:, None], 0)
    np.maximum.accumulate(idx, axis=0, out=idx)
    ff = np.take_along_axis(s, idx, axis=0)
    return (ff[1:] != ff[:-1]) & (ff[:-1] != 0)


def hysteresis_crossings(x: np.ndarray, h: float) -> np.ndarray | int:
    """Sign changes of x between excursions beyond ±h; x (m,) or (m, B) → int or (B,). Out and back is 2."""
    x = np.asarray(x, dtype=float)
    changes = hysteresis_changes(x[:, None] if x.ndim == 1 else x, h).sum(axis=0)
    return int(changes[0]) if x.ndim == 1 else changes


def hysteresis_cycles(x: np.ndarray, h: float) -> np.ndarray:
    """Full cycles in each column of x (m, B): `hysteresis_crossings` / 2."""
    return hysteresis_crossings(x, h) / 2.0


def slew_rates(t: np.ndarray, u: np.ndarray, period: float, *, previous: tuple[float, Any] | None = None,
               against: np.ndarray | None = None) -> np.ndarray:
    """|Δu/Δt| of each sample, V/s; t (n,) s strictly increasing, u and against (n,) or (n, B) V → u's shape.

    The command before u[k] is against[k − 1] (default u); before the first, `previous` (time s,
    command), else 0 V one period before. Time steps within 1e-6 of whole periods count as whole
    periods (a gap spreads the change over the gap)."""
    t, u = np.asarray(t, dtype=float), np.asarray(u, dtype=float)
    if t.shape != u.shape[:1]:
        raise ValueError(f"max_slew: t must have one time per command, got shape {t.shape} for {u.shape[0]} commands")
    t_before, u_before = (t[0] - period if len(t) else 0.0, np.zeros(u.shape[1:])) if previous is None else previous
    dt = np.diff(t, prepend=t_before)
    if not np.all(dt > 0):
        k = int(np.argmin(dt > 0))
        raise ValueError(f"max_slew: times must increase, got t[{k}] = {t[k]!r} after {t[k] - dt[k]!r}")
    steps = dt / period
    whole = np.rint(steps)
    dt = np.where((whole >= 1) & (np.abs(steps - whole) <= 1e-6 * whole), whole * period, dt)
    before = u if against is None else np.asarray(against, dtype=float)
    first = np.reshape(np.asarray(u_before, dtype=float), (1,) + u.shape[1:])
    du = u - np.concatenate([first, before[:-1]])
    return np.abs(du) / dt.reshape((-1,) + (1,) * (u.ndim - 1))


def max_slew(t: np.ndarray, u: np.ndarray, period: float, previous: tuple[float, Any] | None = None) -> float:
    """max `slew_rates` (a batch's too), V/s; nan for no samples. previous: (time s, command) before t[0]."""
    u = np.asarray(u, dtype=float)
    if not len(u):
        return float("nan")
    return float(np.max(slew_rates(t, u, period, previous=previous)))


@dataclass(frozen=True)
class Trend:
    """Least-squares line through n points (x, y): slope (y per x), its stderr, the one-sided p of slope < 0."""

    slope: float
    stderr: float
    p_decreasing: float
    n: int


def decreasing_trend(x: npt.ArrayLike, y: npt.ArrayLike) -> Trend:
    """Fit y = a + b·x by least squares; p_decreasing small when b < 0 is significant (≥ 3 points, else nan)."""
    from scipy import stats

    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if x.size < 3:
        return Trend(math.nan, math.nan, math.nan, int(x.size))
    fit = stats.linregress(x, y)
    if fit.stderr == 0:
        p = 0.0 if fit.slope < 0 else 1.0
    else:
        p = float(stats.t.cdf(fit.slope / fit.stderr, x.size - 2))
    return Trend(float(fit.slope), float(fit.stderr), p, int(x.size))
