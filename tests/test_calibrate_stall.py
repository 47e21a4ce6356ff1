"""The stall guard that ends a local fit once its cost stops falling: it counts only single
candidates (not finite-difference batches), ends after `patience` of them in a row without a
relative improvement beyond `tol`, and keeps the best point it saw; given the forward-difference
points, it evaluates them beside each candidate and answers least_squares' Jacobian from them."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from mujoco import minimize

from srarm_twin.fit.calibrate import CalibrationConfig, CalibrationError, _forward_points, _Stalled, _StallGuard


def _fake(costs):
    """A sysid-shaped residual function whose k-th single-point call has cost costs[k]
    (residual [sqrt(2 c)]); a batch (p, K) gets zeros."""
    calls = iter(costs)

    def fn(x, params):
        x = np.asarray(x)
        if x.ndim == 2 and x.shape[1] > 1:
            return [np.zeros((3, x.shape[1]))], None, None
        return [np.array([np.sqrt(2.0 * next(calls))])], None, None
    return fn


def test_stops_after_patience_candidates_without_progress_and_keeps_the_best() -> None:
    costs = [1.0, 0.5, 0.4999, 0.6, 0.49995, 0.7]   # after 0.5: improvements below 0.1 % and worse steps
    guard = _StallGuard(_fake(costs), patience=4, tol=1e-3)
    for k, c in enumerate(costs[:5]):
        guard(np.full(2, float(k)), None)
        guard(np.ones((2, 4)), None)                    # a Jacobian batch between candidates: not counted
    with pytest.raises(_Stalled):
        guard(np.full(2, 5.0), None)
    assert guard.evaluations == 6
    assert guard.best_cost == pytest.approx(0.4999) and guard.best_z.tolist() == [2.0, 2.0]


def test_real_progress_resets_the_count_and_zero_patience_never_stops() -> None:
    costs = [1.0, 1.0, 1.0, 0.5, 0.5, 0.5, 0.25]
    guard = _StallGuard(_fake(costs), patience=3, tol=1e-3)
    for k in range(len(costs)):
        guard(np.full(1, float(k)), None)               # two misses, progress, two misses, progress
    assert guard.best_cost == pytest.approx(0.25)
    never = _StallGuard(_fake([1.0] * 50), patience=0, tol=1e-3)
    for _ in range(50):
        never(np.zeros(1), None)
    assert never.evaluations == 50


@pytest.mark.parametrize("field, value", [("stall_evaluations", -1), ("stall_tol", 1.0), ("stall_evaluations", 2.5)])
def test_config_refuses_bad_stall_settings(field, value) -> None:
    with pytest.raises(CalibrationError, match=field):
        CalibrationConfig(**{field: value})


def test_a_point_asked_again_at_once_is_answered_from_the_last_call_and_still_counts() -> None:
    calls = []

    def fn(x, params):
        calls.append(np.asarray(x).copy())
        return [np.array([float(np.sum(x))])], None, None
    guard = _StallGuard(fn, patience=4, tol=1e-3)
    a, b = np.full((2, 1), 1.0), np.full((2, 1), 2.0)
    first = guard(a, None)
    assert guard(a.copy(), None) is first and len(calls) == 1    # the same point bit for bit: no rollout
    guard(b, None)
    guard(a, None)                                               # asked again, not at once: evaluated
    assert len(calls) == 3 and guard.evaluations == 4 and guard.misses == 3
    assert guard.best_out is first and guard.best_z.tolist() == [1.0, 1.0]
    with pytest.raises(_Stalled):                                # the repeats count toward the stall
        guard(a, None)
    assert len(calls) == 3


@pytest.mark.parametrize("x", [[1.0, 0.5, 4.0], [5.0, 0.1, 2.55], [4.99, 3.0, 0.1]])
def test_the_forward_points_are_those_mujoco_minimize_differences_at(x) -> None:
    lo, hi, x = np.array([0.1, 0.1, 0.1]), np.array([5.0, 5.0, 5.0]), np.array(x)
    seen = []
    minimize.jacobian_fd(lambda xh: seen.append(xh.copy()) or np.zeros((1, xh.shape[1])), x.reshape(-1, 1),
                         np.zeros((1, 1)), 1e-2, 0, [lo.reshape(-1, 1), hi.reshape(-1, 1)])
    assert np.array_equal(_forward_points(x, 1e-2, lo, hi), seen[0])


def test_candidates_with_their_jacobian_points_give_the_same_fit_without_a_jacobian_call() -> None:
    t = np.linspace(0.0, 2.0, 20)
    y = 2.0 * np.exp(-1.3 * t) + 0.1
    lo, hi = np.array([0.1, 0.1]), np.array([5.0, 5.0])

    def fit(fd_points):
        calls = []

        def fn(x, params):   # sysid-shaped: residuals (n, K), predictions and measurements per column
            x = np.asarray(x, dtype=float).reshape(2, -1)
            calls.append(x.shape[1])
            r = x[0][None, :] * np.exp(-x[1][None, :] * t[:, None]) + 0.1 - y[:, None]
            return [r], [[None] * x.shape[1]], [[None] * x.shape[1]]
        guard = _StallGuard(fn, 0, 1e-3, fd_points)
        x, trace = minimize.least_squares(np.array([1.0, 0.5]), lambda x: np.concatenate(guard(x, None)[0]),
                                          bounds=[lo, hi], eps=1e-2, verbose=0)
        return x, [log.objective for log in trace], calls, guard.evaluations

    x0, costs0, calls0, n0 = fit(None)
    x1, costs1, calls1, n1 = fit(functools.partial(_forward_points, eps=1e-2, lo=lo, hi=hi))
    assert np.array_equal(x0, x1) and costs0 == costs1 and n0 == n1 and len(costs0) >= 3
    assert set(calls0) == {1, 2} and set(calls1) == {3}             # every Jacobian rode with a candidate
    assert len(calls1) == calls0.count(1)
    assert abs(x1[0] - 2.0) < 1e-6 and abs(x1[1] - 1.3) < 1e-6
