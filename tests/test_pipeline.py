"""One experiment pipeline serves `run` and `hw run` (experiments.experiment.run_pipeline).

A bench run on the twin's own DAQ (twin://lab-arm, the supervisor's limits off so that it
only clamps, as the twin's stage does) logs the same volts bit for bit and writes the same
figures as a twin run of the same config; what the bench adds is only its guard's."""

from __future__ import annotations

import ast
import dataclasses
import json
from pathlib import Path

import numpy as np

from hardware import OverrunPolicy

from srarm_twin.experiments.experiment import RunConfig, run_experiment
from srarm_twin.experiments.hw import HardwareOptions, run_hardware
from srarm_twin.logs.reader import load_run

ROOT = Path(__file__).resolve().parents[1]


def _imports(module: Path) -> set[str]:
    tree = ast.parse(module.read_text())
    return {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module} | \
        {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}


def test_the_twin_pipeline_does_not_import_the_bench() -> None:
    experiments = ROOT / "srarm_twin" / "experiments"
    assert "srarm_twin.experiments.hw" not in _imports(experiments / "experiment.py")
    assert "srarm_twin.experiments.experiment" in _imports(experiments / "hw.py")


def test_hw_run_on_the_twin_is_the_twin_run_plus_the_guard(tmp_path: Path, capsys) -> None:
    config = RunConfig(scenario="square", params="lab-arm", daq="twin://lab-arm", duration=1.5, out=tmp_path / "twin",
                       plots=False, command_line="test")
    twin = run_experiment(config)
    bench = run_hardware(dataclasses.replace(config, out=tmp_path / "bench"),
                         HardwareOptions(daq="twin://lab-arm", override_interlock=True, slew=None, soft_limits=None,
                                         stuck_ticks=None, max_rate=None, watchdog=None, max_loss_rate=None,
                                         policy=OverrunPolicy.never(), estop_keys=None, estop_signals=(),
                                         live=False))
    capsys.readouterr()
    a, b = load_run(twin.log_path), load_run(bench.log_path)
    for topic in ("/srarm/reference", "/srarm/measurement", "/srarm/command"):
        assert np.array_equal(a[topic]["volts"], b[topic]["volts"]), topic
    assert twin.summary.figures == bench.summary.figures and twin.summary.stop == bench.summary.stop
    assert twin.hardware is None and bench.hardware.interlock == "OVERRIDDEN"
    assert bench.hardware.supervisor.clamped == twin.summary.safety.clamped
    on_disk = {name: json.loads((tmp_path / name / "summary.json").read_text()) for name in ("twin", "bench")}
    assert set(on_disk["bench"]) - set(on_disk["twin"]) == {"hardware"}
    assert {k: v for k, v in on_disk["bench"].items() if k not in ("hardware", "safety", "wall_time")} == \
        {k: v for k, v in on_disk["twin"].items() if k not in ("safety", "wall_time")}
    meta = load_run(bench.log_path, topics=[]).metadata["srarm"]
    assert meta["interlock"] == "OVERRIDDEN" and json.loads(meta["hardware"])["limits_off"]
