"""`srarm-twin hw run` / `hw lateness` / `emulate` from the command line: the interlock, the
override (loud and logged), the same log contract as `run`, and one-line errors."""

from __future__ import annotations

import json

import pytest

from hw_fakes import validation_stub
from srarm_twin.cli import main
from srarm_twin.experiments.experiment import RunConfig, run_experiment
from srarm_twin.logs.reader import load_run

RUN = ["hw", "run", "--daq", "twin://lab-arm", "--scenario", "step", "--preset", "lab-arm", "--duration", "0.5",
       "--no-plots", "--estop-keys", ""]


def stub_validation(path, *, passed=True, params="lab-arm", **config):
    """A validation.json as `srarm-twin validate` writes it (the fields the interlock reads)."""
    return validation_stub(path, RunConfig(scenario="step", params=params, **config), passed=passed)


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


@pytest.mark.parametrize("make, extra, match", [
    (None, [], "needs --validation FILE"),
    (lambda p: stub_validation(p, passed=False), [], "did not pass"),
    (lambda p: stub_validation(p, params="thesis-square"), [], "parameter set does not match"),
    (lambda p: stub_validation(p), ["--rate", "500"], "control rate 500 Hz is not the validated one"),
    (lambda p: stub_validation(p), ["--controller", "hw_fakes:TweakedAFIR"],
     "controller 'hw_fakes:TweakedAFIR' is not the validated one"),
    (lambda p: stub_validation(p), ["--seed", "3"], "controller config does not match"),  # AFIR's θ(0) seed
])
def test_the_interlock_refuses_with_one_line(tmp_path, capsys, make, extra, match):
    args = RUN + extra + ["--out", str(tmp_path / "run")]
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
    err = capsys.readouterr().err
    assert code == 3 and "stopped by the safety layer: safety stop at tick" in err and "soft angle limit exceeded" in err
    run = load_run(tmp_path / "run.mcap")
    kinds = list(run["/srarm/event"]["kind"])
    assert "trip" in kinds and run["/srarm/command"]["volts"][-1] == 0.0


def test_bad_daq_urls_are_one_line(tmp_path, capsys):
    for url, match in [("serail:///dev/ttyACM0", "did you mean 'serial'"),
                       ("serial:///dev/srarm-no-such-port", "cannot open '/dev/srarm-no-such-port'"),
                       ("comedi:///dev/comedi0?bogus=1", "unknown option")]:
        assert main(["hw", "run", "--daq", url, "--preset", "lab-arm", "--override-interlock",
                     "--out", str(tmp_path)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and match in err[-1], err


def test_the_noise_seed_does_not_break_the_interlock(tmp_path, capsys):
    """`--seed 3` sets the sensor noise seed (not part of the validated twin) and AFIR's θ(0)
    seed (part of the controller): validated with a config of seed 3, the run starts."""
    config = tmp_path / "afir.toml"
    config.write_text("seed = 3\n")
    v = stub_validation(tmp_path / "validation.json", controller_config=str(config))
    args = RUN + ["--seed", "3", "--config", str(config), "--validation", str(v), "--out", str(tmp_path / "run")]
    assert main(args) == 0, capsys.readouterr().err
    meta = load_run(tmp_path / "run" / "run.mcap").metadata["srarm"]
    assert meta["interlock"] == "passed" and "seed = 3" in meta["params"]


def test_a_hardware_run_names_its_plant(tmp_path, capsys):
    # no --params/--preset on a real DAQ: refused before anything is opened
    assert main(["hw", "run", "--daq", "serial:///dev/srarm-no-such-port", "--override-interlock",
                 "--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "needs --params FILE or --preset NAME" in err[0] and "cannot open" not in err[0]
    assert not (tmp_path / "a" / "run.mcap").exists()
    # a twin:// DAQ is its own plant: the step scenario's default preset would be thesis-square
    args = ["hw", "run", "--daq", "twin://lab-arm", "--scenario", "step", "--duration", "0.2", "--no-plots",
            "--estop-keys", "", "--override-interlock", "--out", str(tmp_path / "b")]
    assert main(args) == 0
    run = load_run(tmp_path / "b" / "run.mcap")
    from srarm_twin.plant.model import build_spec
    from srarm_twin.core.params import load_params

    assert run.metadata["srarm"]["preset"] == "lab-arm"
    attached = run.attachments["srarm.xml"].decode()
    assert attached == build_spec(load_params("lab-arm")).to_xml() != build_spec(load_params("thesis-square")).to_xml()


@pytest.mark.parametrize("daq", ["serial:///dev/ttyACM0", "comedi:///dev/comedi0", "nidaqmx://Dev1/ai0,ao0"])
def test_run_experiment_refuses_real_hardware(tmp_path, daq):
    with pytest.raises(ValueError, match=r"runs the twin only.*srarm-twin hw run.*run_hardware"):
        run_experiment(RunConfig(scenario="step", params="lab-arm", daq=daq, duration=0.1, out=tmp_path, plots=False))
    assert not (tmp_path / "run.mcap").exists()
    out = run_experiment(RunConfig(scenario="step", params="lab-arm", daq="twin://lab-arm", duration=0.1,
                                   out=tmp_path / "twin", plots=False))
    assert out.result.completed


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


@pytest.mark.realtime
def test_realtime_tuning_comes_last_after_the_logger_and_its_writer(tmp_path, monkeypatch):
    """SCHED_FIFO and CPU pinning are inherited by threads and processes started after them: the
    logger (its writer thread and child process), the e-stop and the DAQ come first, and no
    process is started while the tuning is in effect. The twin runs here on the software
    real-time clock, so the run lasts its 1.6 s of wall time, as a bench run does (past the
    first chunk of the log, where a writer that started its process lazily would start it)."""
    import contextlib
    import subprocess

    from hardware import OverrunPolicy, TuningReport, register_daq_scheme
    from srarm_twin.experiments import experiment, hw
    from srarm_twin.experiments.hw import HardwareOptions, run_hardware
    from srarm_twin.plant.daq import TwinDAQ, open_twin_daq

    class WallClockTwin(TwinDAQ):
        def native_clock(self, period):
            return None   # the loop brings a RealTimeClock, as for comedi's clock=software

    register_daq_scheme("rttwin", lambda url: WallClockTwin(open_twin_daq("lab-arm", 1e-3).twin, url=url.text))
    seen: dict = {"tuned": False, "spawned_while_tuned": [], "spawned_before": 0}
    real_logger, real_popen = experiment.RunLogger, subprocess.Popen

    class Logger(real_logger):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            seen["logger"] = "created before tuning" if not seen["tuned"] else "created while tuned"

        def event(self, tick, kind, reason, detail=""):
            if reason == "start":
                seen["start_event"] = not seen["tuned"]
            return super().event(tick, kind, reason, detail)

    class Popen(real_popen):
        def __init__(self, *a, **kw):
            if seen["tuned"]:
                seen["spawned_while_tuned"].append(a[0] if a else kw.get("args"))
            else:
                seen["spawned_before"] += 1
            super().__init__(*a, **kw)

    @contextlib.contextmanager
    def tuning(request):
        seen["tuned"] = True
        try:
            yield TuningReport()
        finally:
            seen["tuned"] = False

    monkeypatch.setattr(experiment, "RunLogger", Logger)
    monkeypatch.setattr(hw, "realtime_tuning", tuning)
    monkeypatch.setattr(subprocess, "Popen", Popen)
    out = run_hardware(RunConfig(scenario="step", params="lab-arm", duration=1.6, out=tmp_path, plots=False),
                       HardwareOptions(daq="rttwin://lab-arm", override_interlock=True, estop_keys=None,
                                       estop_signals=(), live=False, policy=OverrunPolicy.never(), watchdog=None))
    assert out.result.completed
    assert seen["logger"] == "created before tuning" and seen["start_event"]
    assert seen["spawned_while_tuned"] == []
    from srarm_twin.logs.runlog import default_writer_mode

    if default_writer_mode() == "process":
        assert seen["spawned_before"] >= 1     # the log writer's child exists before the tuning


def test_an_empty_validation_of_a_huge_controller_unlocks_nothing(tmp_path, capsys):
    """`validate --suite none --variants 0` ran nothing: it fails, and `hw run` refuses it."""
    out = tmp_path / "val"
    code = main(["validate", "--preset", "lab-arm", "--controller", "hw_fakes:ReturnsHuge", "--suite", "none",
                 "--variants", "0", "--workers", "1", "--no-plots", "--out", str(out)])
    printed = capsys.readouterr().out
    assert code == 1 and "FAILED (0/0 checks" in printed and "unlocks no hardware" in printed
    args = [*RUN, "--controller", "hw_fakes:ReturnsHuge", "--validation", str(out / "validation.json"),
            "--out", str(tmp_path / "run")]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "ran no checks" in err[0]
    assert not (tmp_path / "run" / "run.mcap").exists()
