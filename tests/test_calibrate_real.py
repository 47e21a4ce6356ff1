"""Held-out prediction on real data (../shared/data): calibrate on some recordings of a rig and
predict the others — gkeiel DC servo in rerun (its own firmware laws around the twin) and
windows modes, DFKI pendulum in windows mode. The fits are pinned (measured − a margin) so a
regression shows; the numbers are those measured on the development machine.

Each rig's fit is its campaign in examples/campaigns/ (the training recordings, the fit and the
options written once, the held-out runs in it): calibrated with calibrate_campaign, the held-out
runs predicted with compare_campaign, the start's predictions with compare itself."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from srarm_twin.fit.campaign import calibrate_campaign, compare_campaign, load_campaign
from srarm_twin.fit.compare import CompareConfig, compare
from srarm_twin.core.params import load_params
from srarm_twin.fit.recording import load_recording

CAMPAIGNS = Path(__file__).resolve().parents[1] / "examples" / "campaigns"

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


def _campaign(name: str, root: Path, fit: str, train: list[str], options: dict) -> tuple:
    """The rig's campaign (checked to be the fit this module describes), its calibration, and the
    held-out entries' comparisons under the calibrated parameters, by (path under root, mode)."""
    camp = load_campaign(CAMPAIGNS / name)
    assert camp.fit == [fit], camp.fit
    assert [e.path.resolve().relative_to(root.resolve()).as_posix() for e in camp.fitted] == train
    assert {k: camp.options[k] for k in options} == options, camp.options
    result = calibrate_campaign(camp)
    after = {(e.path.resolve().relative_to(root.resolve()).as_posix(), e.setup.compare.mode): cmp
             for e, cmp in compare_campaign(dataclasses.replace(camp, entries=camp.held_out), result.params)}
    return camp, result, after


@pytest.fixture(scope="module")
def gkeiel():
    root = SHARED_DATA / "gkeiel_dc_servo"
    if not root.is_dir():
        pytest.skip(f"development recordings not found at {SHARED_DATA} (only CI and dev machines have them)")
    start = load_params("gkeiel-servo")
    train = ["dc_motor_position_control_pid_step/data.csv", "dc_motor_position_control_pid/data.csv"]
    camp, result, after = _campaign("gkeiel.campaign.toml", root, "amplifier.gain=0.3:5,amplifier.gain_negative=0.3:5,"
                                    "joint.frictionloss=0.05:5,amplifier.delay=0:0.1", train, {"starts": 2})
    assert all(e.setup.compare.mode == "windows" and e.span == (0.0, 10.0) for e in camp.fitted)
    assert set(after) == {(name, mode) for name, modes in GKEIEL_HELD_OUT.items() for mode in modes}
    return root, start, result, after


@pytest.mark.slow  # the module's gkeiel calibration takes minutes
def test_gkeiel_calibration_improves_its_training_fits(gkeiel) -> None:
    _, _, result, _ = gkeiel
    trained = [r for r in result.recordings if not r.held_out]
    assert len(trained) == 2
    for r in trained:
        assert r["fit_after"] > r["fit_before"] + 1.0, r
    # the drive is direction-asymmetric (PROVENANCE.md: faster positive slews at full duty)
    assert result.values["amplifier.gain"] < result.values["amplifier.gain_negative"] or \
        result.values["amplifier.gain"] != pytest.approx(result.values["amplifier.gain_negative"], rel=0.05)
    assert result.identifiable["amplifier.gain"] and result.identifiable["amplifier.gain_negative"]


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(GKEIEL_HELD_OUT))
def test_gkeiel_held_out_prediction(gkeiel, name) -> None:
    root, start, result, after = gkeiel
    rec = load_recording(root / name, GKEIEL_MAP)
    for mode, (before, pinned_after) in GKEIEL_HELD_OUT[name].items():
        cmp = after[name, mode]
        got_before = compare(rec, start, CompareConfig(mode=mode)).metrics["angle"].fit
        got_after = cmp.metrics["angle"].fit
        assert got_before >= before - MARGIN, (mode, got_before)
        assert got_after >= pinned_after - MARGIN, (mode, got_after)


DFKI_HELD_OUT = {  # windows of 0.3 s (an unstable pendulum near upright diverges in longer free runs)
    "control_method_pd/system_identification/data_measured.csv": (90.5, 90.1),
    "control_method_pd/1nm_torque_limited_swingup_failure/data_measured.csv": (82.6, 83.8),
}


@pytest.mark.slow
def test_dfki_held_out_prediction(shared_data) -> None:
    root = shared_data / "dfki_simple_pendulum" / "results"
    start = load_params("dfki-pendulum")
    train = ["control_method_energy_shaping/data_measured.csv", "control_method_ilqr/data_measured.csv"]
    camp, result, after = _campaign("dfki.campaign.toml", root, "link.tip_mass=0.2:1.5,joint.damping=0.001:1,"
                                    "joint.frictionloss=0.01:1", train, {"loss": "soft_l1", "starts": 2})
    assert all((e.setup.compare.mode, e.setup.compare.window) == ("windows", 0.3) for e in camp.entries)
    assert all(r.fit_after >= r.fit_before - 0.1 for r in result.recordings if not r.held_out)
    assert set(after) == {(name, "windows") for name in DFKI_HELD_OUT}
    for name, (before, pinned_after) in DFKI_HELD_OUT.items():
        rec = load_recording(root / name, DFKI_MAP)
        got_before = compare(rec, start, CompareConfig(mode="windows", window=0.3)).metrics["angle"].fit
        cmp = after[name, "windows"]
        assert got_before >= before - MARGIN
        assert cmp.metrics["angle"].fit >= pinned_after - MARGIN
