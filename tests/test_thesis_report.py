"""The thesis report: every stated result gets a check that fails the way the claim could be wrong.

Fast tests feed each check hand-made runs whose answer is known; the slow ones run chapter 6 on
lab-arm (the calibrated bench: every must-show check passes) and on the preset it replaced (a
65.5:1 Pittman bench, ~50x too stiff: every one of those checks fails).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from srarm_twin.experiments.experiment import RunConfig, run_experiment
from srarm_twin.experiments.thesis import (EXPERIMENTS, RunData, no_oscillations, raw_slew_below_limiter, read_run,
                               reproduce_thesis, run_claims, steady_state_decreasing, steady_state_near_one_percent,
                               table_cell, within_tenth_of_a_volt, zoomed_error_near_one_percent)

DT = 1e-3


def test_report_has_a_row_per_claim_and_its_figures(tmp_path):
    chosen = tuple(e for e in EXPERIMENTS if e.key in ("sim-square", "lab-time-varying"))
    report = reproduce_thesis(tmp_path, experiments=chosen, duration=3.0, frames=False, progress=lambda _: None)
    text = report.read_text()
    for exp in chosen:
        assert f"thesis figs. {exp.figures}" in text
        assert (tmp_path / exp.key / "overview.png").is_file()
        assert (tmp_path / exp.key / "error_zoom.png").is_file()
        for claim in exp.claims:
            assert table_cell(claim.thesis) in text and table_cell(claim.reading) in text
    rows = [line for line in text.splitlines() if line.startswith("| ") and line.endswith(("✅ |", "❌ |"))]
    assert len(rows) == sum(len(e.claims) for e in chosen)
    assert all(line.replace("\\|", "").count("|") == 6 for line in rows)  # five cells each, no stray |
    assert text.count("✅") + text.count("❌") == len(rows)
    assert "Where the twin differs" in text


# --------------------------------------------------------------------------- hand-made runs
def _summary(ends, errors) -> dict:
    return {"steady_state": [{"t_end": float(a), "error": float(b)} for a, b in zip(ends, errors)],
            "full_scale": 10.0}


def _data(t, r, y, raw=None) -> RunData:
    return RunData(t, r, y, r - y, np.clip(r - y, -10, 10), raw)


@pytest.mark.parametrize("level,ok", [(0.1, True), (0.06, True), (0.19, True), (0.002, False), (0.3, False)])
def test_near_one_percent_is_a_band(level, ok):
    ends = np.arange(10.0, 101.0, 10.0)
    assert steady_state_near_one_percent(_summary(ends, level * (-1) ** np.arange(10)), None).ok is ok


def test_decreasing_is_a_significant_fall_the_card_can_show():
    ends = np.arange(10.0, 101.0, 10.0)
    noise = 0.002 * np.random.default_rng(1).standard_normal(10)
    falling = 0.1 + 0.15 * np.exp(-ends / 20.0) + noise
    assert steady_state_decreasing(_summary(ends, falling), None).ok
    for values in (np.full(10, 0.1) + noise,            # flat: no significant slope
                   0.1 + 0.001 * ends / 100 + noise,    # growing
                   0.003 - 1e-5 * ends):                # significant, but a fall of 0.9 mV < one count
        assert not steady_state_decreasing(_summary(ends, values), None).ok


def _square_response(zeta: float, wn: float = 6.0, ringing: float = 0.0):
    """±4 V square (period 20 s, 60 s); y a second-order response to each edge (+ a 0.7 Hz ringing)."""
    t = np.arange(0, 60.0, DT)
    r = np.where(np.floor(t / 10.0) % 2 == 0, 4.0, -4.0)
    since = t - np.floor(t / 10.0) * 10.0
    wd = wn * math.sqrt(abs(1 - zeta**2))
    if zeta < 1:
        shape = 1 - np.exp(-zeta * wn * since) * (np.cos(wd * since) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * since))
    else:
        shape = 1 - (1 + wn * since) * np.exp(-wn * since)  # critically damped
    before = np.where(t < 10.0, 0.0, -r)
    y = before + (r - before) * shape + ringing * np.sin(2 * np.pi * 0.7 * t)
    return t, r, y


@pytest.mark.parametrize("zeta,ringing,ok", [(1.0, 0.0, True), (0.8, 0.0, True), (0.3, 0.0, False),
                                             (1.0, 0.2, False)])
def test_no_oscillations_is_overshoot_and_sign_changes(zeta, ringing, ok):
    # zeta 0.8: 1.5 % overshoot, one crossing and back; 0.3: 37 %; a 0.2 V ringing: 2.5 % but many crossings
    verdict = no_oscillations({}, _data(*_square_response(zeta, ringing=ringing)))
    assert verdict.ok is ok, verdict.text


def test_zoomed_error_band_and_time_varying_band():
    t = np.arange(0, 100.0, DT)
    r = 4 * np.sin(2 * np.pi * 0.05 * t)
    for amp, ok in ((0.14, True), (0.03, False), (0.4, False)):  # RMS 0.1, 0.02, 0.28 V
        assert zoomed_error_near_one_percent({}, _data(t, r, r - amp * np.cos(2 * np.pi * 0.05 * t))).ok is ok
    check = within_tenth_of_a_volt(((0.0, 10.0), (60.0, 70.0)))
    big_early = np.where((t < 12.0) | ((t > 61) & (t < 72)), 1.0, 0.08)  # large only inside the left-out parts
    assert check({}, _data(t, r, r - big_early * np.sin(t))).ok
    assert not check({}, _data(t, r, r - 0.15 * np.sin(t))).ok   # beyond ±0.1 V
    assert not check({}, _data(t, r, r - 0.01 * np.sin(t))).ok   # "close to zero", not ±0.1 V


def test_raw_slew_is_judged_before_the_limiter():
    t = np.arange(0, 10.0, DT)
    r = np.zeros_like(t)
    smooth = 2 * np.sin(t)
    assert raw_slew_below_limiter({}, _data(t, r, r, raw=smooth)).ok
    kicked = smooth + np.where(t > 5, 0.1, 0.0)  # a 0.1 V step in one tick: 100 V/s
    assert not raw_slew_below_limiter({}, _data(t, r, r, raw=kicked)).ok
    assert not raw_slew_below_limiter({}, _data(t, r, r, raw=None)).ok  # cannot be checked: not a pass


def test_raw_output_recomputed_from_the_log_is_the_controllers(tmp_path):
    # where neither the clamp nor the limiter acted, the command written is the raw output, bit for bit
    out = run_experiment(RunConfig(scenario="square", params="thesis-square", duration=4.0, seed=3, out=tmp_path,
                                   plots=False))
    d = read_run(out.log_path)
    prev = np.concatenate([[0.0], d.u[:-1]])
    free = (np.abs(d.raw) < 10.0) & (np.abs(d.raw - prev) <= 50.0 * DT * (1 - 1e-9))
    assert free.sum() > 0.5 * len(free) and (~free).sum() > 20  # both kinds of tick happen
    assert np.array_equal(d.raw[free], d.u[free])
    assert np.all(np.abs(d.raw[np.abs(d.u) >= 10.0]) >= 10.0)  # a clamped command had a raw one beyond


# --------------------------------------------------------------------------- chapter 6 on lab-arm
# The preset lab-arm replaced (a stiff 65.5:1 Pittman bench), kept here only to show the checks fail on it.
OLD_LAB_ARM = """
name = "lab-arm-before-issue-15"
[link]
length = 0.3
mass = 0.1215
width = 0.025
thickness = 0.006
[joint]
damping = 0.001
frictionloss = 0.7205
range = [-3.0, 3.0]
[gear]
ratio = 65.5
[motor]
resistance = 0.345
kt = 0.0327
ke = 0.0327
rotor_inertia = 2.1e-05
viscous = 1.2e-05
[amplifier]
gain = 1.2
rail = 12.0
[sensor]
noise = 0.002
[daq]
adc_bits = 12
dac_bits = 12
[sim]
integrator = "implicitfast"
"""

MUST_SHOW = {  # experiment key: the figures whose checks the issue names
    "lab-square": ("6.11", "6.13"),
    "lab-sine": ("6.4–6.5",),
    "lab-time-varying": ("6.16–6.17",),
}


def _chapter6(bench: str, tmp_path: Path) -> dict[str, bool]:
    verdicts = {}
    for exp in EXPERIMENTS:
        if exp.key in MUST_SHOW:
            _, _, results = run_claims(exp, out=tmp_path / exp.key, bench=bench, plots=False)
            for i, (claim, v) in enumerate(zip(exp.claims, results)):
                if claim.figure in MUST_SHOW[exp.key]:
                    verdicts[f"{exp.key}/{claim.figure}/{i}"] = v.ok
    return verdicts


@pytest.mark.slow
def test_lab_arm_meets_chapter_6(tmp_path):
    verdicts = _chapter6("lab-arm", tmp_path)
    assert len(verdicts) == 5  # overshoot, ≈ 1 %, decreasing, sine ≈ 1 %, ±0.1 V
    assert all(verdicts.values()), verdicts


@pytest.mark.slow
def test_the_replaced_preset_fails_every_must_show_check(tmp_path):
    path = tmp_path / "old.toml"
    path.write_text(OLD_LAB_ARM)
    verdicts = _chapter6(str(path), tmp_path)
    assert len(verdicts) == 5
    assert not any(verdicts.values()), verdicts
