"""Issue 18's must-show on the synthetic rig (srarm_twin.rigs.synthetic): a PWM H-bridge rig with
bridge drop and dead time, an encoder on the motor shaft with an offset, noise, and firmware
PID + gravity + friction compensation at 200 Hz, whose open-loop runs add the firmware's
gravity term to a recorded excitation.

Its logs are checked against the firmware law written out by hand from their own columns; the
README's campaign block ("Calibrating your own rig: campaigns") runs as written in a fresh
copy, and its results are held against the rig's truth: every fitted parameter within 2 % of
it, both held-out runs (one closed-loop, one open-loop) predicted at >= 98 % angle fit.
"""

from __future__ import annotations

import json
import math
import os
import shlex
import subprocess
import tomllib
from pathlib import Path

import numpy as np
import pytest
from test_bench_day import ACTIVATE, README, commands, fenced_block, fresh_copy, section

from srarm_twin.fit.calibrate import get_value, parse_fit
from srarm_twin.rigs import synthetic

ROOT = Path(__file__).resolve().parents[1]
CAMPAIGN = ROOT / "examples/campaigns/synthetic-rig.campaign.toml"
HEADING = "### Calibrating your own rig: campaigns"
PARAM_BAND = 0.02      # relative error of every fitted parameter
FIT_BAND = 98.0        # % angle fit of each held-out run


def _firmware_by_hand(log: dict[str, np.ndarray], cfg: dict[str, float]) -> np.ndarray:
    """The duty (counts) RigFirmware writes, from the log's setpoint and angle columns (deg)."""
    r, q = np.radians(log["setpoint_deg"]), np.radians(log["angle_deg"])
    e = r - q
    dt = synthetic.PERIOD
    integral = np.cumsum(e) * dt
    de = np.diff(e, prepend=0.0) / dt
    u = (cfg["kp"] * e + cfg["ki"] * integral + cfg["kd"] * de + cfg["gravity"] * np.sin(q)
         + cfg["friction"] * np.tanh(e / 0.01) + log["excitation"] * synthetic.DUTY_VOLTS)
    return np.clip(u, -10.0, 10.0) / synthetic.DUTY_VOLTS


@pytest.mark.parametrize("kind, seed", [("closed", 1), ("open", 2)])
def test_each_log_is_the_firmware_law_on_its_own_columns(kind, seed) -> None:
    log = synthetic.record(kind, seed, duration=2.0)
    duty = _firmware_by_hand(log, synthetic.FIRMWARE_CONFIG[kind])
    # the columns are printed to 5 decimals; kd/dt turns 1e-5 deg into about 1e-3 counts
    assert np.abs(log["duty"] - duty).max() < 0.02
    # at rest hanging down (q = 0) the encoder reads its offset, plus noise
    offset_deg = math.degrees(synthetic.TRUE["sensor.offset"] / synthetic.start_params().sensor.volts_per_rad)
    assert log["angle_deg"][0] == pytest.approx(offset_deg, abs=0.05)
    if kind == "open":   # the firmware added only its gravity term to the excitation
        assert np.abs(log["duty"] - log["excitation"]).max() > 1.0
        assert np.ptp(np.radians(log["angle_deg"])) > 0.5      # the excitation swings the arm
    else:
        assert np.abs(log["excitation"]).max() == 0.0


def test_the_angle_is_read_by_an_encoder_on_the_motor_shaft() -> None:
    """Without noise, the logged angle less the offset is a whole number of encoder counts at
    the load: 360° / (cpr · gear ratio)."""
    rig = synthetic.true_params()
    log = synthetic.record("open", 2, duration=1.0, params=rig.with_values({"sensor.noise": 0.0}))
    offset_deg = math.degrees(rig.sensor.offset / rig.sensor.volts_per_rad)
    counts = (log["angle_deg"] - offset_deg) / (360.0 / (rig.sensor.cpr * rig.gear.ratio))
    assert np.abs(counts - np.round(counts)).max() < 0.01        # 5 decimals of a degree: 0.003 counts
    assert np.unique(np.round(counts)).size > 100                # and the arm moved through many of them


def test_the_campaign_runs_the_firmware_the_rig_ran_and_starts_from_the_catalogue() -> None:
    camp = tomllib.loads(CAMPAIGN.read_text())
    kinds = {e["name"]: synthetic.RUNS[e["name"]][0] for e in camp["recording"]}
    for entry in camp["recording"]:
        assert entry["config"] == synthetic.FIRMWARE_CONFIG[kinds[entry["name"]]], entry["name"]
    fitted = sorted(kinds[e["name"]] for e in camp["recording"] if not e.get("held_out"))
    held = sorted(kinds[e["name"]] for e in camp["recording"] if e.get("held_out"))
    assert fitted == held == ["closed", "open"]
    assert camp["fit"] == synthetic.FIT
    # every parameter the rig was built with differently from its catalogue values is fitted,
    # from those values: each start is at least 15 % off the truth (the offset starts at 0)
    start, true = synthetic.start_params(), synthetic.true_params()
    moved = {k for k in synthetic.TRUE if k not in ("sensor.noise", "sensor.seed")}
    names = {f.name for f in parse_fit(synthetic.FIT, start)}
    assert names == moved
    for name in names:
        assert abs(get_value(start, name) - get_value(true, name)) > 0.15 * abs(get_value(true, name)), name


@pytest.mark.slow  # about 45 s: records the rig, calibrates 5 parameters in rerun mode, compares
def test_readme_campaign_block_recovers_the_rig_and_predicts_held_out_runs(tmp_path) -> None:
    cmds = commands(fenced_block(section(README.read_text(), HEADING)))
    assert [c.split()[:3] for c in cmds] == [["python", "-m", "srarm_twin.rigs.synthetic"],
                                             ["srarm-twin", "calibrate", str(CAMPAIGN.relative_to(ROOT))],
                                             ["srarm-twin", "compare", str(CAMPAIGN.relative_to(ROOT))]]
    fresh_copy(tmp_path)
    script = ["set -euo pipefail", ACTIVATE] + [line for c in cmds for line in (f"echo {shlex.quote('>>> ' + c)}", c)]
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH")}
    proc = subprocess.run(["bash", "-c", "\n".join(script)], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=600)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, f"the block stopped (exit {proc.returncode}):\n{out[-4000:]}"

    report = json.loads((tmp_path / "runs/rig.report/report.json").read_text())
    true = synthetic.true_params()
    problems = []
    for p in report["parameters"]:
        if not p["identifiable"]:
            why = [g for g in report["not_separable"] if p["name"] in g]
            problems.append(f"{p['name']} not identifiable from one closed- and one open-loop run: "
                            f"± {p['ci95']} (95 %) on {p['value']:.4g}" + (f", moves with {why[0]}" if why else ""))
            continue
        err = p["value"] / get_value(true, p["name"]) - 1
        if abs(err) > PARAM_BAND:
            problems.append(f"{p['name']}: {p['value']:.5g}, {100 * err:+.2f} % off the true "
                            f"{get_value(true, p['name']):.5g}")
    assert not problems, "; ".join(problems)

    rows = {r["name"]: r for r in json.loads((tmp_path / "runs/rig-cmp/campaign.json").read_text())["recordings"]}
    held = {n for n, r in rows.items() if r["held_out"]}
    assert {synthetic.RUNS[n][0] for n in held} == {"closed", "open"}
    for name in held:
        assert rows[name]["fit"]["angle"] >= FIT_BAND, (name, rows[name]["fit"])
    # the band tells a calibrated twin from the start: the catalogue values predict neither run so well
    before = {r["name"]: r["fit_before"] for r in report["recordings"]}
    assert all(before[n] < FIT_BAND for n in held), before
