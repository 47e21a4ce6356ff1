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

from .metrics import FULL_SCALE, last40, max_slew, rms, steady_state_errors


def summarize(t: np.ndarray, r: np.ndarray, y: np.ndarray, u: np.ndarray, *, period: float,
              segment_ends: np.ndarray | None = None, weights: np.ndarray | None = None) -> dict[str, Any]:
    """Tracking, effort and adaptation figures of one run; arrays of shape (n,) (weights (n, N)).

    t: the samples' times, s (the log times: gaps where ticks were skipped). "max_slew" is
    `max_slew(t, u, period)`; "duration" is n × period (the time actually run)."""
    t, r, y, u = (np.asarray(a, dtype=float) for a in (t, r, y, u))
    e = r - y
    n = len(e)
    tail = last40(n)
    out: dict[str, Any] = {
        "ticks": n,
        "duration": n * period,
        "rms_error": rms(e),
        "max_abs_error": float(np.max(np.abs(e))) if n else float("nan"),
        "rms_error_last40": rms(e[tail]),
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
