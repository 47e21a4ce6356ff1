"""The compiled twin is the thesis's physics: checked against scipy, closed forms and MuJoCo itself."""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest
from scipy.integrate import ode

from srarm_twin.plant.chain import SignalChain
from srarm_twin.plant.model import compile_model, linearize, plant_coefficients
from srarm_twin.core.params import TwinParams, load_params, preset_names
from srarm_twin.plant.twin import Twin, TwinError


def chirp_volts(t: np.ndarray) -> np.ndarray:
    """A 10 s, 0.05 -> 2 Hz linear chirp of 3 V amplitude, the open-loop excitation."""
    f0, f1, duration = 0.05, 2.0, 10.0
    return 3.0 * np.sin(2 * np.pi * (f0 * t + 0.5 * (f1 - f0) / duration * t**2))


def lambdas(c) -> tuple[float, float, float]:
    """(λ1, λ2, b) of q'' + λ1 q' + λ2 sin q = b u from `PlantCoefficients` c."""
    return c.damping / c.inertia, c.gravity / c.inertia, c.torque_per_volt / c.inertia


def thesis_plant(lambda1: float, lambda2: float, b: float = 1.0, *, gear_ratio: float = 100.0,
                 base: TwinParams | None = None) -> TwinParams:
    """Physical parameters whose model is exactly q'' + λ1 q' + λ2 sin q = b u.

    Keeps base's link (default: a 30 cm, 0.2 kg bar), an ideal voltage amplifier of gain
    1 V/V, no friction beyond back-EMF, and solves for the rotor inertia, motor constant and
    resistance: J = M g l_c / λ2, J_m = (J − J_link)/r², K = λ1/(b r), R = λ1/(b² J).
    """
    base = base or TwinParams()
    link = base.link
    for name, v in (("lambda1", lambda1), ("lambda2", lambda2), ("b", b), ("gear_ratio", gear_ratio)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
    inertia = link.gravity_moment * base.sim.gravity / lambda2
    rotor = (inertia - link.inertia_hinge) / gear_ratio**2
    if rotor <= 0:
        raise ValueError(
            f"lambda2 = {lambda2} needs J = {inertia:.4g} kg·m², below the link's own "
            f"{link.inertia_hinge:.4g} kg·m²; use a heavier link or a smaller lambda2"
        )
    k = lambda1 / (b * gear_ratio)
    resistance = lambda1 / (b**2 * inertia)
    return dataclasses.replace(
        base,
        joint=dataclasses.replace(base.joint, damping=0.0, frictionloss=0.0),
        gear=dataclasses.replace(base.gear, ratio=gear_ratio, backlash=0.0),
        motor=dataclasses.replace(base.motor, resistance=resistance, kt=k, ke=k, inductance=0.0,
                                  rotor_inertia=rotor, viscous=0.0, current_limit=None, torque_limit=None,
                                  lugre=None),
        amplifier=dataclasses.replace(base.amplifier, mode="voltage", gain=1.0, offset=0.0, rail=None,
                                      current_limit=None, delay=0.0),
    )


@pytest.mark.parametrize("preset,lam1,lam2", [("thesis-square", 5.0, 2.0), ("thesis-sine", 1.7, 2.6)])
def test_thesis_preset_matches_scipy_ode_under_chirp(preset, lam1, lam2):
    params = load_params(preset)
    twin = Twin(params, control_period=1e-3)
    period, n = 1e-3, 10_000
    u = chirp_volts(np.arange(n) * period)
    q_twin = np.empty(n + 1)
    q_twin[0] = twin.angle
    for k in range(n):
        twin.apply_command(float(u[k]))
        twin.advance()
        q_twin[k + 1] = twin.angle

    # independent: q'' = -lam1 q' - lam2 sin q + b u, u zero-order held, integrated per interval
    # (scipy's Fortran DOP853 through the `ode` interface, set up once: a solve_ivp per interval
    # spends most of its time setting up each of the 10 000; both agree to 1e-15 rad here)
    ref = ode(lambda _t, x, uk: [x[1], -lam1 * x[1] - lam2 * math.sin(x[0]) + uk])
    ref.set_integrator("dop853", rtol=1e-10, atol=1e-12, nsteps=10_000)
    q_ref = np.empty(n + 1)
    q_ref[0], state = 0.0, np.zeros(2)
    for k in range(n):
        ref.set_initial_value(state, k * period).set_f_params(float(u[k]))
        state = ref.integrate((k + 1) * period)
        assert ref.successful(), f"scipy's DOP853 failed on interval {k}"
        q_ref[k + 1] = state[0]
    err = np.max(np.abs(q_twin - q_ref))
    print(f"{preset}: max |dq| = {err:.3g} rad")
    assert err <= 1e-3
    assert np.ptp(q_ref) > 0.5  # the chirp really moved the arm


@pytest.mark.parametrize("preset,lam1,lam2", [("thesis-square", 5.0, 2.0), ("thesis-sine", 1.7, 2.6)])
def test_thesis_presets_are_the_derivation(preset, lam1, lam2):
    params = load_params(preset)
    derived = thesis_plant(lam1, lam2, 1.0)
    for name in ("link", "joint", "gear", "motor", "amplifier", "sensor", "daq", "sim"):
        assert getattr(params, name) == getattr(derived, name), name
    c = plant_coefficients(params)
    assert lambdas(c) == pytest.approx((lam1, lam2, 1.0), rel=1e-12)


@pytest.mark.parametrize("preset", preset_names())
def test_closed_form_coefficients_agree_with_mujoco_linearisation(preset):
    # friction and hard stops are not part of eq. 3.2: linearise the smooth plant
    params = load_params(preset).with_values({"joint.frictionloss": 0.0, "joint.range": None})
    c = plant_coefficients(params)
    a, b = linearize(compile_model(params))
    gain = SignalChain(params).ctrl_gain  # MuJoCo's control per DAQ volt: the amplifier (and K·i in current mode)
    lam1, lam2, b_u = lambdas(c)
    assert -a[1, 1] == pytest.approx(lam1, rel=0.01)
    assert -a[1, 0] == pytest.approx(lam2, rel=0.01)
    assert b[1, 0] * gain == pytest.approx(b_u, rel=0.01)


def test_lab_arm_no_load_speed_is_the_thesis_value():
    params = load_params("lab-arm").with_values({"sim.gravity": 0.0, "joint.range": None})
    twin = Twin(params)
    twin.apply_command(10.0)  # full DAQ output: the amplifier's 12 V rail
    for _ in range(1500):
        twin.advance()
    # independent: the DC motor's steady state, V = R i + K w_m and r K i = F + B w (link side)
    r, m, j = params.gear.ratio, params.motor, params.joint
    volts = params.amplifier.gain * 10.0
    rk = r * m.k
    speed = (volts / rk - m.resistance * j.frictionloss / rk**2) / (1 + m.resistance * j.damping / rk**2)
    assert twin.velocity == pytest.approx(speed, rel=1e-3)
    assert twin.truth()["current"] == pytest.approx((j.frictionloss + j.damping * speed) / rk, rel=1e-3)
    # and that is the thesis's "maximum speed of 3200 revolutions per minute" at the motor
    assert twin.velocity * r * 60 / (2 * math.pi) == pytest.approx(3200, rel=0.03)


@pytest.mark.parametrize("preset", preset_names())
def test_every_preset_runs_random_commands_without_warnings(preset):
    params = load_params(preset)
    twin = Twin(params)
    rng = np.random.default_rng(0)
    for _ in range(1000):
        twin.apply_command(float(rng.uniform(-10, 10)))
        twin.advance()
        assert np.isfinite(twin.measure())
    warnings = twin.data.warning
    assert all(w.number == 0 for w in warnings), [(mujoco.mjtWarning(i).name, w.number) for i, w in enumerate(warnings) if w.number]


def test_gravity_sign_and_rest_angle():
    # q'' + l1 q' + l2 sin q = b u: a constant 1 V holds the thesis-square arm at asin(b/l2)
    twin = Twin(load_params("thesis-square"))
    twin.apply_command(1.0)
    for _ in range(30000):
        twin.advance()
    assert twin.angle == pytest.approx(math.asin(0.5), abs=1e-4)


def test_control_period_must_be_whole_timesteps():
    with pytest.raises(TwinError, match=r"control period \(0.0015 s\) must be a whole number.*0.001 s"):
        Twin(load_params("thesis-square"), control_period=1.5e-3)


def test_backlash_adds_play_between_gear_and_link():
    params = load_params("lab-arm").with_values({"gear.backlash": 0.05, "sim.gravity": 0.0})
    model = compile_model(params)
    assert model.nv == 2 and model.joint("backlash").range[1] == pytest.approx(0.025)
    twin = Twin(params, model=model)
    twin.apply_command(0.5)
    for _ in range(300):
        twin.advance()
    # the link's sensor angle is the sum of gear output and play
    gear, play = twin.data.qpos[model.joint("hinge").qposadr[0]], twin.data.qpos[model.joint("backlash").qposadr[0]]
    assert twin.angle == pytest.approx(gear + play)
    assert twin.measure() == pytest.approx(twin.angle * 10 / math.pi, abs=0.02)


def test_current_mode_amplifier_commands_torque():
    params = load_params("lab-arm").with_values(
        {"amplifier.mode": "current", "amplifier.gain": 0.05, "amplifier.rail": 24.0, "joint.frictionloss": 0.0,
         "daq.dac_bits": 0})
    twin = Twin(params)
    twin.apply_command(2.0)  # 0.1 A (6.1 V across the winding, inside the 24 V rail)
    twin.advance()
    truth = twin.truth()
    assert truth["current"] == pytest.approx(0.1, rel=1e-6)
    assert truth["torque"] == pytest.approx(params.gear.ratio * params.motor.k * 0.1, rel=1e-6)


@pytest.mark.parametrize("field,value,expected_current", [("motor.current_limit", 0.1, 0.1),
                                                          ("motor.torque_limit", 0.03581 * 0.05, 0.05)])
def test_motor_saturation_caps_current(field, value, expected_current):
    # at stall, 10 V on lab-arm would drive 12 V / 60.88 Ohm = 0.197 A without a limit
    params = load_params("lab-arm").with_values({field: value, "joint.range": None})
    twin = Twin(params)
    twin.apply_command(10.0)
    twin.advance()
    twin.data.qvel[:] = 0.0
    truth = twin.truth()
    assert truth["current"] == pytest.approx(expected_current, rel=1e-9)
    assert twin.data.actuator_force[0] == pytest.approx(params.motor.k * expected_current, rel=1e-9)


def model_arrays(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    return {k: getattr(model, k) for k in dir(model) if isinstance(getattr(model, k, None), np.ndarray)}


@pytest.mark.parametrize("scene", [False, True])
def test_template_is_parsed_once_and_compiles_as_a_fresh_parse(monkeypatch, scene):
    """compile_model edits a copy of the template parsed once; each model is the one a fresh
    parse of the MJCF gives (the template cleared before each), array for array."""
    from srarm_twin.plant import model as model_module

    presets = [load_params("lab-arm"), load_params("thesis-square")]  # with and without backlash
    fresh = []
    for params in presets:
        model_module._template.cache_clear()
        fresh.append(compile_model(params, scene=scene))
    parsed = []
    monkeypatch.setattr(mujoco.MjSpec, "from_file", lambda *a, f=mujoco.MjSpec.from_file: parsed.append(a) or f(*a))
    model_module._template.cache_clear()
    for params, want in zip(presets * 2, fresh * 2):
        got = model_arrays(compile_model(params, scene=scene))
        assert got.keys() == model_arrays(want).keys()
        for name, value in model_arrays(want).items():
            np.testing.assert_array_equal(got[name], value, err_msg=name)
    assert len(parsed) == 1


def test_linearize_puts_the_models_own_integrator_and_timestep_back():
    model = compile_model(load_params("thesis-square"))
    before = (model.opt.integrator, model.opt.timestep)
    assert before != (mujoco.mjtIntegrator.mjINT_EULER, 1e-5)
    a, b = linearize(model, qpos=0.4, ctrl=0.1)
    assert (model.opt.integrator, model.opt.timestep) == before
    again = linearize(model, qpos=0.4, ctrl=0.1)
    np.testing.assert_array_equal(a, again[0])
    np.testing.assert_array_equal(b, again[1])
