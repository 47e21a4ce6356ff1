"""Stability margins: against closed forms, against the closed-loop poles, against the laws themselves."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from controllers import PIDConfig, PIDController
from srarm_twin import load_params
from srarm_twin.plant.twin import Twin
from srarm_twin.validate.margins import (
    ControllerPolynomials,
    DiscretePlant,
    closed_loop_poles,
    continuous_plant,
    controller_polynomials,
    discrete_plants,
    holding_command,
    loop_margins,
    loop_responses,
)
from srarm_twin.validate.spreads import default_spreads, sample_variants

T = 1e-3


def first_order(a: float, b: float, delay: int = 0) -> DiscretePlant:
    """P(z) = b z⁻¹ / (1 − a z⁻¹) (a ZOH'd first-order lag)."""
    return DiscretePlant(np.array([0.0, b]), np.array([1.0, -a]), delay, T, 0.0, 0.0)


def discrete_plant(params, *, period: float, angle: float, loop_delay: int = 0) -> DiscretePlant:
    """One variant's plant: the batch of one."""
    return discrete_plants([params], period=period, angles=[angle], loop_delays=[loop_delay])[0]


def margins1(plant: DiscretePlant, ctl: ControllerPolynomials):
    (m,) = loop_margins([plant], [ctl])
    return m


def gain(k: float) -> ControllerPolynomials:
    return ControllerPolynomials(np.array([k]), np.array([1.0]), "gain")


@pytest.mark.parametrize("k", [0.5, 2.0, 10.0, 25.0])
def test_first_order_loop_matches_the_closed_form(k):
    a, b = 0.9, 0.05
    m = margins1(first_order(a, b), gain(k))
    # the only phase crossover is at Nyquist, z = -1: |L| = k b / (1 + a)
    assert m.gain_margin == pytest.approx(20 * math.log10((1 + a) / (k * b)), abs=1e-6)
    # the closed-loop pole is a - k b
    assert m.spectral_radius == pytest.approx(abs(a - k * b), rel=1e-12)
    assert m.stable == (abs(a - k * b) < 1) == (m.gain_margin > 0)


def test_gain_margin_is_where_the_poles_reach_the_unit_circle():
    plant = discrete_plant(load_params("thesis-square"), period=T, angle=0.5, loop_delay=2)
    ctl = ControllerPolynomials(np.full(10, 2.0), np.array([1.0]), "afir")
    m = margins1(plant, ctl)
    assert m.stable and m.gain_margin > 6
    g = 10 ** (m.gain_margin / 20)
    for factor, stable in ((0.99, True), (1.01, False)):
        scaled = ControllerPolynomials(ctl.num * g * factor, ctl.den, "scaled")
        radius = np.max(np.abs(closed_loop_poles([plant], [scaled])[0]))
        assert (radius < 1) == stable, (factor, radius)


def test_phase_margin_is_the_delay_the_loop_tolerates():
    params = load_params("thesis-sine")
    ctl = ControllerPolynomials(np.full(10, 2.0), np.array([1.0]), "afir")
    m = margins1(discrete_plant(params, period=T, angle=0.0), ctl)
    ticks = math.radians(m.phase_margin) / (m.w_gc * T)  # extra whole ticks of delay to lose it all
    assert 5 < ticks < 60
    below = margins1(discrete_plant(params, period=T, angle=0.0, loop_delay=math.floor(ticks)), ctl)
    above = margins1(discrete_plant(params, period=T, angle=0.0, loop_delay=math.ceil(ticks)), ctl)
    assert below.stable and not above.stable


@pytest.mark.parametrize(("lambda1", "lambda2", "preset"), [(5.0, 2.0, "thesis-square"), (1.7, 2.6, "thesis-sine")])
@pytest.mark.parametrize("angle", [0.0, 1.2])
def test_linearised_twin_is_the_thesis_plant(lambda1, lambda2, preset, angle):
    """q'' + λ1 q' + λ2 sin q = u, linearised: P(s) = (10/π) / (s² + λ1 s + λ2 cos q0), ZOH by scipy."""
    plant = discrete_plant(load_params(preset), period=T, angle=angle)
    a = np.array([[0.0, 1.0], [-lambda2 * math.cos(angle), -lambda1]])
    ref = signal.cont2discrete((a, np.array([[0.0], [1.0]]), np.array([[10 / math.pi, 0.0]]), np.zeros((1, 1))), T)
    num, den = signal.ss2tf(*ref[:4])
    w = np.logspace(-2, math.log10(math.pi / T) - 0.01, 200)
    q = np.exp(-1j * w * T)
    want = np.polyval(np.squeeze(num)[::-1], q) / np.polyval(den[::-1], q)
    # |ΔP| / |P| (complex): mjd_transitionFD's Euler step of 1e-5 s leaves O(λ·dt) in A
    (got,) = loop_responses([plant], [gain(1.0)], w)  # C = 1: P itself
    assert np.max(np.abs(got - want) / np.abs(want)) < 5e-3
    assert plant.hold == pytest.approx(lambda2 * math.sin(angle), rel=1e-3)  # b = 1 V⁻¹ rad/s²


def test_holding_command_holds_the_arm_still():
    params = load_params("lab-arm").with_values({"joint.frictionloss": 0.0, "sensor.noise": 0.0})
    angle = 0.9
    twin = Twin(params, control_period=T)
    twin.reset(angle=angle)
    twin.apply_command(holding_command(params, angle))
    twin.advance(1000)
    assert abs(twin.angle - angle) < 2e-3  # the 12-bit DAC rounds the command: a small drift


def test_pid_polynomials_are_the_pid_law():
    cfg = PIDConfig(kp=3.0, ki=2.0, kd=0.4, tf=0.01, derivative_on="error", u_max=1e9, slew_rate=None)
    pid = PIDController(cfg, dt=T)
    rng = np.random.default_rng(0)
    e = rng.standard_normal(400)
    u = np.array([pid.step(float(x), 0.0) for x in e])
    ctl = controller_polynomials("pid", cfg, weights=None, dt=T)
    # the law's first step takes s(-1) = s(0) (no derivative kick): the filter sees a zero-mean start
    want = signal.lfilter(ctl.num, ctl.den, e) - signal.lfilter(
        [cfg.kd / (cfg.tf + T)], [1.0, -cfg.tf / (cfg.tf + T)], np.r_[e[0], np.zeros(len(e) - 1)])
    np.testing.assert_allclose(u, want, rtol=1e-9, atol=1e-9)


def test_afir_polynomial_is_the_fir_of_the_weights():
    theta = np.arange(1.0, 11.0)
    ctl = controller_polynomials("afir", None, weights=theta, dt=T)
    e = np.random.default_rng(1).standard_normal(50)
    np.testing.assert_allclose(signal.lfilter(ctl.num, ctl.den, e), np.convolve(e, theta)[:50])
    assert controller_polynomials("my.module:Law", None, weights=None, dt=T) is None


def sweep_variants(n: int = 8):
    """n lab-arm variants as the sweep samples them (masses, friction, backlash, delays differ)."""
    return sample_variants(load_params("lab-arm"), default_spreads(), n, seed=3)


def test_stacked_zoh_is_scipys_zoh_and_ss2tf_of_each_variant():
    variants = sweep_variants()
    angles = np.linspace(-1.2, 1.2, len(variants))
    delays = [v.loop_delay for v in variants]
    plants = discrete_plants([v.params for v in variants], period=T, angles=angles, loop_delays=delays)
    for v, angle, delay, plant in zip(variants, angles, delays, plants):
        a, b, c, hold, ticks, note = continuous_plant(v.params, period=T, angle=angle, loop_delay=delay)
        ad, bd, cd, dd, _ = signal.cont2discrete((a, b, c, np.zeros((1, 1))), T, method="zoh")
        num, den = signal.ss2tf(ad, bd, cd, dd)
        np.testing.assert_allclose(plant.den, den, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(plant.num, np.squeeze(num), rtol=1e-12, atol=1e-15 * np.max(np.abs(num)))
        assert (plant.hold, plant.delay, plant.note, plant.angle) == (hold, ticks, note, angle)


def test_margins_of_a_batch_are_each_variants_own():
    """All B on one grid (stacked responses, different tap counts and delays) against one at a time."""
    variants = sweep_variants()
    rng = np.random.default_rng(4)
    weights = [rng.uniform(0.5, 3.0, 6 + j % 3) for j in range(len(variants))]  # rows of unequal length
    angles = np.linspace(0.3, -0.9, len(variants))
    delays = [j % 3 for j in range(len(variants))]
    ctls = [controller_polynomials("afir", None, weights=w, dt=T) for w in weights]
    plants = discrete_plants([v.params for v in variants], period=T, angles=angles, loop_delays=delays)
    together = loop_margins(plants, ctls)
    assert len({m.gain_margin for m in together}) == len(variants)
    grid = np.logspace(-1, math.log10(math.pi / T), 50)
    responses = loop_responses(plants, ctls, grid)
    for j, (v, plant, ctl, m) in enumerate(zip(variants, plants, ctls, together)):
        (plant_alone,) = discrete_plants([v.params], period=T, angles=[angles[j]], loop_delays=[delays[j]])
        (alone,) = loop_margins([plant_alone], [controller_polynomials("afir", None, weights=weights[j], dt=T)])
        np.testing.assert_array_equal(plant_alone.num, plant.num)
        for name in ("gain_margin", "phase_margin", "w_pc", "w_gc", "spectral_radius"):
            assert getattr(m, name) == pytest.approx(getattr(alone, name), rel=1e-12), name
        assert m.stable == alone.stable
        # the closed-loop poles: np.roots of den_c·den_p + num_c·num_p·z^-d, both products aligned at z⁰
        products = (np.convolve(ctl.den, plant.den), np.convolve(ctl.num, np.r_[np.zeros(plant.delay), plant.num]))
        char = np.zeros(max(map(len, products)))
        for c in products:
            char[:len(c)] += c
        assert m.spectral_radius == pytest.approx(np.max(np.abs(np.roots(char))), rel=1e-12)
        q = np.exp(-1j * grid * T)  # L = C·P·z^-d term by term
        want = np.polyval(ctl.num[::-1], q) * np.polyval(plant.num[::-1], q) / np.polyval(plant.den[::-1], q) * q**plant.delay
        np.testing.assert_allclose(responses[j], want, rtol=1e-12)
