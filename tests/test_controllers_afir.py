"""AFIR / leaky NLMS: against padasip, closed forms, and an independent transcription of the law."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import padasip as pa
import pytest

from controllers import AFIRConfig, AFIRController, fir_output
from controllers.afir import fir_kernel, nlms_kernel
from controllers.conditioning import NAN_COMMAND

DT = 1e-3


def regressors(signal: np.ndarray, n: int) -> np.ndarray:
    """Rows x(k) = [s(k), s(k-1), ..., s(k-n+1)], zeros before the start: shape (K, n)."""
    padded = np.concatenate([np.zeros(n - 1), signal])
    return np.stack([padded[k : k + n][::-1] for k in range(len(signal))])


def nlms_update(theta, x, error, *, step_size, leakage=1.0, eps=1e-9) -> np.ndarray:
    """One leaky-NLMS step by the controller's own kernels, pure: new weights shaped like theta.

    theta and x: (N,) or (B, N); error: a scalar or (B,). For system identification, error = d - θᵀx.
    """
    e = np.asarray(error, dtype=np.float64)
    th = np.array(theta, dtype=np.float64, ndmin=2)
    for t, xb, eb in zip(th, np.array(x, dtype=np.float64, ndmin=2), e.reshape(-1)):
        nlms_kernel(t, xb, float(eb), fir_kernel(t, xb)[1], step_size, leakage, eps)
    return th.reshape(np.shape(theta))


@pytest.fixture(scope="module")
def fir_data():
    rng = np.random.default_rng(42)
    truth = rng.standard_normal(10)
    s = rng.standard_normal(3000)
    x = regressors(s, 10)
    d = x @ truth
    return truth, x, d


def test_nlms_identifies_a_known_fir_system(fir_data):
    truth, x, d = fir_data
    theta = np.zeros(10)
    for xk, dk in zip(x, d):
        theta = nlms_update(theta, xk, dk - fir_output(theta, xk), step_size=0.5)
    np.testing.assert_allclose(theta, truth, rtol=0, atol=1e-3)


def test_nlms_matches_padasip_filter_nlms_step_by_step(fir_data):
    _, x, d = fir_data
    w0 = np.random.default_rng(7).standard_normal(10)
    filt = pa.filters.FilterNLMS(10, mu=0.5, eps=1e-6, w=w0.copy())
    theta = w0.copy()
    for xk, dk in zip(x[:1000], d[:1000]):
        y_ours = fir_output(theta, xk)
        assert y_ours == pytest.approx(filt.predict(xk), abs=1e-12)
        theta = nlms_update(theta, xk, dk - y_ours, step_size=0.5, leakage=1.0, eps=1e-6)
        filt.adapt(dk, xk)
        np.testing.assert_allclose(theta, filt.w, rtol=0, atol=1e-12)


def test_nlms_update_is_pure_and_holds_on_zero_error():
    theta = np.arange(4.0)
    x = np.ones(4)
    out = nlms_update(theta, x, 0.0, step_size=0.1, leakage=0.5)
    assert np.array_equal(out, theta) and out is not theta
    nlms_update(theta, x, 1.0, step_size=0.1, leakage=0.5)
    assert np.array_equal(theta, np.arange(4.0))


def test_nlms_update_batch_rows_equal_single_rows():
    rng = np.random.default_rng(3)
    theta, x = rng.standard_normal((2, 5, 6))
    e = rng.standard_normal(5)
    e[2] = 0.0
    rows = np.stack(
        [nlms_update(t, xx, ee, step_size=0.3, leakage=0.9) for t, xx, ee in zip(theta, x, e)]
    )
    assert np.array_equal(nlms_update(theta, x, e, step_size=0.3, leakage=0.9), rows)


def test_fir_output_rejects_mismatched_shapes():
    with pytest.raises(ValueError, match=r"same shape.*\(3,\) and \(4,\)"):
        fir_output(np.zeros(3), np.zeros(4))


def test_weights_stay_put_exactly_once_error_is_zero():
    ctl = AFIRController(AFIRConfig(), DT)
    rng = np.random.default_rng(0)
    for r, y in rng.uniform(-4, 4, (200, 2)):
        ctl.step(float(r), float(y))
    held = ctl.weights
    for y in rng.uniform(-4, 4, 500):  # e = y - y == 0 exactly, the history x still nonzero
        ctl.step(float(y), float(y))
        assert np.array_equal(ctl.weights, held)  # no leakage either (thesis eq. 5.1)
        assert np.array_equal(ctl.state["weights"], held)


def test_constant_error_drives_each_weight_geometrically_to_the_leakage_fixed_point():
    cfg = AFIRConfig(taps=10, step_size=0.001, leakage=0.99995, init="zeros", eps=1e-9)
    ctl = AFIRController(cfg, DT)
    n, alpha, gamma, eps, e = cfg.taps, cfg.step_size, cfg.leakage, cfg.eps, 1.0
    for _ in range(n - 1):  # fill the history: from now on x(k) = [e] * N
        ctl.step(e, 0.0)
    start = ctl.weights
    # theta_j(k+1) = gamma theta_j(k) + c, c = alpha e² / (eps + N e²)
    fixed = alpha * e * e / (eps + n * e * e) / (1.0 - gamma)
    assert fixed == pytest.approx(alpha / (n * (1.0 - gamma)), rel=1e-8)  # = 2.0 for the thesis
    done = 0
    for m in (1, 10, 1000, 30000):
        for _ in range(m - done):
            ctl.step(e, 0.0)
        done = m
        expected = fixed + gamma**m * (start - fixed)
        np.testing.assert_allclose(ctl.weights, expected, rtol=0, atol=1e-9)
    # the limit itself, fast with a strong leakage: gamma = 0.9 reaches it to rounding
    theta = np.random.default_rng(1).standard_normal(n)
    for _ in range(600):
        theta = nlms_update(theta, np.full(n, e), e, step_size=alpha, leakage=0.9, eps=eps)
    np.testing.assert_allclose(theta, alpha * e * e / (eps + n * e * e) / 0.1, rtol=1e-13)


def transcribed_law(cfg: AFIRConfig, dt: float, refs, meas):
    """The AFIR law written out again, independently (numpy vectors, np.roll, @)."""
    theta = np.random.default_rng(cfg.seed).standard_normal(cfg.taps)
    x = np.zeros(cfg.taps)
    u_prev = 0.0
    us, thetas = [], []
    for r, y in zip(refs, meas):
        e = r - y
        x = np.roll(x, 1)
        x[0] = e
        thetas.append(theta.copy())
        u_raw = theta @ x
        if e != 0:
            theta = cfg.leakage * theta + cfg.step_size * e * x / (cfg.eps + x @ x)
        u = np.clip(u_raw, -cfg.u_max, cfg.u_max)
        u = np.clip(u, u_prev - cfg.slew_rate * dt, u_prev + cfg.slew_rate * dt)
        u_prev = u
        us.append(u)
    return np.array(us), np.array(thetas)


def test_command_equals_an_independent_transcription_of_the_law():
    cfg = AFIRConfig(step_size=0.05, slew_rate=2000.0, seed=5)
    rng = np.random.default_rng(11)
    refs = np.repeat(rng.uniform(-4, 4, 60), 50)  # square-ish steps
    meas = refs + rng.normal(0, 0.5, refs.size)
    meas[::7] = refs[::7]  # some exactly-zero errors
    ctl = AFIRController(cfg, DT)
    got_u, got_w = [], []
    for r, y in zip(refs, meas):
        got_u.append(ctl.step(float(r), float(y)))
        got_w.append(np.array(ctl.state["weights"]))
    want_u, want_w = transcribed_law(cfg, DT, refs, meas)
    assert np.abs(np.array(got_u)).max() > 1.0  # the law did something
    np.testing.assert_allclose(got_u, want_u, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(got_w, want_w, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("explicit_init", [False, True])
def test_batch_of_64_equals_64_single_copies_bit_for_bit(explicit_init):
    b, steps = 64, 2000
    rng = np.random.default_rng(2024)
    refs = np.repeat(rng.uniform(-5, 5, (steps // 100, b)), 100, axis=0)
    meas = rng.uniform(-5, 5, (steps, b))
    meas[rng.random((steps, b)) < 0.05] = 0.0
    refs[meas == 0.0] = 0.0  # e == 0 exactly now and then
    init = rng.standard_normal((b, 10)) if explicit_init else "randn"
    cfg = AFIRConfig(step_size=0.01, init=init, seed=3)
    fleet = AFIRController(cfg, DT, batch=b)
    if explicit_init:
        singles = [AFIRController(AFIRConfig(step_size=0.01, init=row), DT) for row in init]
    else:
        singles = [AFIRController(cfg, DT) for _ in range(b)]
    u_batch = np.empty((steps, b))
    u_single = np.empty((steps, b))
    for k in range(steps):
        u_batch[k] = fleet.step(refs[k], meas[k])
        for j, ctl in enumerate(singles):
            u_single[k, j] = ctl.step(float(refs[k, j]), float(meas[k, j]))
    assert np.array_equal(u_batch, u_single)
    weights = np.stack([ctl.state["weights"] for ctl in singles])
    assert np.array_equal(fleet.state["weights"], weights)
    assert np.array_equal(fleet.weights, np.stack([ctl.weights for ctl in singles]))
    assert np.array_equal(fleet.state["error"], [ctl.state["error"] for ctl in singles])


def test_state_reports_the_weights_that_computed_the_command():
    ctl = AFIRController(AFIRConfig(seed=9), DT)
    theta0 = np.random.default_rng(9).standard_normal(10)
    assert ctl.state["error"] == 0.0
    assert np.array_equal(ctl.state["weights"], theta0)
    ctl.step(1.5, 0.5)
    assert ctl.state["error"] == 1.0
    assert np.array_equal(ctl.state["weights"], theta0)  # before this step's update
    assert not np.array_equal(ctl.weights, theta0)  # theta(1), for the next step
    with pytest.raises(TypeError):  # a tuple: immutable
        ctl.state["weights"][0] = 1.0
    ctl.reset()
    assert np.array_equal(ctl.weights, theta0) and ctl.state["error"] == 0.0


def test_batch_state_is_read_only_and_shaped():
    ctl = AFIRController(AFIRConfig(taps=4), DT, batch=3)
    ctl.step([1.0, 2.0, 3.0], 0.0)
    assert ctl.state["weights"].shape == (3, 4) and ctl.state["error"].shape == (3,)
    for key in ("weights", "error"):
        with pytest.raises(ValueError, match="read-only"):
            ctl.state[key][0] = 1.0


def test_reset_reproduces_the_same_run():
    ctl = AFIRController(AFIRConfig(), DT)
    refs = np.random.default_rng(1).uniform(-3, 3, 300)
    first = [ctl.step(float(r), 0.0) for r in refs]
    ctl.reset()
    assert [ctl.step(float(r), 0.0) for r in refs] == first


def test_scalar_inputs_accept_numpy_scalars_and_return_python_float():
    ctl = AFIRController(AFIRConfig(), DT)
    for r in (1.0, 1, np.float64(1.0), np.float32(1.0), np.array(1.0)):
        assert type(ctl.step(r, 0.0)) is float
    batch = AFIRController(AFIRConfig(), DT, batch=4)
    out = batch.step(1.0, np.zeros(4))
    assert out.shape == (4,) and out.dtype == np.float64


def test_returned_batch_command_is_a_new_array():
    ctl = AFIRController(AFIRConfig(init="zeros", step_size=0.5), DT, batch=2)
    u = ctl.step(4.0, 0.0)
    u[:] = 1e6  # must not leak into the slew limiter's memory
    again = ctl.step(4.0, 0.0)
    assert np.all(np.abs(again - 0.0) <= 2 * 0.05 + 1e-12)


@pytest.mark.parametrize(
    ("ref", "meas", "batch", "match"),
    [
        (float("nan"), 0.0, None, "reference must be finite"),
        (0.0, float("inf"), None, "measurement must be finite"),
        (np.array([0.0, np.nan]), 0.0, 2, "reference must be finite.*copy 1"),
        (0.0, np.array([0.0, -np.inf]), 2, "measurement must be finite"),
        (np.zeros(1), 0.0, None, r"expected shape \(\), got shape \(1,\)"),
        (np.zeros(3), 0.0, 4, r"reference must have shape \(4,\).*got shape \(3,\)"),
        (0.0, np.zeros((4, 1)), 4, r"measurement must have shape \(4,\).*got shape \(4, 1\)"),
    ],
)
def test_bad_inputs_to_step_raise_value_error(ref, meas, batch, match):
    ctl = AFIRController(AFIRConfig(), DT, batch=batch)
    with pytest.raises(ValueError, match=match):
        ctl.step(ref, meas)


@pytest.mark.filterwarnings("ignore:overflow encountered")
def test_overflowing_error_and_nan_raw_command_raise_alike_in_batch_and_single_copies():
    """Finite inputs whose difference overflows, and weights of ±1e308 whose θᵀx becomes
    inf - inf = NaN once both taps hold the error: one copy and a batch raise the same errors
    at the same step (the NaN one the output stage's), after the same first output."""
    for batch, zeros in ((None, 0.0), (3, np.zeros(3))):
        with pytest.raises(ValueError, match="error reference - measurement is not finite"):
            AFIRController(AFIRConfig(), DT, batch=batch).step(1e308, zeros - 1e308)
        ctl = AFIRController(AFIRConfig(taps=2, init=(1e308, -1e308), leakage=1.0), DT, batch=batch)
        assert np.array_equal(ctl.step(2.0, zeros), zeros + 0.05)  # inf saturated, slew-limited
        with pytest.raises(ValueError, match=NAN_COMMAND):
            ctl.step(2.0, zeros)


def test_without_the_jit_a_batch_gives_the_compiled_numbers(tmp_path):
    """NUMBA_DISABLE_JIT=1: the batch kernels run as plain Python and give the compiled run's bits."""
    script = """
import sys, numpy as np
from controllers import AFIRConfig, AFIRController
from hardware import SafetyStage
rng = np.random.default_rng(5)
ctl, stage = AFIRController(AFIRConfig(step_size=0.05), 1e-3, batch=4), SafetyStage()
u = [stage.filter_command(k, ctl.step(4.0, rng.normal(0, 3, 4))) for k in range(300)]
np.save(sys.argv[1], np.concatenate([np.ravel(u), ctl.weights.ravel()]))
"""
    runs = []
    for jit in ("0", "1"):
        path = tmp_path / f"jit{jit}.npy"
        env = {**os.environ, "NUMBA_DISABLE_JIT": jit}
        done = subprocess.run([sys.executable, "-c", script, str(path)], env=env, capture_output=True, text=True,
                              timeout=300)
        assert done.returncode == 0, done.stderr
        runs.append(np.load(path))
    assert np.array_equal(runs[0], runs[1]) and np.abs(runs[0][:1200]).max() > 0.5


def test_explicit_batch_init_must_match_the_batch():
    cfg = AFIRConfig(taps=3, init=np.ones((2, 3)))
    with pytest.raises(ValueError, match=r"2 rows.*batch=4"):
        AFIRController(cfg, DT, batch=4)
    with pytest.raises(ValueError, match=r"2 rows.*batch=None"):
        AFIRController(cfg, DT)
    assert AFIRController(cfg, DT, batch=2).state["weights"].shape == (2, 3)


def test_controller_weights_are_nlms_update_bit_for_bit():
    cfg = AFIRConfig(taps=6, step_size=0.2, leakage=0.999, seed=4)
    ctl = AFIRController(cfg, DT)
    rng = np.random.default_rng(8)
    errors = rng.uniform(-3, 3, 400)
    errors[::5] = 0.0
    theta = cfg.initial_weights()
    for xk, e in zip(regressors(errors, 6), errors):
        ctl.step(float(e), 0.0)
        theta = nlms_update(theta, xk, e, step_size=0.2, leakage=0.999, eps=cfg.eps)
        assert np.array_equal(ctl.weights, theta)
