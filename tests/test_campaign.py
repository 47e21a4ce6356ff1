"""Calibration campaigns: one TOML file, many recordings each driven its own way, one parameter
set fitted to the entries not held out, and a report of which recording pins which parameter.

The recordings are the twin's own (open-loop replays of known parameters, a closed-loop rerun of
the rig's PID), written as CSV files the campaign maps; the physics decides what each can pin: a
recording whose command is never negative says nothing about amplifier.gain_negative."""

from __future__ import annotations

import json
import shutil
import textwrap
from pathlib import Path

import numpy as np
import pytest

from benchmarks.calibrate import twin_recordings
from srarm_twin.fit.campaign import CampaignError, calibrate_campaign, compare_campaign, load_campaign
from srarm_twin.cli import main
from srarm_twin.fit.compare import sensor_reading
from srarm_twin.core.params import load_params
from srarm_twin.fit.playback import replay

TRUE = {"amplifier.gain": 1.0, "amplifier.gain_negative": 0.8}
GKEIEL_PID = f'controller = "{Path(__file__).resolve().parents[1] / "examples/rigs/gkeiel.py"}:GkeielPID"'
MAPPING = '{ time = "t", command = "u", angle = "y", reference = "r" }'


def _true():
    # a 14-bit sensor (0.2 mrad), no noise: the recordings are what this sensor read
    return load_params("gkeiel-servo").with_values({**TRUE, "daq.adc_bits": 14, "sensor.noise": 0.0})


def _write_csv(path: Path, t, u, y, r=None) -> Path:
    r = y if r is None else r
    rows = "\n".join(f"{a:.17g},{b:.17g},{c:.17g},{d:.17g}" for a, b, c, d in zip(t, u, y, r))
    path.write_text("t,u,y,r\n" + rows + "\n")
    return path


@pytest.fixture(scope="module")
def recordings(tmp_path_factory) -> Path:
    """push.csv: only positive commands; pull.csv: only negative ones (both replays of the true
    twin, 3 s at 2 ms); loop.csv: a closed-loop run of the rig's PID (3 s). Made once a module."""
    folder, true = tmp_path_factory.mktemp("recordings"), _true()
    t = np.arange(0, 3, 2e-3)
    u = np.where(np.abs((t % 1.0) - 0.5) < 0.25, 2.0, 0.0)    # pulses mid-window: at rest at each start
    for name, cmd in (("push", u), ("pull", -u)):
        _write_csv(folder / f"{name}.csv", t, cmd, sensor_reading(true, replay([true], t, cmd, q0=0.0)[0]))
    rec = twin_recordings(true, [3.0], seed=2)[0]
    _write_csv(folder / "loop.csv", rec.time, rec.command, rec.angle, rec.reference)
    return folder


@pytest.fixture
def rig(recordings: Path, tmp_path: Path) -> Path:
    """The recordings copied into the test's own folder, where its campaign files go."""
    for csv in recordings.glob("*.csv"):
        shutil.copy(csv, tmp_path)
    return tmp_path


def _campaign(folder: Path, body: str, name: str = "rig.campaign.toml") -> Path:
    head = textwrap.dedent("""\
        params = "gkeiel-servo"
        fit = "amplifier.gain=0.3:5,amplifier.gain_negative=0.3:5"
        [options]
        global_samples = 0
        starts = 1
        """)
    path = folder / name
    path.write_text(head + textwrap.dedent(body))
    return path


ENTRIES = f"""\
    [[recording]]
    path = "push.csv"
    mapping = {MAPPING}
    mode = "replay"
    [[recording]]
    path = "pull.csv"
    mapping = {MAPPING}
    mode = "windows"
    window = 1.0
    weight = 2.0
    [[recording]]
    name = "loop"
    path = "loop.csv"
    mapping = {MAPPING}
    mode = "rerun"
    {GKEIEL_PID}
    config = {{ kp = 30.0, ki = 20.0, kd = 0.5 }}
    held_out = true
    """


def test_campaign_fits_one_set_to_mixed_modes_and_says_which_recording_pins_what(rig: Path, tmp_path) -> None:
    camp = load_campaign(_campaign(rig, ENTRIES))
    assert [e.name for e in camp.fitted] == ["push", "pull"] and [e.name for e in camp.held_out] == ["loop"]
    start = camp.params.with_values({"amplifier.gain": 1.3, "amplifier.gain_negative": 1.2})
    res = calibrate_campaign(camp, params=start)
    for name, value in TRUE.items():
        assert res.values[name] == pytest.approx(value, rel=0.02), name
    recs = {r["name"]: r for r in res.recordings}
    assert recs["push"]["mode"] == "replay" and recs["pull"]["mode"] == "windows" and recs["pull"]["weight"] == 2.0
    # the physics: positive commands only see amplifier.gain, negative ones only gain_negative
    assert recs["push"]["pins"]["amplifier.gain"]["share"] > 0.99
    assert recs["pull"]["pins"]["amplifier.gain_negative"]["share"] > 0.99
    assert recs["push"]["pins"]["amplifier.gain_negative"]["share"] < 0.01
    alone = {(r, n): recs[r]["pins"][n]["alone"] for r in ("push", "pull") for n in TRUE}
    assert alone == {("push", "amplifier.gain"): True, ("push", "amplifier.gain_negative"): False,
                     ("pull", "amplifier.gain"): False, ("pull", "amplifier.gain_negative"): True}
    # the held-out closed loop is reported, not fitted, and predicted better by the calibrated twin
    assert recs["loop"]["held_out"] and "pins" not in recs["loop"] and recs["loop"]["mode"] == "rerun"
    assert recs["loop"]["fit_after"] > recs["loop"]["fit_before"] and recs["loop"]["fit_after"] > 95
    assert "loop (held out)" in res.report_markdown() and "Which recordings pin" in res.report_markdown()


def test_weight_scales_a_recordings_share_of_the_cost(rig: Path) -> None:
    # the start cost is Σ weight · ½‖r_i‖²: doubling pull's weight adds exactly its cost once more
    one = _campaign(rig, ENTRIES.replace("weight = 2.0", "weight = 1.0"), "one.toml")
    two = _campaign(rig, ENTRIES, "two.toml")
    solo = _campaign(rig, "[[recording]]".join(ENTRIES.split("[[recording]]")[:3]).replace(
        'path = "push.csv"', 'path = "push.csv"\n    held_out = true').replace("weight = 2.0", "weight = 1.0"),
        "solo.toml")
    opts = {"max_iters": 1}
    c1 = calibrate_campaign(load_campaign(one), **opts).cost_start
    c2 = calibrate_campaign(load_campaign(two), **opts).cost_start
    c_pull = calibrate_campaign(load_campaign(solo), **opts).cost_start
    assert c2 == pytest.approx(c1 + c_pull, rel=1e-9)


def test_compare_campaign_cli_marks_held_out_entries(rig: Path, tmp_path, capsys) -> None:
    path = _campaign(rig, ENTRIES)
    (tmp_path / "true.toml").write_text(_true().to_toml())
    assert main(["compare", str(path), "--params", str(tmp_path / "true.toml"), "--out", str(tmp_path / "cmp"),
                 "--no-plots"]) == 0
    summary = json.loads((tmp_path / "cmp" / "campaign.json").read_text())
    rows = {r["name"]: r for r in summary["recordings"]}
    assert rows["loop"]["held_out"] and not rows["push"]["held_out"]
    assert set(rows["loop"]["fit"]) == {"angle", "command", "command_lowpass"} and set(rows["push"]["fit"]) == {"angle"}
    # the true twin made every recording: each is matched to the sensor's rounding and noise
    assert all(r["fit"]["angle"] > 95 for r in rows.values()), rows
    each = json.loads((tmp_path / "cmp" / "pull" / "compare.json").read_text())
    assert each["mode"] == "windows" and rows["pull"]["fit"]["angle"] == pytest.approx(each["metrics"]["angle"]["fit"])
    assert "held out" in capsys.readouterr().out
    # direct API: the same entries, the same order
    assert [e.name for e, _ in compare_campaign(load_campaign(path))] == ["push", "pull", "loop"]
    # options the campaign would ignore are refused, one line each, nothing written
    for option, why in (("--window", "per [[recording]] entry"), ("--initial", "per [[recording]] entry"),
                        ("--velocity-window", "per [[recording]] entry"), ("--command-cutoff", "one recording's")):
        value = "state" if option == "--initial" else "0.5"
        assert main(["compare", str(path), "--out", str(tmp_path / "no"), "--no-plots", option, value]) == 2
        assert why in capsys.readouterr().err and not (tmp_path / "no").exists()


def test_calibrate_campaign_cli(rig: Path, tmp_path, capsys) -> None:
    path = _campaign(rig, ENTRIES)
    out = tmp_path / "cal.toml"
    assert main(["calibrate", str(path), "--out", str(out), "--no-plots", "--max-iters", "3"]) == 0
    report = json.loads((tmp_path / "cal.report" / "report.json").read_text())
    assert {r["name"]: r["held_out"] for r in report["recordings"]} == {"push": False, "pull": False, "loop": True}
    assert "loop (held out)" in capsys.readouterr().out
    # a per-entry option on the command line is refused: the campaign sets it per entry
    assert main(["calibrate", str(path), "--out", str(tmp_path / "x.toml"), "--mode", "replay"]) == 2
    assert "per [[recording]] entry" in capsys.readouterr().err


BAD = [
    ('path = "push.csv"', 'path = "gone.csv"', "recording 1: file", "does not exist"),
    ('angle = "y"', 'angle = "yy"', "recording 1", "no angle column 'yy'"),
    (GKEIEL_PID, 'controller = "no_such_module:Law"', "recording 'loop'",
     "cannot import module 'no_such_module'"),
    ('mode = "replay"', 'mode = "replay"\n    span = [1.0, 9.0]', "recording 1",
     "span [1, 9] s lies outside the recording"),
    ('mode = "replay"', 'mode = "rerunn"', "recording 1", "did you mean 'rerun'"),
    ('weight = 2.0', 'wieght = 2.0', "recording 2", "unknown key 'wieght'"),
]


@pytest.mark.parametrize("old, new, entry, why", BAD, ids=["missing-file", "unknown-column", "controller-import",
                                                           "span-outside", "mode", "unknown-key"])
def test_bad_entry_is_one_line_naming_it(rig: Path, capsys, old, new, entry, why) -> None:
    assert old in ENTRIES
    path = _campaign(rig, ENTRIES.replace(old, new, 1))
    with pytest.raises(CampaignError) as exc:
        load_campaign(path)
    msg = str(exc.value)
    assert "\n" not in msg and f"{path}, {entry}" in msg and why in msg, msg
    for argv in (["calibrate", str(path), "--out", str(rig / "c.toml")],
                 ["compare", str(path), "--out", str(rig / "c")]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and f"{path}, {entry}" in err and why in err, (argv[0], err)
    assert not (rig / "c.toml").exists() and not (rig / "c").exists()    # refused before anything was written


@pytest.mark.parametrize("value", ["3", "{ gain = 1 }", '["amplifier.gain", 2]'])
def test_a_fit_that_is_not_names_is_refused_naming_it(rig: Path, value: str) -> None:
    path = _campaign(rig, ENTRIES)
    path.write_text(path.read_text().replace('fit = "amplifier.gain=0.3:5,amplifier.gain_negative=0.3:5"',
                                             f"fit = {value}", 1))
    with pytest.raises(CampaignError, match="fit must be a string or a list of strings"):
        load_campaign(path)


def test_span_inside_cuts_the_recording(rig: Path) -> None:
    camp = load_campaign(_campaign(rig, ENTRIES.replace('mode = "replay"', 'mode = "replay"\n    span = [0.5, 2.5]')))
    t = camp.entries[0].recording.time
    assert t[0] >= 0.5 and t[-1] <= 2.5 and t.size == pytest.approx(1000, abs=2)


def test_a_firmware_file_is_found_beside_the_campaign(rig: Path) -> None:
    import shutil

    shutil.copy(Path(__file__).resolve().parents[1] / "examples/controllers/rig_firmware.py", rig / "fw.py")
    body = ENTRIES.replace(GKEIEL_PID, 'controller = "fw.py:RigFirmware"')
    body = body.replace("config = { kp = 30.0, ki = 20.0, kd = 0.5 }", "config = { kp = 3.0 }")
    camp = load_campaign(_campaign(rig, body))
    assert camp.entries[2].setup.compare.controller == f"{rig / 'fw.py'}:RigFirmware"
    (rig / "fw.py").unlink()
    with pytest.raises(CampaignError, match="recording 'loop': controller"):
        load_campaign(_campaign(rig, body))
