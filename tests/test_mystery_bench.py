"""The mystery bench `twin://mystery`: lab-arm with MYSTERY_NAMES moved by half to all of their
validation spreads (drawn from the seed), everything else the preset's; behind the DAQ seam it
tells what a real bench tells (no ground truth, no parameters), and `hw run` on it needs the
plant named, as on any bench."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hardware import DAQError, open_daq
from srarm_twin.cli import main
from srarm_twin.experiments.mystery import MYSTERY_NAMES, mystery_params, mystery_values
from srarm_twin.core.params import TwinParams, load_params
from srarm_twin.logs.reader import load_run
from srarm_twin.plant.twin import Twin
from srarm_twin.validate.spreads import default_spreads


def test_values_move_within_the_validation_spreads_and_follow_the_seed() -> None:
    base, spreads = load_params("lab-arm"), default_spreads()
    draws = [mystery_values(seed) for seed in range(20)]
    for values in draws:
        assert set(values) == set(MYSTERY_NAMES)
        for name, v in values.items():
            d = abs(v / base.value(name) - 1)
            assert 0.5 * spreads[name].width - 1e-12 <= d <= spreads[name].width + 1e-12, (name, d)
    assert draws[0] == mystery_values(0)                                 # deterministic
    assert len({tuple(sorted(v.items())) for v in draws}) == len(draws)  # and the seed matters
    for name in MYSTERY_NAMES:                                           # both directions occur
        assert {np.sign(v[name] - base.value(name)) for v in draws} == {-1.0, 1.0}


def test_the_arm_is_lab_arm_but_for_the_mystery_names() -> None:
    base, arm = load_params("lab-arm"), mystery_params(3)
    assert arm.name == "mystery" and not arm.sources and not arm.description
    for name in base.field_names():
        if name in MYSTERY_NAMES:
            assert arm.value(name) == mystery_values(3)[name]
        elif name not in ("name", "description", "sources"):
            assert arm.value(name) == base.value(name), name


def test_the_daq_is_that_arm_and_tells_no_more_than_a_bench() -> None:
    with open_daq("twin://mystery?seed=3") as daq:
        clock = daq.native_clock(1e-3)
        assert daq.ground_truth() is None
        assert dict(daq.metadata()) == {"url": "twin://mystery?seed=3", "type": "MysteryDAQ"}
        twin = Twin(mystery_params(3), control_period=1e-3)
        for k in range(300):                                            # same readings as that twin
            u = 2.0 if k > 10 else 0.0
            daq.write(u)
            twin.apply_command(u)
            clock.tick()
            twin.advance()
            assert daq.read() == twin.measure()


def test_hw_run_on_the_mystery_bench_needs_the_plant_named_and_logs_no_truth(tmp_path, capsys) -> None:
    args = ["hw", "run", "--daq", "twin://mystery", "--scenario", "step", "--duration", "0.3", "--no-plots",
            "--estop-keys", "", "--override-interlock", "--out", str(tmp_path)]
    assert main(args) == 2
    assert "needs --params FILE or --preset NAME" in capsys.readouterr().err
    assert main(args + ["--preset", "lab-arm"]) == 0
    run = load_run(tmp_path / "run.mcap")
    assert "/srarm/twin" not in run.topics
    meta = run.metadata["srarm"]
    assert TwinParams.from_toml(meta["params"]) == load_params("lab-arm")   # the plant named, not the truth
    assert all(repr(v) not in json.dumps(meta) for v in mystery_values(0).values())


def test_a_bad_seed_says_what_was_expected() -> None:
    with pytest.raises(DAQError, match=r"option seed must be an integer, got 'x'"):
        open_daq("twin://mystery?seed=x")
    with pytest.raises(DAQError, match=r"option seed must be a whole number >= 0, got -1"):
        open_daq("twin://mystery?seed=-1")


def test_emulate_mystery_serves_the_mystery_arm(monkeypatch, capsys) -> None:
    from srarm_twin.cli import cmd_emulate

    seen = {}

    class Captured(cmd_emulate.Emulator):
        def __init__(self, params, **kw):
            seen["params"] = params
            super().__init__(params, **kw)

    monkeypatch.setattr(cmd_emulate, "Emulator", Captured)
    assert main(["emulate", "--mystery", "2", "--duration", "0.05"]) == 0
    assert seen["params"] == mystery_params(2)
    assert "emulate: mystery at 1000 Hz" in capsys.readouterr().err
