"""PID: closed-form derivative filter, anti-windup, closed-loop regulation, batch equality."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers import PIDConfig, PIDController

DT = 1e-3


def test_proportional_and_feedforward_terms():
    ctl = PIDController(PIDConfig(kp=2.0, ki=0.0, kd=0.0, slew_rate=None), DT)
    assert ctl.step(1.5, 0.5, feedforward=0.25) == pytest.approx(2.25)
    assert dict(ctl.state) == pytest.approx({"error": 1.0, "p": 2.0, "i": 0.0, "d": 0.0})


def test_integral_is_the_backward_euler_sum():
    ctl = PIDController(PIDConfig(kp=0.0, ki=3.0, kd=0.0, slew_rate=None), DT)
    errors = np.random.default_rng(0).uniform(-1, 1, 500)
    for e in errors:
        ctl.step(float(e), 0.0)
    assert ctl.state["i"] == pytest.approx(3.0 * DT * errors.sum(), abs=1e-12)


def test_filtered_derivative_of_a_ramp_matches_the_closed_form():
    kd, tf, c = 0.7, 0.02, 0.003  # error ramps by c volts per step
    ctl = PIDController(
        PIDConfig(kp=0.0, ki=0.0, kd=kd, tf=tf, derivative_on="error", slew_rate=None), DT
    )
    a, b = tf / (tf + DT), kd / (tf + DT)
    for k in range(400):
        ctl.step(c * k, 0.0)
        # D(0) = 0 (no previous sample), then D(k) = a D(k-1) + b c
        assert ctl.state["d"] == pytest.approx(b * c * (1 - a**k) / (1 - a), rel=1e-12, abs=1e-15)
    assert ctl.state["d"] == pytest.approx(kd * c / DT, rel=1e-8)  # the true derivative


def test_unfiltered_derivative_is_the_backward_difference():
    cfg = PIDConfig(kp=0.0, ki=0.0, kd=0.1, tf=0.0, derivative_on="error", slew_rate=None)
    ctl = PIDController(cfg, DT)
    ctl.step(0.0, 0.0)
    assert ctl.step(0.002, 0.0) == pytest.approx(0.1 * 0.002 / DT)


def test_derivative_on_measurement_has_no_reference_kick():
    on_meas = PIDController(PIDConfig(kp=0.0, ki=0.0, kd=1.0, slew_rate=None), DT)
    on_err = PIDController(
        PIDConfig(kp=0.0, ki=0.0, kd=1.0, derivative_on="error", slew_rate=None), DT
    )
    for ctl in (on_meas, on_err):
        ctl.step(0.0, 0.0)
        ctl.step(1.0, 0.0)  # reference step, measurement still
    assert on_meas.state["d"] == 0.0
    assert on_err.state["d"] == pytest.approx(1.0 / (0.02 + DT))


def test_integrator_stops_growing_while_saturated():
    cfg = PIDConfig(kp=0.1, ki=1.0, kd=0.0, u_max=1.0, slew_rate=None)
    ctl = PIDController(cfg, DT)
    integrals = []
    for _ in range(5000):  # e = 1 V for 5 s: a naive integral would reach 5 V
        ctl.step(1.0, 0.0)
        integrals.append(ctl.state["i"])
    integrals = np.array(integrals)
    assert integrals.max() <= cfg.u_max - 0.1 + cfg.ki * DT  # stopped at the limit
    k_sat = int(np.argmax(integrals >= integrals.max()))
    assert np.all(integrals[k_sat:] == integrals.max())  # and held there
    # no windup to unwind: the output leaves saturation as soon as the error reverses
    assert ctl.step(-0.5, 0.0) < cfg.u_max
    assert ctl.state["i"] < integrals.max()


def test_integrator_is_held_while_the_slew_limit_binds():
    ctl = PIDController(PIDConfig(kp=1.0, ki=10.0, kd=0.0, slew_rate=1.0), DT)
    for _ in range(100):  # output crawls at 1 V/s; the demand 2 V is far above it
        ctl.step(2.0, 0.0)
    assert ctl.state["i"] == 0.0


def test_regulates_a_discrete_first_order_plant_with_a_disturbance():
    # y(k+1) = 0.995 y(k) + 0.01 (u(k) + w), w = -1.5 V constant load
    ctl = PIDController(PIDConfig(kp=2.0, ki=4.0, kd=0.0), DT)
    y = 0.0
    for _ in range(20000):
        u = ctl.step(3.0, y)
        y = 0.995 * y + 0.01 * (u - 1.5)
    assert y == pytest.approx(3.0, abs=1e-6)


def test_default_gains_regulate_the_thesis_arm():
    # q'' + 5 q' + 2 sin q = u (volts), measured as 10 V = pi rad; semi-implicit Euler at 1 kHz
    ctl = PIDController(PIDConfig(), DT)
    q = w = 0.0
    ys = []
    for _ in range(6000):
        y = q * 10.0 / math.pi
        ys.append(y)
        u = ctl.step(4.0, y)
        w += (u - 5.0 * w - 2.0 * math.sin(q)) * DT
        q += w * DT
    ys = np.array(ys)
    assert np.abs(ys[4000:] - 4.0).max() < 0.01  # settled after 4 s, gravity offset removed
    assert ys.max() < 4.2  # overshoot under 5 %


@pytest.mark.parametrize("derivative_on", ["measurement", "error"])
def test_batch_of_64_equals_64_single_copies_bit_for_bit(derivative_on):
    b, steps = 64, 2000
    rng = np.random.default_rng(99)
    refs = np.repeat(rng.uniform(-6, 6, (steps // 200, b)), 200, axis=0)
    meas = 0.3 * refs + rng.normal(0, 0.05, (steps, b))
    ff = rng.normal(0, 0.5, (steps, b))
    cfg = PIDConfig(kp=3.0, ki=30.0, kd=0.3, derivative_on=derivative_on)
    fleet = PIDController(cfg, DT, batch=b)
    singles = [PIDController(cfg, DT) for _ in range(b)]
    u_batch = np.stack([fleet.step(refs[k], meas[k], ff[k]) for k in range(steps)])
    u_single = np.empty((steps, b))
    for k in range(steps):
        for j, c in enumerate(singles):
            u_single[k, j] = c.step(float(refs[k, j]), float(meas[k, j]), float(ff[k, j]))
    assert np.array_equal(u_batch, u_single)
    assert (np.abs(u_batch) == cfg.u_max).any()  # saturation, and so the anti-windup, was exercised
    for key in ("error", "p", "i", "d"):
        assert np.array_equal(fleet.state[key], [c.state[key] for c in singles])


def test_bad_feedforward_is_rejected():
    with pytest.raises(ValueError, match="feedforward must be finite"):
        PIDController(PIDConfig(), DT).step(0.0, 0.0, feedforward=float("nan"))
    with pytest.raises(ValueError, match=r"feedforward must have shape \(3,\)"):
        PIDController(PIDConfig(), DT, batch=3).step(0.0, 0.0, feedforward=np.zeros(2))


def test_reset_clears_integral_and_derivative():
    ctl = PIDController(PIDConfig(), DT)
    first = [ctl.step(2.0, 0.1 * k) for k in range(50)]
    ctl.reset()
    assert dict(ctl.state) == {"error": 0.0, "p": 0.0, "i": 0.0, "d": 0.0}
    assert [ctl.step(2.0, 0.1 * k) for k in range(50)] == first
