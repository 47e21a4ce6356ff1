"""A run's figures of merit, from the arrays of its log (or of a recorder).

  s = summarize(t, r, y, u, period=1e-3, segment_ends=sc.segment_ends(100.0), weights=theta)
  s["rms_error_last40"], s["steady_state"], s["max_slew"]

Errors are e = r − y in volts (10 V = π rad); full scale is 10 V. Times are the log's
(seconds, one per sample): a hardware log has no samples at the ticks its clock skipped, so
rates come from the actual time differences, never from index × period.
"""

from __future__ import annotations

from typing import Any

import numpy as np

FULL_SCALE = 10.0  # V


def steady_state_errors(t: np.ndarray, e: np.ndarray, segment_ends: np.ndarray,
                        window: float = 0.1) -> list[dict[str, float]]:
    """Mean error over the last `window` s of each constant segment, V."""
    out = []
    for end in segment_ends:
        mask = (t < end - 1e-9) & (t >= end - window - 1e-9)
        if mask.any():
            out.append({"t_end": float(end), "error": float(np.mean(e[mask]))})
    return out


def max_slew(t: np.ndarray, u: np.ndarray, period: float) -> float:
    """max |Δu/Δt| over the samples, V/s: each command against the one before it, over the time
    between them (a gap of skipped ticks spreads the change over the gap), and the first one
    against the 0 V safe state one period before it. Time differences within 1e-6 of a whole
    number of periods count as exactly that many periods (the log's times are whole ticks). t: (n,) s, strictly increasing; u: (n,) V
    or (n, B) for a batch run (the maximum over the batch)."""
    t, u = np.asarray(t, dtype=float), np.asarray(u, dtype=float)
    if not len(u):
        return float("nan")
    if t.shape != u.shape[:1]:
        raise ValueError(f"max_slew: t must have one time per command, got shape {t.shape} for {u.shape[0]} commands")
    dt = np.diff(t, prepend=t[0] - period)
    if not np.all(dt > 0):
        k = int(np.argmin(dt > 0))
        raise ValueError(f"max_slew: times must increase, got t[{k}] = {t[k]!r} after {t[k] - dt[k]!r}")
    # log times are whole ticks: a difference that is a whole number of periods (up to the float
    # noise of times in seconds) counts as exactly that, so a gapless log gives |Δu| / period
    steps = dt / period
    whole = np.rint(steps)
    dt = np.where((whole >= 1) & (np.abs(steps - whole) <= 1e-6 * whole), whole * period, dt)
    du = np.diff(u, axis=0, prepend=np.zeros((1,) + u.shape[1:]))
    return float(np.max(np.abs(du) / dt.reshape((-1,) + (1,) * (u.ndim - 1))))


def summarize(t: np.ndarray, r: np.ndarray, y: np.ndarray, u: np.ndarray, *, period: float,
              segment_ends: np.ndarray | None = None, weights: np.ndarray | None = None) -> dict[str, Any]:
    """Tracking, effort and adaptation figures of one run; arrays of shape (n,) (weights (n, N)).

    t: the samples' times, s (the log times: gaps where ticks were skipped). "max_slew" is
    `max_slew(t, u, period)`; "duration" is n × period (the time actually run)."""
    t, r, y, u = (np.asarray(a, dtype=float) for a in (t, r, y, u))
    e = r - y
    n = len(e)
    tail = slice(int(0.6 * n), n)
    out: dict[str, Any] = {
        "ticks": n,
        "duration": n * period,
        "rms_error": float(np.sqrt(np.mean(e**2))) if n else float("nan"),
        "max_abs_error": float(np.max(np.abs(e))) if n else float("nan"),
        "rms_error_last40": float(np.sqrt(np.mean(e[tail] ** 2))) if n else float("nan"),
        "max_abs_error_last40": float(np.max(np.abs(e[tail]))) if n else float("nan"),
        "max_abs_command": float(np.max(np.abs(u))) if n else float("nan"),
        "max_slew": max_slew(t, u, period),
        "full_scale": FULL_SCALE,
    }
    if segment_ends is not None and len(segment_ends):
        ss = steady_state_errors(t, e, np.asarray(segment_ends))
        out["steady_state"] = ss
        if ss:
            out["max_abs_steady_state"] = max(abs(s["error"]) for s in ss)
    if weights is not None and len(weights):
        final = np.asarray(weights[-1], dtype=float)
        mean = float(np.mean(final))
        out["final_weights"] = final.tolist()
        out["weight_mean"] = mean
        out["weight_spread"] = float(np.std(final) / abs(mean)) if mean != 0 else float("inf")
    return out
