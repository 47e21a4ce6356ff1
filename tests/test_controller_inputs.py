"""Recorded inputs as controller inputs (issue 18): a firmware law reads a mapped column (here a
recorded excitation) besides reference and measurement, through the one loop and `rerun`."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from controllers import make_controller
from controllers.base import check_input_names
from srarm_twin.experiments.loop import run_loop
from srarm_twin.core.params import load_params
from srarm_twin.fit.playback import PlaybackError, replay, rerun
from srarm_twin.plant.twin import Twin
from srarm_twin.plant.daq import TwinDAQ

ROOT = Path(__file__).resolve().parents[1]
FIRMWARE = f"{ROOT / 'examples/controllers/rig_firmware.py'}:RigFirmware"
PERIOD = 0.005
K = 400
PARAMS = load_params("lab-arm").with_values({"sensor.noise": 0.0})


def _excitation() -> np.ndarray:
    t = np.arange(K) * PERIOD
    return 1.5 * np.sin(2 * math.pi * 1.3 * t) + 0.8 * np.sign(np.sin(2 * math.pi * 0.4 * t))


def test_firmware_feedback_plus_excitation_is_the_law_stepped_by_hand():
    """rerun (BatchTwin, run_loop) against a hand-written loop over a Twin and the law written out."""
    cfg = {"kp": 6.0, "ki": 1.5, "kd": 0.1, "gravity": 1.2, "volts_per_rad": PARAMS.sensor.volts_per_rad, "u_max": 9.0}
    ref = np.where(np.arange(K) < 100, 0.0, 0.6)
    exc = _excitation()
    res = rerun([PARAMS], ref, period=PERIOD, controller=lambda b: make_controller(FIRMWARE, cfg, dt=PERIOD, batch=b),
                inputs={"excitation": exc})
    twin = Twin(PARAMS, control_period=PERIOD)
    vpr = PARAMS.sensor.volts_per_rad
    integral = e_prev = 0.0
    commands, angles = [], []
    for k in range(K):
        y = twin.measure()
        e = ref[k] - y / vpr
        integral += e * PERIOD
        u = 6.0 * e + 1.5 * integral + 0.1 * (e - e_prev) / PERIOD + 1.2 * math.sin(y / vpr) + exc[k]
        e_prev = e
        u = min(max(u, -9.0), 9.0)
        angles.append(twin.angle)
        twin.apply_command(u)
        twin.advance()
        commands.append(u)
    assert np.allclose(res.command[0], commands, atol=1e-9, rtol=0)
    assert np.allclose(res.angle[0], angles, atol=1e-9, rtol=0)
    assert np.ptp(res.command[0]) > 5 and np.ptp(res.angle[0]) > 0.3   # the run did something


def test_an_open_loop_firmware_rerun_is_the_replay_of_its_excitation():
    """No feedback: the rerun's angle is the open-loop replay of the excitation (the peer path)."""
    cfg = {"kp": 0.0, "ki": 0.0, "kd": 0.0, "gravity": 0.0}
    exc = _excitation()
    res = rerun([PARAMS], np.zeros(K), period=PERIOD, inputs={"excitation": exc},
                controller=lambda b: make_controller(FIRMWARE, cfg, dt=PERIOD, batch=b))
    t = np.arange(K) * PERIOD
    angle = replay([PARAMS], t, exc, q0=0.0)
    assert np.array_equal(res.command[0], exc)
    assert np.allclose(res.angle[0], angle[0], atol=1e-9, rtol=0)


def test_a_missing_input_is_an_error_that_says_where_to_map_it():
    ctl = make_controller(FIRMWARE, dt=PERIOD)
    with TwinDAQ(Twin(PARAMS, control_period=PERIOD)) as daq:
        with pytest.raises(ValueError, match=r"RigFirmware reads the recorded input\(s\) 'excitation', which the run "
                                             r"does not give \(it gives 'feedforward'\); map them"):
            run_loop(ctl, daq, daq.native_clock(PERIOD), np.zeros(10), inputs={"feedforward": np.zeros(10)})
        with pytest.raises(ValueError, match=r"recorded input 'excitation' must have one value per tick \(10\)"):
            run_loop(ctl, daq, daq.native_clock(PERIOD), np.zeros(10), inputs={"excitation": np.zeros(5)})


def test_controllers_without_inputs_never_see_them():
    pid = make_controller("pid", dt=PERIOD)          # a two-argument step
    with TwinDAQ(Twin(PARAMS, control_period=PERIOD)) as daq:
        result = run_loop(pid, daq, daq.native_clock(PERIOD), np.ones(20), inputs={"excitation": np.zeros(20)})
    assert result.completed


@pytest.mark.parametrize("names", ["excitation", ("a", "a"), ("not a name",)])
def test_declared_inputs_are_checked(names):
    cls = type("Law", (), {"inputs": names})
    with pytest.raises(TypeError, match="Law.inputs must"):
        check_input_names(cls)


def test_the_readme_shows_the_example_firmware_verbatim():
    readme = (ROOT / "README.md").read_text()
    source = (ROOT / "examples/controllers/rig_firmware.py").read_text()
    body = source[source.index("@dataclasses.dataclass"):]
    assert "\n".join("    " + line if line else "" for line in body.splitlines()) in readme


def test_compare_reruns_a_recorded_excitation_with_the_firmware_from_the_command_line(tmp_path, capsys):
    """A synthetic rig recording (firmware feedback + excitation; the angle as its 12-bit sensor read it) as CSV; `compare --mode rerun`
    with the firmware file and the mapped excitation reproduces it; without the mapping, one line, exit 2."""
    import json

    from srarm_twin.cli import main

    cfg = {"kp": 6.0, "ki": 1.5, "kd": 0.1, "gravity": 1.2, "volts_per_rad": PARAMS.sensor.volts_per_rad}
    ref = np.where(np.arange(K) < 100, 0.0, 0.6)
    exc = _excitation()
    res = rerun([PARAMS], ref, period=PERIOD, controller=lambda b: make_controller(FIRMWARE, cfg, dt=PERIOD, batch=b),
                inputs={"excitation": exc})
    rows = ["t,u,q,r,exc"] + [",".join(repr(float(x)) for x in row)
                              for row in zip(res.time, res.command[0], res.measurement[0] / PARAMS.sensor.volts_per_rad, ref, exc)]
    (tmp_path / "rig.csv").write_text("\n".join(rows) + "\n")
    (tmp_path / "map.toml").write_text('time = "t"\ncommand = "u"\nangle = "q"\nreference = "r"\n')
    (tmp_path / "params.toml").write_text(PARAMS.to_toml())
    (tmp_path / "fw.toml").write_text("".join(f"{k} = {v!r}\n" for k, v in cfg.items()))
    argv = ["compare", str(tmp_path / "rig.csv"), "--mapping", str(tmp_path / "map.toml"), "--params",
            str(tmp_path / "params.toml"), "--controller", FIRMWARE, "--config", str(tmp_path / "fw.toml"),
            "--out", str(tmp_path / "cmp"), "--no-plots"]
    assert main(argv) == 2
    assert "RigFirmware reads the recorded input(s) 'excitation'" in capsys.readouterr().err
    assert main([*argv, "--input", "excitation=exc"]) == 0
    report = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    assert report["metrics"]["angle"]["fit"] == pytest.approx(100.0, abs=1e-6)
    assert report["metrics"]["command"]["fit"] == pytest.approx(100.0, abs=1e-6)


def test_the_example_rig_holds_a_step_under_its_firmware():
    """examples/rigs/pwm-encoder-rig.toml under the example firmware at 200 Hz: the arm reaches a
    0.8 rad step and sits within 1 % of it over the last 0.5 s (drive, encoder and law of one sign)."""
    rig = load_params(ROOT / "examples/rigs/pwm-encoder-rig.toml")
    g = rig.link.gravity_moment * rig.sim.gravity          # N·m at 90°; in command volts below
    volts_per_nm = 10.0 * rig.motor.resistance / (rig.amplifier.supply * rig.motor.kt * rig.gear.ratio)
    cfg = {"kp": 20.0, "ki": 10.0, "kd": 0.5, "gravity": g * volts_per_nm}
    ref = np.where(np.arange(800) < 40, 0.0, 0.8)
    res = rerun([rig], ref, period=PERIOD, inputs={"excitation": np.zeros(800)},
                controller=lambda b: make_controller(FIRMWARE, cfg, dt=PERIOD, batch=b))
    assert abs(res.angle[0, -100:].mean() - 0.8) < 0.008
    assert np.abs(res.command[0]).max() <= 10.0
