"""Recordings from MATLAB .mat files (through scipy.io, the same column mapping as CSV) and
extra named input columns a controller may read (issue 18)."""

from __future__ import annotations

import argparse

import numpy as np
import pytest
import scipy.io

from srarm_twin.fit.recording import (ColumnMapping, RecordingError, add_mapping_arguments, load_recording,
                                  mapping_from_args)

N = 40
T_MS = np.arange(N) * 5.0
DUTY = np.linspace(-80.0, 90.0, N)
DEG = np.cumsum(np.sin(np.arange(N) / 4.0))
EXC = np.cos(np.arange(N) / 3.0) * 50.0

MAP = ColumnMapping(time="t_ms", command="duty", angle="deg", time_scale=0.001, command_scale=0.1,
                    angle_unit="deg", inputs={"excitation": "exc"}, input_scale={"excitation": 0.1},
                    input_offset={"excitation": 0.5})


def _csv(tmp_path):
    path = tmp_path / "run.csv"
    rows = ["t_ms,duty,deg,exc"] + [",".join(repr(float(x)) for x in row) for row in zip(T_MS, DUTY, DEG, EXC)]
    path.write_text("\n".join(rows) + "\n")
    return path


@pytest.mark.parametrize("compress", [False, True], ids=["v5", "v7-compressed"])
def test_a_mat_file_reads_as_its_csv_twin(tmp_path, compress):
    mat = tmp_path / "run.mat"
    scipy.io.savemat(mat, {"t_ms": T_MS[:, None], "duty": DUTY, "deg": DEG[None, :], "exc": EXC},
                     format="5", do_compression=compress)
    a, b = load_recording(_csv(tmp_path), MAP), load_recording(mat, MAP)
    for name in ("time", "command", "angle"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert np.array_equal(a.inputs["excitation"], b.inputs["excitation"])
    assert np.allclose(b.inputs["excitation"], 0.1 * EXC + 0.5) and np.allclose(b.time, T_MS / 1000)
    assert b.meta["format"] == "mat"


def test_mat_struct_fields_and_matrix_columns(tmp_path):
    mat = tmp_path / "log.mat"
    scipy.io.savemat(mat, {"log": {"t": T_MS / 1000, "y": np.stack([DEG, DUTY], axis=1)}})
    rec = load_recording(mat, ColumnMapping(time="log.t", command="log.y[1]", angle="log.y[0]", angle_unit="deg"))
    assert np.allclose(rec.command, DUTY) and np.allclose(rec.angle, np.deg2rad(DEG))


def test_mat_errors_name_the_variable(tmp_path):
    mat = tmp_path / "run.mat"
    scipy.io.savemat(mat, {"t_ms": T_MS, "duty": DUTY, "deg": DEG, "short": DEG[:5], "exc": EXC})
    with pytest.raises(RecordingError, match=r"no command variable 'dutty' \(did you mean 'duty'\?\); the variables"):
        load_recording(mat, ColumnMapping(time="t_ms", command="dutty", angle="deg"))
    with pytest.raises(RecordingError, match=r"angle variable 'short' has 5 samples, 't_ms' has 40"):
        load_recording(mat, ColumnMapping(time="t_ms", command="duty", angle="short"))
    with pytest.raises(RecordingError, match=r"no input excitation variable 'ex'"):
        load_recording(mat, ColumnMapping(time="t_ms", command="duty", angle="deg", inputs={"excitation": "ex"}))


def test_mat_v73_is_refused_with_what_to_do(tmp_path):
    mat = tmp_path / "big.mat"
    header = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Thu Dec 17 2026 HDF5 schema 1.00 ."
    mat.write_bytes(header.ljust(116, b" ") + b"\0" * 8 + b"\x00\x02" + b"IM" + b"\0" * 400)
    with pytest.raises(RecordingError, match=r"MATLAB v7.3 file \(HDF5\) is not supported; save it with"):
        load_recording(mat, MAP)


def test_inputs_follow_windows(tmp_path):
    rec = load_recording(_csv(tmp_path), MAP)
    win = rec.window(0.05, 0.1)
    assert np.array_equal(win.inputs["excitation"], rec.inputs["excitation"][10:21])


@pytest.mark.parametrize("extra,match", [
    ({"inputs": {"ex-c": "exc"}}, r"input name 'ex-c' must be a Python identifier"),
    ({"inputs": {"exc": ""}}, r"inputs.exc must name a column"),
    ({"inputs": {"exc": "exc"}, "input_scale": {"other": 2.0}}, r"input_scale.other has no input 'other'"),
    ({"inputs": {"exc": "exc"}, "input_scale": {"exc": 0.0}}, r"input_scale.exc must be a finite nonzero number"),
])
def test_bad_input_mappings_are_refused(extra, match):
    with pytest.raises(RecordingError, match=match):
        ColumnMapping.from_mapping({"command": "u", "angle": "q", "period": 0.01, **extra})


def test_inputs_from_toml_and_the_command_line(tmp_path):
    toml = tmp_path / "map.toml"
    toml.write_text('time = "t_ms"\ncommand = "duty"\nangle = "deg"\n[inputs]\nexcitation = "exc"\n'
                    '[input_scale]\nexcitation = 0.1\n')
    m = ColumnMapping.from_toml(toml)
    assert dict(m.inputs) == {"excitation": "exc"} and m.to_mapping()["input_scale"] == {"excitation": 0.1}
    assert ColumnMapping.from_mapping(m.to_mapping()) == m
    parser = argparse.ArgumentParser()
    add_mapping_arguments(parser)
    args = parser.parse_args(["--mapping", str(toml), "--input", "ff=deg"])
    assert dict(mapping_from_args(args).inputs) == {"excitation": "exc", "ff": "deg"}
    with pytest.raises(RecordingError, match=r"--input must look like NAME=COLUMN, got 'ff'"):
        mapping_from_args(parser.parse_args(["--input", "ff", "--command-column", "u", "--angle-column", "q",
                                             "--period", "0.01"]))
