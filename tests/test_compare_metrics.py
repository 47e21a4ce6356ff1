"""Comparison metrics against closed forms: fit %, RMSE, lag by cross-correlation, step figures."""

from __future__ import annotations

import math

import numpy as np
import pytest

from srarm_twin.core.metrics import (MetricsError, Step, estimate_lag, find_steps, nrmse_fit, signal_metrics,
                                step_response, step_table)


def _signal(t: np.ndarray) -> np.ndarray:
    return np.sin(2 * np.pi * 0.7 * t) + 0.5 * np.sign(np.sin(2 * np.pi * 0.23 * t))


def test_identical_signals_fit_100_and_zero_lag() -> None:
    t = np.arange(0, 10, 1e-3)
    y = _signal(t)
    m = signal_metrics(t, y, y.copy())
    assert m.fit == 100.0 and m.rmse == 0.0 and m.max_error == 0.0
    assert m.lag == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("delay", [0.005, 0.0025, -0.012])
def test_lag_of_a_shifted_copy(delay: float) -> None:
    t = np.arange(0, 10, 1e-3)
    y = np.sin(2 * np.pi * 0.7 * t) + 0.3 * np.sin(2 * np.pi * 1.9 * t)
    late = np.sin(2 * np.pi * 0.7 * (t - delay)) + 0.3 * np.sin(2 * np.pi * 1.9 * (t - delay))
    assert estimate_lag(t, y, late) == pytest.approx(delay, abs=1e-4)


def test_lag_on_irregular_instants() -> None:
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.uniform(0.002, 0.008, 2000))
    f = lambda x: np.sin(2 * np.pi * 0.4 * x) + 0.2 * np.sin(2 * np.pi * 1.3 * x)  # noqa: E731
    assert estimate_lag(t, f(t), f(t - 0.005)) == pytest.approx(0.005, abs=3e-4)


def test_fit_rmse_max_against_numpy() -> None:
    rng = np.random.default_rng(0)
    y = rng.normal(size=500)
    yhat = y + rng.normal(scale=0.1, size=500)
    m = signal_metrics(np.arange(500) * 0.01, y, yhat)
    assert m.rmse == pytest.approx(np.sqrt(np.mean((y - yhat) ** 2)))
    assert m.max_error == pytest.approx(np.max(np.abs(y - yhat)))
    assert m.fit == pytest.approx(100 * (1 - np.linalg.norm(y - yhat) / np.linalg.norm(y - y.mean())))
    assert nrmse_fit(y, np.full_like(y, y.mean())) == pytest.approx(0.0, abs=1e-12)


def test_bad_signals_are_refused() -> None:
    with pytest.raises(MetricsError, match="one length"):
        signal_metrics(np.arange(3), np.zeros(3), np.zeros(4))
    with pytest.raises(MetricsError, match="finite"):
        signal_metrics(np.arange(3), np.zeros(3), np.array([0.0, np.nan, 0.0]))


def test_first_order_step_figures_match_closed_form() -> None:
    tau = 0.2
    t = np.arange(0, 5, 1e-4)
    y = np.where(t < 1, 0.0, 2.0 * (1 - np.exp(-(t - 1) / tau)))
    r = np.where(t < 1, 0.0, 2.0)
    (step,) = find_steps(t, r)
    assert step.time == pytest.approx(1.0) and step.after == 2.0
    s = step_response(t, y, step)
    assert s.rise_time == pytest.approx(tau * math.log(9), rel=1e-3)
    assert s.settling_time == pytest.approx(tau * math.log(50), rel=1e-3)
    assert s.overshoot == 0.0
    assert s.steady_state_error == pytest.approx(0.0, abs=1e-6)


def test_second_order_overshoot_matches_closed_form() -> None:
    zeta, wn = 0.3, 8.0
    t = np.arange(0, 6, 1e-4)
    wd = wn * math.sqrt(1 - zeta**2)
    y = 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t))
    s = step_response(t, y, Step(time=0.0, before=0.0, after=1.0, end=6.0))
    assert s.overshoot == pytest.approx(100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)), rel=1e-3)
    assert s.settling_time == pytest.approx(4 / (zeta * wn), rel=0.25)  # the textbook 2 % estimate


def test_step_table_side_by_side() -> None:
    t = np.arange(0, 20, 1e-3)
    r = np.where((t % 10) < 5, 1.0, 0.0)
    y = np.interp(t, t, r)
    rows = step_table(t, r, y, y)
    assert len(rows) == 3 and rows[0]["real"] == rows[0]["twin"]
    assert [row["to"] for row in rows] == [0.0, 1.0, 0.0]
