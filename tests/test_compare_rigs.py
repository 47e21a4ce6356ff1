"""The gkeiel firmware laws (examples/rigs/gkeiel.py) rebuild the commands the rig logged from the
logged reference and angle, as PROVENANCE.md documents them; and they run batched."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from controllers import controller_class, make_controller
from srarm_twin.fit.recording import load_recording
from srarm_twin.rigs.gkeiel import run_controller

LAWS = str(Path(__file__).resolve().parents[1] / "examples/rigs/gkeiel.py")
gkeiel = sys.modules[controller_class(f"{LAWS}:GkeielPID").__module__]   # the file, as --controller loads it

MAP = "examples/mappings/gkeiel_dc_servo.toml"
VPR = 1 / math.pi  # the gkeiel-servo preset's potentiometer, V/rad

# rms of (rebuilt − logged) command, V at the seam (10 V = 100 % duty = 1000 firmware units)
REBUILT = {
    "dc_motor_position_control_pid/data.csv": 0.012,          # measured 0.0079
    "dc_motor_position_control_pid_step/data.csv": 0.002,     # 0.0004
    "dc_motor_position_control_repetitive/data.csv": 0.006,   # 0.0039
    "dc_motor_position_control_pr/data.csv": 0.1,             # 0.065: a ξ = 0 resonator drifts with float32 rounding
    "dc_motor_position_control_pmr_triangular/data_h1.csv": 0.12,  # 0.088
    "dc_motor_position_control_pmr_triangular/data_h6.csv": 0.09,  # 0.061
}


@pytest.mark.parametrize("name", sorted(REBUILT))
def test_firmware_law_rebuilds_the_logged_command(shared_data, name) -> None:
    rec = load_recording(shared_data / "gkeiel_dc_servo" / name, MAP)
    law, config = run_controller(rec.meta["source"])
    ctl = make_controller(law, config, dt=rec.period)
    u = np.array([ctl.step(r * VPR, y * VPR) for r, y in zip(rec.reference, rec.angle)])
    assert np.sqrt(np.mean((u - rec.command) ** 2)) < REBUILT[name]


def test_relay_law_on_the_rows_outside_the_band(shared_data) -> None:
    rec = load_recording(shared_data / "gkeiel_dc_servo" / "dc_motor_relay_method" / "data.csv",
                         "examples/mappings/gkeiel_dc_servo_relay.toml")
    law, config = run_controller(rec.meta["source"])
    ctl = make_controller(law, config, dt=0.002)
    u = np.array([ctl.step(r * VPR, y * VPR) for r, y in zip(rec.reference, rec.angle)])
    e = np.degrees(rec.reference - rec.angle)
    outside = np.abs(e) > 4
    assert outside.sum() == 881 and np.array_equal(u[outside], rec.command[outside])  # PROVENANCE.md: all 881


def test_batch_equals_single_copies() -> None:
    rng = np.random.default_rng(0)
    r, y = rng.uniform(-0.5, 0.5, (2, 300))
    for law, config in ((f"{LAWS}:GkeielPID", None), (f"{LAWS}:GkeielResonant", None),
                        (f"{LAWS}:GkeielRepetitive", {"period": 5, "every": 3, "phase": 1}),
                        (f"{LAWS}:GkeielRelay", None)):
        one = make_controller(law, config, dt=0.002)
        many = make_controller(law, config, dt=0.002, batch=3)
        a = np.array([one.step(ri, yi) for ri, yi in zip(r, y)])
        b = np.array([many.step(ri, yi) for ri, yi in zip(r, y)])
        assert np.array_equal(b, np.repeat(a[:, None], 3, axis=1)), law


def test_pid_law_against_its_closed_form() -> None:
    ctl = gkeiel.GkeielPID({"kp": 2.0, "ki": 10.0, "kd": 0.5, "p": 4.0, "command_per_unit": 1.0, "u_limit": 1e9}, 0.01)
    e = np.ones(50) / 180.0  # a unit step of 1 degree, in volts of a 180 deg/V seam
    u = np.array([ctl.step(x, 0.0) for x in e])
    k = np.arange(50)
    # Tustin: integral ki·T·(k + ½); derivative kick 2p·kd/(2 + pT) decaying by (2 − pT)/(2 + pT) per step
    a = (2 - 0.04) / (2 + 0.04)
    expected = 2.0 + 10.0 * 0.01 * (k + 0.5) + 2 * 4.0 * 0.5 / (2 + 0.04) * a**k
    np.testing.assert_allclose(u, expected, rtol=1e-12)


def test_resonator_coefficients_have_their_poles_at_the_resonance() -> None:
    w, dt = 2 * math.pi * 0.2, 0.002
    b0, b2, a1, a2 = gkeiel.resonant_coefficients(50.0, w, 0.0, dt, prewarp=True)
    poles = np.roots([1.0, a1, a2])
    assert np.allclose(np.abs(poles), 1.0) and np.allclose(np.abs(np.angle(poles)), w * dt)


def test_unknown_recording_suggests_a_law() -> None:
    with pytest.raises(LookupError, match="did you mean 'dc_motor_position_control_pid'"):
        run_controller("dc_motor_position_control_pdi")


def test_the_old_module_name_loads_the_same_law_from_the_example_file() -> None:
    """Logs made before the laws moved name "srarm_twin.rigs.gkeiel:GkeielPID": it is the file's class."""
    assert controller_class("srarm_twin.rigs.gkeiel:GkeielPID") is gkeiel.GkeielPID
    assert run_controller("dc_motor_position_control_pr")[0] == f"{LAWS}:GkeielResonant"
