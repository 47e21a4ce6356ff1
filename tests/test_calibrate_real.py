"""Held-out prediction on real data (../shared/data): calibrate on some recordings of a rig and
predict the others — gkeiel DC servo in rerun (its own firmware laws around the twin) and
windows modes, DFKI pendulum in windows mode. The fits are pinned (measured − a margin) so a
regression shows; the numbers are those measured on the development machine."""

from __future__ import annotations

from pathlib import Path

import pytest

from srarm_twin.fit.calibrate import CalibrationConfig, calibrate, parse_fit
from srarm_twin.fit.compare import CompareConfig, compare
from srarm_twin.core.params import load_params
from srarm_twin.fit.recording import load_recording

GKEIEL_MAP = "examples/mappings/gkeiel_dc_servo.toml"
DFKI_MAP = "examples/mappings/dfki_simple_pendulum.toml"
MARGIN = 1.0  # percentage points below the measured fit

# held-out fits (%), measured: (start preset, calibrated)
GKEIEL_HELD_OUT = {
    "dc_motor_position_control_repetitive/data.csv": {"rerun": (96.5, 96.3), "windows": (94.2, 95.0)},
    "dc_motor_position_control_pr/data.csv": {"rerun": (97.7, 97.8), "windows": (94.0, 95.0)},
    "dc_motor_position_control_pmr_triangular/data_h1.csv": {"rerun": (95.5, 96.4), "windows": (87.5, 90.0)},
    "dc_motor_position_control_pmr_triangular/data_h6.csv": {"rerun": (96.1, 96.9), "windows": (86.9, 89.2)},
}


SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"  # as conftest's shared_data


@pytest.fixture(scope="module")
def gkeiel():
    root = SHARED_DATA / "gkeiel_dc_servo"
    if not root.is_dir():
        pytest.skip(f"development recordings not found at {SHARED_DATA} (only CI and dev machines have them)")
    start = load_params("gkeiel-servo")
    train = [load_recording(root / f, GKEIEL_MAP) for f in
             ("dc_motor_position_control_pid_step/data.csv", "dc_motor_position_control_pid/data.csv")]
    train = [r.window(0.0, 10.0) for r in train]
    fit = parse_fit("amplifier.gain=0.3:5,amplifier.gain_negative=0.3:5,joint.frictionloss=0.05:5,"
                    "amplifier.delay=0:0.1", start)
    result = calibrate(train, start, fit, CalibrationConfig(mode="windows", starts=2))
    return root, start, result


@pytest.mark.slow  # the module's gkeiel calibration takes minutes
def test_gkeiel_calibration_improves_its_training_fits(gkeiel) -> None:
    _, _, result = gkeiel
    for r in result.recordings:
        assert r["fit_after"] > r["fit_before"] + 1.0, r
    # the drive is direction-asymmetric (PROVENANCE.md: faster positive slews at full duty)
    assert result.values["amplifier.gain"] < result.values["amplifier.gain_negative"] or \
        result.values["amplifier.gain"] != pytest.approx(result.values["amplifier.gain_negative"], rel=0.05)
    assert result.identifiable["amplifier.gain"] and result.identifiable["amplifier.gain_negative"]


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(GKEIEL_HELD_OUT))
def test_gkeiel_held_out_prediction(gkeiel, name) -> None:
    root, start, result = gkeiel
    rec = load_recording(root / name, GKEIEL_MAP)
    for mode, (before, after) in GKEIEL_HELD_OUT[name].items():
        got_before = compare(rec, start, CompareConfig(mode=mode)).metrics["angle"].fit
        got_after = compare(rec, result.params, CompareConfig(mode=mode)).metrics["angle"].fit
        assert got_before >= before - MARGIN, (mode, got_before)
        assert got_after >= after - MARGIN, (mode, got_after)


DFKI_HELD_OUT = {  # windows of 0.3 s (an unstable pendulum near upright diverges in longer free runs)
    "control_method_pd/system_identification/data_measured.csv": (90.5, 90.1),
    "control_method_pd/1nm_torque_limited_swingup_failure/data_measured.csv": (82.6, 83.8),
}


@pytest.mark.slow
def test_dfki_held_out_prediction(shared_data) -> None:
    root = shared_data / "dfki_simple_pendulum" / "results"
    start = load_params("dfki-pendulum")
    train = [load_recording(root / f, DFKI_MAP) for f in
             ("control_method_energy_shaping/data_measured.csv", "control_method_ilqr/data_measured.csv")]
    fit = parse_fit("link.tip_mass=0.2:1.5,joint.damping=0.001:1,joint.frictionloss=0.01:1", start)
    cfg = CalibrationConfig(mode="windows", window=0.3, loss="soft_l1", starts=2)
    result = calibrate(train, start, fit, cfg)
    assert all(r["fit_after"] >= r["fit_before"] - 0.1 for r in result.recordings)
    for name, (before, after) in DFKI_HELD_OUT.items():
        rec = load_recording(root / name, DFKI_MAP)
        m = CompareConfig(mode="windows", window=0.3)
        assert compare(rec, start, m).metrics["angle"].fit >= before - MARGIN
        assert compare(rec, result.params, m).metrics["angle"].fit >= after - MARGIN
