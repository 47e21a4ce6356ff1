"""compare's figures for rigs: --after T (figures from an instant on, the twin still run from the
start), the command low-passed, the hold command per step, and the arrays in compare.npz. The
recording is the twin's own closed loop (the rig's PID on a staircase), so real and twin agree
exactly where the recording was not touched; what was touched shows where it should."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from controllers import make_controller
from srarm_twin.cli import main
from srarm_twin.fit.compare import CompareConfig, CompareError, compare, write_comparison
from srarm_twin.core.metrics import nrmse_fit
from srarm_twin.core.params import load_params
from srarm_twin.fit.playback import rerun
from srarm_twin.fit.recording import Recording

PID = f"{Path(__file__).resolve().parents[1] / 'examples/rigs/gkeiel.py'}:GkeielPID"
CFG = {"kp": 30.0, "ki": 20.0, "kd": 0.5}
PERIOD = 2e-3


def _twin_run(params, levels=(0.0, 0.8, -0.4), hold=1.0) -> Recording:
    n = int(round(hold / PERIOD))
    ref = np.repeat(levels, n)
    t = np.arange(ref.size) * PERIOD
    res = rerun([params], ref, period=PERIOD, controller=lambda b: make_controller(PID, CFG, dt=PERIOD, batch=b))
    angle = res.measurement[0] / params.sensor.volts_per_rad
    return Recording("stairs", t, res.command[0], angle, ref, None, {"controller": PID, "controller_config": CFG,
                                                                     "period": PERIOD})


@pytest.fixture(scope="module")
def params():
    return load_params("gkeiel-servo").with_values({"daq.adc_bits": 14, "sensor.noise": 0.0})


def test_after_ignores_what_came_before_and_the_arrays_agree(params, tmp_path) -> None:
    rec = _twin_run(params)
    touched = rec.angle.copy()
    touched[1:500] += 0.3                                  # the first second disturbed (not the initial sample)
    rec = Recording(rec.name, rec.time, rec.command, touched, rec.reference, None, rec.meta)
    res = compare(rec, params, CompareConfig(mode="rerun", after=1.0))
    after = res.info["after"]["metrics"]
    assert res.metrics["angle"].fit < 80 and after["angle"]["fit"] == pytest.approx(100.0, abs=1e-6)
    paths = write_comparison(res, tmp_path, plots=False)
    assert tmp_path / "compare.npz" in paths
    arrays = np.load(tmp_path / "compare.npz")
    sel = arrays["time"] >= 1.0
    assert np.array_equal(arrays["real_angle"], touched) and np.array_equal(arrays["reference"], rec.reference)
    assert after["command"]["fit"] == pytest.approx(nrmse_fit(arrays["real_command"][sel], arrays["twin_command"][sel]))
    report = json.loads((tmp_path / "compare.json").read_text())
    assert report["after"]["time"] == 1.0
    with pytest.raises(CompareError, match="after 9 s leaves"):
        compare(rec, params, CompareConfig(mode="rerun", after=9.0))


def test_hold_command_and_lowpassed_command(params) -> None:
    rec = _twin_run(params)
    noisy = rec.command + 2.0 * np.sign(np.sin(2 * np.pi * 90 * rec.time))   # a 90 Hz square ripple on the real side
    rec = Recording(rec.name, rec.time, noisy, rec.angle, rec.reference, None, rec.meta)
    res = compare(rec, params, CompareConfig(mode="rerun"))
    # the ripple ruins the raw command fit, the 10 Hz low-pass takes most of it out
    assert res.metrics["command_lowpass"].fit > res.metrics["command"].fit + 10
    assert res.metrics["command_lowpass"].fit > 90
    assert [s["time"] for s in res.steps] == pytest.approx([1.0, 2.0])
    # hold command: the mean over each hold's last quarter, read straight off the arrays
    for step, (t0, t1) in zip(res.steps, [(1.0, 2.0), (2.0, 3.0)]):
        end = rec.time[rec.time < t1][-1]
        sel = (rec.time >= end - 0.25 * (end - t0)) & (rec.time <= end)
        assert step["hold_command"]["real"] == pytest.approx(noisy[sel].mean())
        assert step["hold_command"]["twin"] == pytest.approx(res.twin["command"][sel].mean())
        assert step["hold_command"]["real"] == pytest.approx(step["hold_command"]["twin"], abs=0.1)


def test_compare_cli_after(params, tmp_path, capsys) -> None:
    rec = _twin_run(params, levels=(0.0, 0.6), hold=0.5)
    csv = tmp_path / "r.csv"
    csv.write_text("t,u,y,r\n" + "\n".join(f"{a:.17g},{b:.17g},{c:.17g},{d:.17g}" for a, b, c, d in
                                           zip(rec.time, rec.command, rec.angle, rec.reference)) + "\n")
    (tmp_path / "p.toml").write_text(params.to_toml())
    assert main(["compare", str(csv), "--time-column", "t", "--command-column", "u", "--angle-column", "y",
                 "--reference-column", "r",
                 "--params", str(tmp_path / "p.toml"), "--controller", PID, "--after", "0.5", "--restart", "0.5",
                 "--out", str(tmp_path / "o"), "--no-plots"]) == 0
    out = capsys.readouterr().out
    assert "after 0.5 s: fit angle" in out and "2 closed-loop windows of 0.5 s" in out
    assert (tmp_path / "o" / "compare.npz").is_file()


def test_restarted_closed_loop_windows_from_measured_and_fitted_states(params) -> None:
    rec = _twin_run(params, levels=(0.0, 0.8, -0.4, 0.3), hold=0.75)
    res = compare(rec, params, CompareConfig(mode="rerun", restart=1.0))
    r = res.info["restarted"]
    assert r["window"] == 1.0 and [w["t0"] for w in r["measured_start"]["windows"]] == pytest.approx([0, 1, 2])
    # the twin's own run: each window, restarted mid-transient from the (smoothed) measured state
    # with the PID warmed up on the recorded history (its integrator holds the arm against
    # friction), follows the recording (from reset PID states the later windows do not)
    for m, f in zip(r["measured_start"]["windows"], r["fitted_start"]["windows"]):
        assert m["t0"] == f["t0"] and m["fit"] > 97 and f["fit"] >= m["fit"] - 0.1, (m, f)
        assert f["qd0"] == m["qd0"]                         # only the angle is fitted
    # the measured start is what the recording says at each window's first tick (smoothed)
    for w in r["measured_start"]["windows"]:
        assert w["q0"] == pytest.approx(np.interp(w["t0"], rec.time, rec.angle), abs=2e-3)
    with pytest.raises(CompareError, match="needs mode rerun"):
        CompareConfig(mode="windows", restart=1.0)


def test_restarted_windows_with_a_firmware_that_reads_a_recorded_excitation() -> None:
    """A gravity arm under the example rig firmware (PID + gravity + a recorded excitation, its
    integrator holding the arm): every restarted window gets its slice of the excitation and
    the firmware's state from the recorded history, so the twin's own run is followed."""
    from pathlib import Path

    firmware = f"{Path(__file__).resolve().parents[1] / 'examples/controllers/rig_firmware.py'}:RigFirmware"
    p = load_params("lab-arm").with_values({"sensor.noise": 0.0})
    period, k = 0.005, 600
    t = np.arange(k) * period
    exc = 1.0 * np.sin(2 * np.pi * 0.7 * t)
    ref = np.where(t < 1.0, 0.3, 0.9)
    cfg = {"kp": 6.0, "ki": 1.5, "kd": 0.1, "gravity": 1.2, "volts_per_rad": p.sensor.volts_per_rad, "u_max": 9.0}
    res = rerun([p], ref, period=period, inputs={"excitation": exc},
                controller=lambda b: make_controller(firmware, cfg, dt=period, batch=b))
    rec = Recording("fw", t, res.command[0], res.measurement[0] / p.sensor.volts_per_rad, ref, None,
                    {"controller": firmware, "controller_config": cfg, "period": period}, inputs={"excitation": exc})
    r = compare(rec, p, CompareConfig(mode="rerun", restart=1.0)).info["restarted"]
    assert len(r["measured_start"]["windows"]) == 3
    # the smoothed state is biased where the arm accelerates hard (its velocity most: the fitted
    # start corrects the angle alone); the fitted start angle takes most of that up
    assert all(w["fit"] > 90 for w in r["measured_start"]["windows"]), r["measured_start"]
    for m, f in zip(r["measured_start"]["windows"], r["fitted_start"]["windows"]):
        assert f["fit"] > 98 and f["fit"] >= m["fit"] - 0.1, (m, f)
    bare = Recording("fw", t, rec.command, rec.angle, ref, None, rec.meta)
    with pytest.raises(ValueError, match="reads the recorded input"):
        compare(bare, p, CompareConfig(mode="rerun", restart=1.0))
