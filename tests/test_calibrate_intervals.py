"""Calibration intervals with correlated residuals: the Newey–West covariance against the
closed-form long-run variance of an AR(1) sequence."""

from __future__ import annotations

import numpy as np
import pytest

from srarm_twin.fit.calibrate import _hac_covariance


def ar1(rho: float, m: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    e = rng.standard_normal(m)
    r = np.empty(m)
    r[0] = e[0] / np.sqrt(1 - rho**2)
    for t in range(1, m):
        r[t] = rho * r[t - 1] + e[t]
    return r


@pytest.mark.parametrize("rho", [0.0, 0.5, 0.9])
def test_the_mean_of_an_ar1_sequence_has_its_long_run_variance(rho):
    """J = ones: cov(Jᵀr) = var(Σ r) ≈ m σ²(1 + ρ)/(1 − ρ), σ² = 1/(1 − ρ²) the process variance."""
    m = 200_000
    r = ar1(rho, m)
    got = _hac_covariance(np.ones((m, 1)), r)[0, 0] / m
    want = (1 / (1 - rho**2)) * (1 + rho) / (1 - rho)
    assert got == pytest.approx(want, rel=0.12)


def test_white_residuals_give_about_the_ordinary_estimate():
    rng = np.random.default_rng(1)
    m = 50_000
    J = rng.standard_normal((m, 3))
    r = rng.standard_normal(m)
    ordinary = (J * r[:, None] ** 2).T @ J
    got = _hac_covariance(J, r)
    assert np.diag(got) == pytest.approx(np.diag(ordinary), rel=0.05)
    assert np.abs(got - ordinary).max() < 0.03 * m   # off the diagonal both are noise of order √m·L
