"""Everything needed to rerun an experiment is in its log: metadata, attachment, `srarm-twin rerun`."""

from __future__ import annotations

import datetime as dt
import json
import socket

import mujoco
import numpy as np
import pytest

from controllers import AFIRConfig
from srarm_twin.cli import main
from srarm_twin.experiments.experiment import RunConfig, rerun_config, run_experiment
from srarm_twin.plant.model import build_spec
from srarm_twin.core.params import TwinParams, load_params
from srarm_twin.logs.reader import LogError, load_run
from srarm_twin.logs.runlog import RunLogger


@pytest.fixture(scope="module")
def original(tmp_path_factory):
    # lab-arm: sensor noise, 12-bit converters; seed 5 feeds both θ(0) and the noise
    out = tmp_path_factory.mktemp("orig")
    run_experiment(RunConfig(scenario="sampled-sine", params="lab-arm", duration=1.5, seed=5, out=out, plots=False,
                             command_line="srarm-twin run --scenario sampled-sine --seed 5"))
    return out / "run.mcap"


def test_metadata_holds_the_whole_experiment(original):
    run = load_run(original)
    meta = run.metadata["srarm"]
    params = TwinParams.from_toml(meta["params"])
    assert params == load_params("lab-arm").with_values({"sensor.seed": 5}) and meta["preset"] == "lab-arm"
    config = AFIRConfig.from_toml(meta["controller_config"])
    assert meta["controller"] == "afir" and config.seed == 5 and config.eps == 1e-9
    scenario = json.loads(meta["scenario"])
    assert scenario["name"] == "sampled-sine" and scenario["signal"]["hold"] == 2.0
    assert float(meta["rate"]) == 1000.0 and meta["ticks"] == "1500"
    assert meta["command_line"] == "srarm-twin run --scenario sampled-sine --seed 5"
    assert meta["host"] == socket.gethostname() and meta["mujoco"] == mujoco.__version__
    started = dt.datetime.fromisoformat(meta["start_time"])
    assert started.tzinfo is not None and abs((dt.datetime.now(dt.timezone.utc) - started).days) < 1
    assert {"version", "numpy", "python", "daq", "run_config"} <= set(meta)
    # the compiled MJCF rides along and builds the same model
    xml = run.attachments["srarm.xml"].decode()
    assert xml == build_spec(params).to_xml()
    model = mujoco.MjModel.from_xml_string(xml)
    assert model.body("link") is not None and model.nu == 1


def test_rerun_from_the_log_alone_reproduces_every_command_bit_for_bit(original, tmp_path, capsys):
    out = tmp_path / "again"
    assert main(["rerun", str(original), "--out", str(out), "--no-plots", "--check"]) == 0
    printed = capsys.readouterr().out
    assert "identical to the original's, bit for bit" in printed
    a = load_run(original)
    b = load_run(out / "run.mcap")
    for topic in ("/srarm/command", "/srarm/measurement", "/srarm/reference"):
        assert a[topic]["volts"].tobytes() == b[topic]["volts"].tobytes(), topic
    assert a["/srarm/controller"]["weights"].tobytes() == b["/srarm/controller"]["weights"].tobytes()
    assert np.ptp(a["/srarm/measurement"]["volts"]) > 0
    # the inputs were written out for people to read, and the rerun logs the same experiment
    assert (out / "params.toml").read_text() == a.metadata["srarm"]["params"]
    assert (out / "controller.toml").is_file() and (out / "scenario.toml").is_file()
    for key in ("params", "controller_config", "scenario", "ticks", "rate"):
        assert b.metadata["srarm"][key] == a.metadata["srarm"][key], key


def test_rerun_with_other_parameters_and_errors(original, tmp_path, capsys):
    cfg = rerun_config(original, tmp_path / "p", params="thesis-square", plots=False)
    assert cfg.params == "thesis-square" and cfg.duration == 1.5 and cfg.rate == 1000.0
    bare = tmp_path / "bare.mcap"
    with RunLogger(bare, period=1e-3, writer="inline") as log:
        log.record(0, 0.0, 0.0, 0.0, {"error": 0.0}, None)
        log.stopped(1, "completed", "")
    with pytest.raises(LogError, match="no 'srarm' metadata record"):
        rerun_config(bare, tmp_path / "x")
    assert main(["rerun", str(bare), "--out", str(tmp_path / "y")]) == 2
    assert "cannot be rerun" in capsys.readouterr().err
    assert main(["rerun", str(original), "--out", str(original.parent)]) == 2
    assert "original run's folder" in capsys.readouterr().err
