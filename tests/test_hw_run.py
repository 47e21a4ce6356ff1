"""`srarm-twin hw run` / `hw lateness` / `emulate` from the command line: the interlock, the
override (loud and logged), the same log contract as `run`, and one-line errors."""

from __future__ import annotations

import json

import pytest

from srarm_twin.cli import main
from srarm_twin.experiment import RunConfig, prepare
from srarm_twin.reader import load_run

RUN = ["hw", "run", "--daq", "twin://lab-arm", "--scenario", "step", "--preset", "lab-arm", "--duration", "0.5",
       "--no-plots", "--estop-keys", ""]


def stub_validation(path, *, passed=True, params="lab-arm"):
    """A validation.json as `srarm-twin validate` writes it (the fields the interlock reads)."""
    from srarm_twin.interlock import config_hash, full_controller_toml, full_params_toml

    prep = prepare(RunConfig(scenario="step", params=params))
    path.write_text(json.dumps({
        "passed": passed, "failed": [] if passed else ["steady_state_error"],
        "controller": {"name": prep.controller_name}, "params": {"name": prep.params.name},
        "hashes": {"controller_config": config_hash(full_controller_toml(prep.controller_name,
                                                                         prep.controller.config_toml())),
                   "params": config_hash(full_params_toml(prep.params.to_toml()))}}))
    return path


def test_override_runs_loudly_and_is_recorded_in_the_log(tmp_path, capsys):
    assert main(RUN + ["--out", str(tmp_path), "--override-interlock"]) == 0
    captured = capsys.readouterr()
    assert "WARNING: --override-interlock" in captured.err and "interlock OVERRIDDEN" in captured.out
    run = load_run(tmp_path / "run.mcap")
    meta = run.metadata["srarm"]
    assert meta["interlock"] == "OVERRIDDEN"
    hw = json.loads(meta["hardware"])
    assert hw["interlock"]["status"] == "OVERRIDDEN" and hw["limits"]["slew"] == 50.0
    # the same log contract as `run`: every topic once per tick, metadata with params and config
    n = len(run["/srarm/measurement"]["volts"])
    assert n == 500 and len(run["/srarm/command"]["volts"]) == n + 1   # + the 0 V at the stop
    assert "params" in meta and "controller_config" in meta
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["hardware"]["interlock"] == "OVERRIDDEN" and summary["stop"]["reason"] == "completed"


def test_a_passing_matching_validation_lets_the_run_start(tmp_path, capsys):
    v = stub_validation(tmp_path / "validation.json")
    assert main(RUN + ["--out", str(tmp_path / "run"), "--validation", str(v)]) == 0
    assert "interlock passed" in capsys.readouterr().out
    assert load_run(tmp_path / "run" / "run.mcap").metadata["srarm"]["interlock"] == "passed"


@pytest.mark.parametrize("make, match", [
    (None, "needs --validation FILE"),
    (lambda p: stub_validation(p, passed=False), "did not pass"),
    (lambda p: stub_validation(p, params="thesis-square"), "parameter set does not match"),
])
def test_the_interlock_refuses_with_one_line(tmp_path, capsys, make, match):
    args = RUN + ["--out", str(tmp_path / "run")]
    if make is not None:
        args += ["--validation", str(make(tmp_path / "validation.json"))]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("srarm-twin hw: error: ") and match in err[0]
    assert not (tmp_path / "run" / "run.mcap").exists()


def test_soft_limits_stop_the_run_and_say_so(tmp_path, capsys):
    code = main(["hw", "run", "--daq", "twin://lab-arm", "--scenario", "step", "--preset", "lab-arm",
                 "--duration", "3", "--no-plots", "--estop-keys", "", "--override-interlock",
                 "--soft-limits=-1,1", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 1 and "STOPPED: safety stop at tick" in out and "soft angle limit exceeded" in out
    run = load_run(tmp_path / "run.mcap")
    kinds = list(run["/srarm/event"]["kind"])
    assert "trip" in kinds and run["/srarm/command"]["volts"][-1] == 0.0


def test_bad_daq_urls_are_one_line(tmp_path, capsys):
    for url, match in [("serail:///dev/ttyACM0", "did you mean 'serial'"),
                       ("serial:///dev/srarm-no-such-port", "cannot open '/dev/srarm-no-such-port'"),
                       ("comedi:///dev/comedi0?bogus=1", "unknown option")]:
        assert main(["hw", "run", "--daq", url, "--override-interlock", "--out", str(tmp_path)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and match in err[-1], err


def test_lateness_command_prints_its_figures(capsys):
    assert main(["hw", "lateness", "--seconds", "0.05", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert {"lateness_p50_us", "lateness_p99_us", "lateness_max_us", "missed"} <= set(result)
    assert main(["hw", "lateness", "--seconds", "0.05"]) == 0
    assert "lateness p50" in capsys.readouterr().out


def test_emulate_refuses_a_misspelt_fault(capsys):
    assert main(["emulate", "--faults", "flpi=0.1"]) == 2
    assert "did you mean 'flip'" in capsys.readouterr().err


def test_help_explains_every_option(capsys):
    for cmd in (["hw", "run"], ["hw", "lateness"], ["emulate"]):
        with pytest.raises(SystemExit):
            main(cmd + ["--help"])
        text = capsys.readouterr().out
        assert "--" in text and "help" in text
