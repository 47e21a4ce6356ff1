"""Real-world inputs: other rigs' CSV files through a column mapping, and our own runs, as Recordings.

The expected values come from each data folder's PROVENANCE.md (rows, padding, rates, units,
signs, references); the mappings are written here, independently of examples/mappings/.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from srarm_twin.fit.recording import ColumnMapping, Recording, RecordingError, load_recording

ROOT = Path(__file__).resolve().parents[1]
GK = "gkeiel_dc_servo"
DFKI = "dfki_simple_pendulum/results"

# gkeiel: r, y, e in deg, u in % duty; no time column: 2 ms rows (the relay file: 20 ms rows)
GKEIEL = ColumnMapping(time=None, command="Channel 4", angle="Channel 2", reference="Channel 1", period=0.002,
                       angle_unit="deg", command_scale=0.1, drop_leading_zero_rows=True)
GKEIEL_RELAY = ColumnMapping(time=None, command="Channel 4", angle="Channel 2", reference="Channel 1", period=0.02,
                             angle_unit="deg", command_scale=0.1, drop_leading_zero_rows=True)
# dfki: time s, position rad, velocity rad/s, torque N·m (the input: a torque source)
PENDULUM = ColumnMapping(time="time", command="torque", angle="position", velocity="velocity", command_unit="N*m")

# (file, rows, padding rows, row period s) — PROVENANCE.md "Files"
GKEIEL_FILES = [
    ("dc_motor_relay_method/data.csv", 1977, 23, 0.02),
    ("dc_motor_position_control_pid/data.csv", 9924, 76, 0.002),
    ("dc_motor_position_control_pid_step/data.csv", 19934, 66, 0.002),
    ("dc_motor_position_control_pr/data.csv", 19927, 73, 0.002),
    ("dc_motor_position_control_repetitive/data.csv", 19875, 125, 0.002),
    ("dc_motor_position_control_repetitive_step/data.csv", 19898, 102, 0.002),
    ("dc_motor_position_control_repetitive_triangular/data.csv", 9936, 64, 0.002),
    ("dc_motor_position_control_pmr_triangular/data_h1.csv", 9965, 35, 0.002),
    ("dc_motor_position_control_pmr_triangular/data_h6.csv", 9953, 47, 0.002),
]
# (run folder, rows, nominal rate Hz, duration s)
DFKI_RUNS = [
    ("control_method_pd/1nm_torque_limited_swingup_failure", 8000, 200, 40.0),
    ("control_method_energy_shaping", 4000, 200, 20.0),
    ("control_method_ilqr", 1000, 50, 20.0),
    ("control_method_pd/system_identification", 1170, 300, 3.9),
]


def _gkeiel(shared_data: Path, name: str) -> Recording:
    return load_recording(shared_data / GK / name, GKEIEL_RELAY if "relay" in name else GKEIEL)


@pytest.mark.parametrize("name, rows, padding, period", GKEIEL_FILES, ids=[f[0].split("/")[0] for f in GKEIEL_FILES])
def test_gkeiel_files_load_with_their_documented_rows_rate_and_units(shared_data, name, rows, padding, period):
    rec = _gkeiel(shared_data, name)
    assert len(rec) == rows and rec.meta["padding_rows"] == padding
    assert rec.time[0] == 0.0 and rec.rate == pytest.approx(1 / period)
    assert len(rec) * period == pytest.approx(rows * period)
    y_deg = np.degrees(rec.angle)
    # every angle sits on the 450/128 deg ADC grid (printed with 2 decimals)
    counts = y_deg / 3.515625
    assert np.max(np.abs(counts - np.round(counts))) * 3.515625 <= 0.0051
    assert np.max(np.abs(rec.command)) <= 10.0 + 1e-12  # ±100 % duty = ±10 V with the 0.1 scale
    assert abs(y_deg[0]) < 4 * 3.515625  # "begins ... with the arm near rest close to y = 0" (a few counts)
    assert rec.velocity is None and rec.meta["units"]["command"] == "V"


def test_gkeiel_signs_and_references(shared_data):
    relay = _gkeiel(shared_data, "dc_motor_relay_method/data.csv")
    dy = np.diff(np.degrees(relay.angle))
    u = relay.command[:-1]
    assert dy[u == 10.0].mean() > 0.5 and dy[u == -10.0].mean() < -0.5  # positive u moves y up
    ref = np.degrees(relay.reference)
    assert set(np.round(ref, 2)) == {90.0, -90.0} and ref[0] == 90.0  # starts at +90 deg
    switches = np.flatnonzero(np.diff(ref))
    assert np.all(np.diff(switches) == 500)  # every 500 rows = 10 s: T = 20 s at 20 ms rows
    step = _gkeiel(shared_data, "dc_motor_position_control_repetitive_step/data.csv")
    dy = np.diff(np.degrees(step.angle))
    up, down = dy[step.command[:-1] == 10.0].mean(), dy[step.command[:-1] == -10.0].mean()
    assert up > 0 > down and up > -down  # direction-asymmetric slews (+0.23 vs -0.17 deg/row)
    assert set(np.round(np.degrees(step.reference), 2)) == {0.0, 90.0}
    sine = _gkeiel(shared_data, "dc_motor_position_control_pid/data.csv")
    r = np.degrees(sine.reference)
    assert r.max() == pytest.approx(90.0, abs=0.01)
    assert np.corrcoef(r, 90 * np.sin(2 * np.pi * 0.1 * sine.time))[0, 1] > 0.9999  # 0.1 Hz on 2 ms rows
    tri = _gkeiel(shared_data, "dc_motor_position_control_repetitive_triangular/data.csv")
    rt = np.degrees(tri.reference)
    turns = np.flatnonzero(np.diff(np.sign(np.diff(rt))) != 0)
    assert np.all(np.abs(np.diff(turns) - 1250) <= 1)  # turns every 1250 rows: T = 5 s
    assert rt[1] < rt[0] < 0.5  # starts at 0 and heads down


@pytest.mark.parametrize("run, rows, rate, duration", DFKI_RUNS, ids=[r[0].split("/")[-1] for r in DFKI_RUNS])
def test_dfki_files_load_with_their_documented_rates(shared_data, run, rows, rate, duration):
    for part in ("data_measured.csv", "data_desired.csv"):
        rec = load_recording(shared_data / DFKI / run / part, PENDULUM)
        assert len(rec) == rows
        assert rec.rate == pytest.approx(rate, rel=0.01) and rec.duration == pytest.approx(duration, abs=0.05)
        assert rec.velocity is not None and rec.meta["units"]["command"] == "N*m"
        assert np.all(np.diff(rec.time) > 0)


def test_dfki_values_match_provenance(shared_data):
    run = shared_data / DFKI / "control_method_pd/1nm_torque_limited_swingup_failure"
    desired = load_recording(run / "data_desired.csv", PENDULUM)
    measured = load_recording(run / "data_measured.csv", PENDULUM)
    assert np.all(desired.command == 0.9)  # a constant 0.9 N·m for 40 s
    assert measured.time[1] == pytest.approx(0.023, abs=0.001)  # first measured step 23 ms
    assert np.std(np.diff(measured.time)) > 0  # wall-clock stamps, irregular
    late = measured.time > 30
    assert np.median(measured.angle[late]) == pytest.approx(0.26, abs=0.02)  # rests at θ ≈ 0.26 rad
    assert np.median(measured.command[late]) == pytest.approx(0.89, abs=0.02)
    es = load_recording(shared_data / DFKI / "control_method_energy_shaping/data_measured.csv", PENDULUM)
    assert es.angle.min() == pytest.approx(-15.7, abs=0.05)  # not wrapped
    il = load_recording(shared_data / DFKI / "control_method_ilqr/data_measured.csv", PENDULUM)
    assert il.angle.max() == pytest.approx(15.9, abs=0.05)
    assert np.max(np.abs(load_recording(shared_data / DFKI / "control_method_ilqr/data_desired.csv",
                                        PENDULUM).command)) <= 0.92 + 1e-12
    sysid = load_recording(shared_data / DFKI / "control_method_pd/system_identification/data_measured.csv", PENDULUM)
    assert np.max(np.abs(sysid.command)) > 17  # the measured torque spikes to ±17 N·m
    assert abs(es.angle[0]) < 0.05 and abs(il.angle[0]) < 0.05  # θ = 0 hangs down: runs start there


def test_shipped_example_mappings_match_the_ones_written_here(shared_data):
    ex = ROOT / "examples" / "mappings"
    pairs = [(GK + "/dc_motor_position_control_pid/data.csv", "gkeiel_dc_servo.toml", GKEIEL),
             (GK + "/dc_motor_relay_method/data.csv", "gkeiel_dc_servo_relay.toml", GKEIEL_RELAY),
             (DFKI + "/control_method_ilqr/data_measured.csv", "dfki_simple_pendulum.toml", PENDULUM)]
    for data, toml, mapping in pairs:
        a, b = load_recording(shared_data / data, ex / toml), load_recording(shared_data / data, mapping)
        for name in ("time", "command", "angle", "reference", "velocity"):
            va, vb = getattr(a, name), getattr(b, name)
            assert (va is None and vb is None) or np.array_equal(va, vb), (toml, name)


# --------------------------------------------------------------------------- our own runs
def test_an_mcap_run_loads_as_a_recording(tmp_path):
    from srarm_twin.experiments.experiment import RunConfig, run_experiment
    from srarm_twin.logs.reader import load_run
    outcome = run_experiment(RunConfig(scenario="sine", params="lab-arm", duration=1.0, out=tmp_path / "sine",
                                       plots=False, command_line="test"))
    rec = load_recording(outcome.log_path)
    run = load_run(outcome.log_path)
    p = run.params()
    y = run["/srarm/measurement"]["volts"]
    assert rec.name == "sine" and len(rec) == 1000
    np.testing.assert_array_equal(rec.angle, (y - p.sensor.offset) / p.sensor.volts_per_rad)
    np.testing.assert_array_equal(rec.command, run["/srarm/command"]["volts"][:1000])
    np.testing.assert_array_equal(rec.velocity, run["/srarm/twin"]["qdot"])
    np.testing.assert_allclose(rec.reference, run["/srarm/reference"]["volts"] / p.sensor.volts_per_rad)
    np.testing.assert_array_equal(rec.time, np.arange(1000) / 1000)
    with pytest.raises(RecordingError, match="a column mapping is for CSV files"):
        load_recording(outcome.log_path, PENDULUM)


# --------------------------------------------------------------------------- the API and its errors
def _csv(tmp_path: Path, text: str, name: str = "r.csv") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_mapping_scales_units_and_signs(tmp_path):
    path = _csv(tmp_path, "ms,u,deg,ref\n0,0,0,0\n0,0,0,0\n10,50,90,45\n20,-100,-180,90\n")
    m = ColumnMapping(time="ms", command="u", angle="deg", reference="ref", time_scale=1e-3, command_scale=0.1,
                      command_offset=1.0, angle_scale=-1.0, angle_unit="deg", drop_leading_zero_rows=True)
    rec = load_recording(path, m)
    np.testing.assert_array_equal(rec.time, [0.01, 0.02])
    np.testing.assert_array_equal(rec.command, [6.0, -9.0])
    np.testing.assert_allclose(rec.angle, [-math.pi / 2, math.pi])
    np.testing.assert_allclose(rec.reference, [-math.pi / 4, -math.pi / 2])  # reference shares angle's sign
    assert rec.meta["padding_rows"] == 2 and rec.meta["first_line"] == 4


def test_recording_window(tmp_path):
    rec = Recording("x", np.array([0.0, 0.1, 0.25, 0.4]), np.array([1.0, 2.0, 3.0, 4.0]), np.zeros(4), None, None, {})
    w = rec.window(0.05, 0.3)
    assert w.time.tolist() == [0.1, 0.25] and w.command.tolist() == [2.0, 3.0] and w.meta["window"] == [0.05, 0.3]
    with pytest.raises(RecordingError, match="no samples in"):
        rec.window(2.0, 3.0)
    assert not rec.time.flags.writeable


@pytest.mark.parametrize("kwargs, match", [
    ({"time": np.array([0.0, 1.0]), "command": np.zeros(3)}, "command has 3 samples, time has 2"),
    ({"time": np.array([0.0, 1.0, 1.0]), "command": np.zeros(3)}, "not strictly increasing at sample 2"),
    ({"time": np.array([0.0, 1.0, 2.0]), "command": np.array([0.0, np.nan, 1.0])}, "command is not finite at sample 1"),
    ({"time": np.array([]), "command": np.zeros(0)}, "has no samples"),
])
def test_recording_validation(kwargs, match):
    n = len(kwargs["time"])
    with pytest.raises(RecordingError, match=match):
        Recording("bad", kwargs["time"], kwargs["command"], np.zeros(n), None, None, {})


@pytest.mark.parametrize("text, mapping, match", [
    ("t,u,y\n0,1,2\n", ColumnMapping(time="t", command="u", angle="angle"),
     r"no angle column 'angle'; the columns are: 't', 'u', 'y'"),
    ("time,comand,y\n0,1,2\n", ColumnMapping(time="time", command="command", angle="y"),
     r"no command column 'command' \(did you mean 'comand'\?\)"),
    ("t,u,y\n0,1,2\n0.1,1,2\n0.1,1,2\n", ColumnMapping(time="t", command="u", angle="y"),
     r"time is not strictly increasing at line 4 \('t' = 0.1 after 0.1\)"),
    ("", ColumnMapping(time="t", command="u", angle="y"), "empty file"),
    ("t,u,y\n", ColumnMapping(time="t", command="u", angle="y"), "no data rows"),
    ("t,u,y\n0,1,2\n0.1,x,2\n", ColumnMapping(time="t", command="u", angle="y"),
     r"line 3, column 'u': 'x' is not a number"),
    ("a,b\n0,0\n0,0\n", ColumnMapping(time=None, command="a", angle="b", period=1.0, drop_leading_zero_rows=True),
     "every row is zero padding"),
])
def test_csv_errors_are_one_clear_line(tmp_path, text, mapping, match):
    with pytest.raises(RecordingError, match=match):
        load_recording(_csv(tmp_path, text), mapping)


def test_mapping_errors(tmp_path):
    with pytest.raises(RecordingError, match="a time column or a row period"):
        ColumnMapping(time=None, command="u", angle="y")
    with pytest.raises(RecordingError, match="not both"):
        ColumnMapping(time="t", command="u", angle="y", period=0.01)
    with pytest.raises(RecordingError, match="angle_scale must be a finite nonzero number"):
        ColumnMapping(time="t", command="u", angle="y", angle_scale=0.0)
    with pytest.raises(RecordingError, match="angle_unit must be 'rad' or 'deg'"):
        ColumnMapping(time="t", command="u", angle="y", angle_unit="grad")
    bad = _csv(tmp_path, 'command = "u"\nangle = "y"\nperiod = 0.01\ncomand_scale = 2\n', "m.toml")
    with pytest.raises(RecordingError, match=r"unknown key 'comand_scale'; did you mean 'command_scale'\?"):
        ColumnMapping.from_toml(bad)
    with pytest.raises(RecordingError, match="does not exist"):
        ColumnMapping.from_toml(tmp_path / "missing.toml")
    with pytest.raises(RecordingError, match="needs a column mapping"):
        load_recording(_csv(tmp_path, "t,u,y\n0,1,2\n"))
    m = ColumnMapping.from_toml('command = "u"\nangle = "y"\nperiod = 0.5\nangle_unit = "deg"\n')
    assert m.time is None and m.to_mapping() == {"command": "u", "angle": "y", "period": 0.5, "angle_unit": "deg"}


def test_cli_info_of_a_csv_and_its_errors(tmp_path, capsys, shared_data):
    from srarm_twin.cli import main
    data = shared_data / GK / "dc_motor_position_control_pid/data.csv"
    mapping = ROOT / "examples" / "mappings" / "gkeiel_dc_servo.toml"
    assert main(["info", str(data), "--mapping", str(mapping)]) == 0
    out = capsys.readouterr().out
    assert "9924 rows (+76 padding rows dropped)" in out and "median rate 500.00 Hz" in out
    # options override the file: the relay's 20 ms rows
    relay = shared_data / GK / "dc_motor_relay_method/data.csv"
    assert main(["info", str(relay), "--mapping", str(mapping), "--period", "0.02"]) == 0
    assert "median rate 50.00 Hz" in capsys.readouterr().out
    assert main(["info", str(data), "--mapping", str(mapping), "--angle-column", "Channel 9"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "no angle column 'Channel 9'" in err
    back = _csv(tmp_path, "t,u,y\n0,1,2\n1,1,2\n0.5,1,2\n")
    assert main(["info", str(back), "--time-column", "t", "--command-column", "u", "--angle-column", "y"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "not strictly increasing at line 4" in err
