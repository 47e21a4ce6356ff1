"""Parameters: one typed tree, loaded from TOML, validated with one clear line per mistake."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from srarm_twin.cli import main
from srarm_twin.core.params import ParameterError, TwinParams, load_params, preset_names

ROOT = Path(__file__).resolve().parents[1]


def test_presets_round_trip_through_toml():
    for name in preset_names():
        params = load_params(name)
        assert TwinParams.from_toml(params.to_toml()) == params


@pytest.mark.parametrize(
    "change,match",
    [
        ({"link.mass": -1.0}, r"link.mass must be a finite number > 0 kg, got -1.0"),
        ({"motor.resistance": 0.0}, r"motor.resistance must be a finite number > 0 Ohm, got 0.0"),
        ({"amplifier.mode": "servo"}, r"amplifier.mode must be \"voltage\", \"current\" or \"pwm\", got 'servo'"),
        ({"joint.range": (0.5, 1.0)}, r"joint.range must be two finite angles"),
        ({"daq.adc_bits": 40}, r"daq.adc_bits must be an integer in 0..24, got 40"),
        ({"sim.timestep": float("nan")}, r"sim.timestep must be a finite number > 0 s, got nan"),
    ],
)
def test_bad_values_name_field_value_and_expectation(change, match):
    with pytest.raises(ParameterError, match=match):
        load_params("lab-arm").with_values(change)


def test_unknown_names_suggest_the_nearest():
    with pytest.raises(ParameterError, match=r"unknown preset 'lab_arm'; did you mean 'lab-arm'\?"):
        load_params("lab_arm")
    with pytest.raises(ParameterError, match=r"unknown parameter 'link.mas'; did you mean 'link.mass'\?"):
        load_params("lab-arm").with_values({"link.mas": 1.0})
    with pytest.raises(ParameterError, match=r"\[motor\]: unknown key 'resistence'; did you mean 'resistance'\?"):
        TwinParams.from_toml("[motor]\nresistence = 1.0\n")


def test_malformed_toml_is_one_clear_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[link\nmass = 1\n")
    with pytest.raises(ParameterError, match=r"bad.toml is not valid TOML"):
        load_params(str(bad))
    with pytest.raises(ParameterError, match=r"does not exist"):
        load_params(str(tmp_path / "missing.toml"))


@pytest.mark.parametrize(
    "toml_text,message",
    [
        ("[link]\nmass = -1.0\n", "link.mass must be a finite number > 0 kg, got -1.0"),
        ("[motor]\nresistance = 0\n", "motor.resistance must be a finite number > 0 Ohm, got 0"),
        ("[link\n", "is not valid TOML"),
    ],
)
def test_cli_reports_bad_parameter_files_in_one_line(tmp_path, capsys, toml_text, message):
    """Through `main` in process; the console entry's exit 2 without a traceback is run in a
    fresh interpreter by the next test."""
    path = tmp_path / "p.toml"
    path.write_text(toml_text)
    assert main(["run", "--params", str(path), "--duration", "0.01", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], err


def test_cli_unknown_preset_suggests_nearest():
    proc = subprocess.run([sys.executable, "-m", "srarm_twin", "presets", "--show", "thesis-squar"],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "did you mean 'thesis-square'?" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.slow
def test_non_editable_install_works_from_any_directory(tmp_path):
    """`pip install .` ships the MJCF and presets: build the wheel, install it apart, run from elsewhere."""
    wheel_dir, target, source = tmp_path / "wheel", tmp_path / "site", tmp_path / "source"
    # build from a copy, so the build leaves nothing (build/, *.egg-info) in the working tree
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(".venv", ".git", "runs", "build", "*.egg-info",
                                                                 "__pycache__", ".pytest_cache", ".hypothesis"))
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                    "-w", str(wheel_dir), str(source)], check=True, capture_output=True)
    wheel = next(wheel_dir.glob("srarm_twin-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    for needed in ("srarm_twin/models/srarm.xml", "srarm_twin/models/scene.xml",
                   "srarm_twin/models/presets/lab-arm.toml", "controllers/afir.py", "hardware/daq.py"):
        assert needed in names
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)],
                   check=True, capture_output=True)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    proc = subprocess.run([sys.executable, "-c", "import sys; sys.path.insert(0, sys.argv[1]); "
                           "import srarm_twin, runpy; assert sys.argv[1] in srarm_twin.__file__, srarm_twin.__file__; "
                           "sys.argv = ['srarm-twin', 'presets']; runpy.run_module('srarm_twin', run_name='__main__')",
                           str(target)], cwd=elsewhere, capture_output=True, text=True, env={"PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr
    assert "lab-arm" in proc.stdout and "thesis-square" in proc.stdout
