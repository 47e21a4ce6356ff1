"""Bad input to compare and calibrate: one clear line each, exit status 2."""

from __future__ import annotations

import numpy as np
import pytest

from srarm_twin.fit.calibrate import CalibrationError, parse_fit
from srarm_twin.cli import main
from srarm_twin.fit.compare import CompareConfig, CompareError, compare, time_span
from srarm_twin.core.params import load_params
from srarm_twin.fit.recording import Recording


@pytest.fixture
def csv_rec(tmp_path):
    t = np.arange(400) * 0.005
    u = np.where(t < 1, 2.0, -2.0)
    path = tmp_path / "rig.csv"
    rows = "\n".join(f"{a:.3f},{b:.3f},{c:.5f},{d:.5f}" for a, b, c, d in zip(t, u, 0.1 * np.sin(t), 0.2 * (t > 1)))
    path.write_text("t,u,q,ref\n" + rows + "\n")
    mapping = tmp_path / "rig.toml"
    mapping.write_text('time = "t"\ncommand = "u"\nangle = "q"\nreference = "ref"\n')
    bad = tmp_path / "bad.toml"
    bad.write_text('time = "t"\ncommand = "volts"\nangle = "q"\n')
    return path, mapping, bad


def _err(capsys, argv):
    assert main(argv) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


def test_compare_missing_command_column(csv_rec, tmp_path, capsys) -> None:
    path, _, bad = csv_rec
    line = _err(capsys, ["compare", str(path), "--mapping", str(bad), "--preset", "lab-arm", "--out", str(tmp_path / "o")])
    assert "no command column 'volts'" in line and "'u'" in line


def test_compare_needs_a_mapping_and_parameters(csv_rec, tmp_path, capsys) -> None:
    path, mapping, _ = csv_rec
    assert "column mapping" in _err(capsys, ["compare", str(path), "--preset", "lab-arm", "--out", str(tmp_path / "out")])
    assert "--preset P or --params FILE" in _err(capsys, ["compare", str(path), "--mapping", str(mapping),
                                                          "--mode", "replay", "--out", str(tmp_path / "out")])


def test_compare_time_span_without_overlap(csv_rec, tmp_path, capsys) -> None:
    path, mapping, _ = csv_rec
    line = _err(capsys, ["compare", str(path), "--mapping", str(mapping), "--preset", "lab-arm", "--mode", "replay",
                         "--from", "5", "--to", "9", "--out", str(tmp_path / "out")])
    assert "does not overlap" in line and "0..1.995 s" in line


def test_rerun_needs_a_controller_and_a_reference(csv_rec, tmp_path, capsys) -> None:
    path, mapping, _ = csv_rec
    line = _err(capsys, ["compare", str(path), "--mapping", str(mapping), "--preset", "lab-arm", "--out", str(tmp_path / "out")])
    assert "rerun needs the controller" in line and "--controller" in line
    rec = Recording("r", np.arange(10) * 0.01, np.zeros(10), np.zeros(10))
    with pytest.raises(CompareError, match="rerun needs the recorded reference"):
        compare(rec, load_params("lab-arm"), CompareConfig(mode="rerun", controller="pid"))


def test_recordings_that_do_not_overlap_in_time() -> None:
    rec = Recording("r", np.arange(10) * 0.01, np.zeros(10), np.zeros(10))
    with pytest.raises(CompareError, match="does not overlap"):
        time_span(rec, 1.0, 2.0)
    with pytest.raises(CompareError, match="holds 1 sample"):
        time_span(rec, 0.0, 0.0001)


def test_bad_compare_config() -> None:
    with pytest.raises(CompareError, match="did you mean 'replay'"):
        CompareConfig(mode="replai")
    with pytest.raises(CompareError, match="window must be > 0"):
        CompareConfig(window=0.0)


@pytest.mark.parametrize("fit, message", [
    ("link.mas", "unknown parameter 'link.mas' to fit; did you mean 'link.mass'?"),
    ("amplifier.gian=0.5:2", "did you mean 'amplifier.gain'?"),
    ("amplifier.gain=2:4", "bounds 2:4 for amplifier.gain exclude its start value 1.2"),
    ("amplifier.gain=4:2", "low < high"),
    ("amplifier.gain=a:b", "must look like lo:hi"),
    ("amplifier.offset", "amplifier.offset starts at 0: give its bounds"),
    ("amplifier.mode", "not a number the fit can vary"),
    ("motor.lugre.coulomb", "motor.lugre is not set"),
    ("amplifier.gain,amplifier.gain", "named twice"),
])
def test_bad_fit_names_and_bounds(fit, message) -> None:
    with pytest.raises(CalibrationError) as info:
        parse_fit(fit, load_params("lab-arm"))
    assert message in str(info.value)


def test_calibrate_cli_errors(csv_rec, tmp_path, capsys) -> None:
    path, mapping, bad = csv_rec
    base = ["calibrate", str(path), "--mapping", str(mapping), "--preset", "lab-arm", "--out", str(tmp_path / "c.toml")]
    assert "did you mean 'link.mass'" in _err(capsys, [*base, "--fit", "link.mas"])
    assert "exclude its start value" in _err(capsys, [*base, "--fit", "amplifier.gain=2:4"])
    assert "does not overlap" in _err(capsys, [*base, "--fit", "amplifier.gain", "--from", "7", "--to", "8"])
    assert "no command column" in _err(capsys, ["calibrate", str(path), "--mapping", str(bad), "--preset", "lab-arm",
                                                "--fit", "amplifier.gain", "--out", str(tmp_path / "c.toml")])
    assert "--fit NAME" in _err(capsys, base)
