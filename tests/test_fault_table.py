"""Issue 14's fault table as tests: each fault class a hostile or clumsy user can throw, driven
through the real command line (`srarm_twin.cli.main`), on the twin or on the emulator (the
twin behind a pty speaking the serial bridge's protocol). Each asserts the message (one line),
the exit code, the output at 0 V where hardware is involved, and what was (not) written.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from controllers import OpenLoopController
from hardware.faults import FaultSpec
from srarm_twin.cli import main
from hw_fakes import keep_frames
from srarm_twin.plant.emulator import Emulator
from srarm_twin.experiments.experiment import RunConfig, run_experiment
from srarm_twin.experiments.hw import HardwareOptions, run_hardware
from srarm_twin.logs.outputs import OutputExists
from srarm_twin.core.params import load_params
from srarm_twin.logs.reader import load_run

LAB = load_params("lab-arm")
REPO = Path(__file__).resolve().parents[1]


def one_error_line(capsys, command: str = "hw") -> str:
    """The single stderr line of a refused command (asserted to be one, of the CLI's form)."""
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith(f"srarm-twin {command}: error: "), err
    return err[0]


def untouched(emu: Emulator) -> None:
    """The emulated device never started and its DAC sits at 0 V (nothing reached it to move)."""
    assert not emu.device.started and emu.device.output == 0.0 and emu.twin.data.ctrl[0] == 0.0, emu.report()


# --- interlock, soft limits, output folders, input sizes

# ---- the interlock end to end: real `validate` records, `hw run` on the emulator

@pytest.fixture(scope="module")
def validations(tmp_path_factory):
    """Real validation records: an empty one (no suite, no variants; it fails), one of the step
    scenario for 20 s with MIN_VARIANTS variants (it passes: on lab-arm, calibrated to the
    thesis's bench, the weights need ~20 s to hold the step within 0.15 V), and the empty one
    hand-edited to say it passed."""
    root = tmp_path_factory.mktemp("validations")
    quick = ["--preset", "lab-arm", "--workers", "1", "--no-plots"]
    assert main(["validate", *quick, "--suite", "none", "--variants", "0", "--out", str(root / "empty")]) == 1
    assert main(["validate", *quick, "--suite", "step", "--duration", "20", "--variants", "64",
                 "--sweep-scenario", "step", "--sweep-duration", "0.5", "--out", str(root / "step5")]) == 0
    edited = root / "edited"
    edited.mkdir()
    record = json.loads((root / "empty" / "validation.json").read_text())
    assert record["passed"] is False
    record["passed"] = True
    (edited / "validation.json").write_text(json.dumps(record))
    return {name: root / name / "validation.json" for name in ("empty", "step5", "edited")}


@pytest.mark.parametrize("which, duration, reason", [
    ("empty", "5", "ran no checks (an empty suite and no variants)"),
    ("step5", "25", "ran scenario 'step' for 20 s, this run is 25 s"),
    ("edited", "5", "was edited after `srarm-twin validate` wrote it"),
])
def test_the_interlock_refuses_on_the_emulator_with_one_line_nothing_written_and_the_device_at_0v(
        validations, tmp_path, capsys, which, duration, reason):
    capsys.readouterr()
    out = tmp_path / "run"
    with Emulator(LAB) as emu:
        emu.start()
        code = main(["hw", "run", "--daq", emu.url, "--preset", "lab-arm", "--scenario", "step",
                     "--duration", duration, "--no-plots", "--estop-keys", "", "--validation",
                     str(validations[which]), "--out", str(out)])
        line = one_error_line(capsys)
        assert code == 2 and reason in line, line
        assert not out.exists()
        untouched(emu)
        assert emu.stats.rx_bytes == 0     # not even opened: the interlock comes before the DAQ


def test_the_passing_validation_unlocks_the_run_it_covers(validations, tmp_path, capsys):
    """The control for the rows above: the same record, a run it covers (step, 5 s), starts."""
    code = main(["hw", "run", "--daq", "twin://lab-arm", "--preset", "lab-arm", "--scenario", "step",
                 "--duration", "5", "--no-plots", "--estop-keys", "", "--validation", str(validations["step5"]),
                 "--out", str(tmp_path / "run")])
    assert code == 0, capsys.readouterr().err
    assert load_run(tmp_path / "run" / "run.mcap", topics=[]).metadata["srarm"]["interlock"] == "passed"


# ---- soft limits and supervisor limits

HW_TWIN = ["hw", "run", "--daq", "twin://lab-arm", "--preset", "lab-arm", "--no-plots", "--estop-keys", "",
           "--override-interlock"]


def test_default_soft_limits_come_from_the_hard_stops_and_are_validations_own(validations, tmp_path, capsys):
    """Without --soft-limits a controller slamming the rail is stopped 10 % short of lab-arm's ±3 rad
    stops: 0.9 · 3 rad · 10/π V/rad = 8.594 V, the soft limits its validation checks."""
    expected = 0.9 * 3.0 * 10.0 / math.pi
    code = main([*HW_TWIN, "--controller", "hw_fakes:ReturnsRail", "--scenario", "step", "--duration", "5",
                 "--out", str(tmp_path)])
    out = capsys.readouterr().err
    assert code == 3 and "soft angle limit exceeded" in out and "output commanded to 0 V" in out
    run = load_run(tmp_path / "run.mcap")
    limits = json.loads(run.metadata["srarm"]["hardware"])["limits"]["soft_limits"]
    assert limits == pytest.approx([-expected, expected], rel=1e-12)
    validated = json.loads(validations["step5"].read_text())["limits"]["soft"]
    assert [v * 10.0 / math.pi for v in validated] == pytest.approx(limits, rel=1e-12)
    tripped_at = float(re.search(r"soft angle limit exceeded \(read ([-\d.]+) V", out).group(1))
    assert abs(tripped_at) > expected >= abs(run["/srarm/measurement"]["volts"]).max()  # the first reading past it
    assert run["/srarm/command"]["volts"][-1] == 0.0


@pytest.mark.parametrize("form", [["--soft-limits", "-8,8"], ["--soft-limits=-8,8"]])
def test_negative_soft_limits_parse_in_both_forms(tmp_path, capsys, form):
    code = main([*HW_TWIN, "--controller", "hw_fakes:ReturnsRail", "--scenario", "step", "--duration", "5",
                 *form, "--out", str(tmp_path)])
    out = capsys.readouterr().err
    assert code == 3 and "limits [-8, 8] V" in out
    assert load_run(tmp_path / "run.mcap")["/srarm/command"]["volts"][-1] == 0.0


def test_soft_limits_past_the_hard_stops_are_refused_before_anything_is_written(tmp_path, capsys):
    code = main([*HW_TWIN, "--scenario", "step", "--duration", "1", "--soft-limits", "-12,12",
                 "--out", str(tmp_path / "run")])
    line = one_error_line(capsys)
    assert code == 2 and "must lie inside the hard stops of lab-arm" in line and "9.549" in line
    assert not (tmp_path / "run").exists()


def test_off_turns_off_any_limit_and_all_off_is_loud_and_logged(tmp_path, capsys):
    assert main([*HW_TWIN, "--scenario", "step", "--duration", "0.5", "--max-miss-rate", "off",
                 "--out", str(tmp_path / "one")]) == 0
    err = capsys.readouterr().err
    assert "every safety supervisor limit is off" not in err
    hw = json.loads(load_run(tmp_path / "one" / "run.mcap", topics=[]).metadata["srarm"]["hardware"])
    assert hw["policy"]["max_rate"] is None and hw["limits_off"] == [] and hw["warnings"] == []
    every = ["--slew", "off", "--soft-limits", "off", "--stuck-ticks", "none", "--max-rate", "off",
             "--watchdog", "off", "--max-consecutive-misses", "off", "--max-miss-rate", "off", "--max-loss-rate", "off"]
    assert main([*HW_TWIN, "--scenario", "step", "--duration", "0.5", *every, "--out", str(tmp_path / "all")]) == 0
    assert "WARNING: every safety supervisor limit is off" in capsys.readouterr().err
    hw = json.loads(load_run(tmp_path / "all" / "run.mcap", topics=[]).metadata["srarm"]["hardware"])
    assert hw["warnings"] and "every safety supervisor limit is off" in hw["warnings"][0]
    assert hw["limits"]["slew"] is None and hw["limits"]["soft_limits"] is None


# ---- output folders

def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_an_earlier_run_is_never_overwritten_silently(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["run", "--scenario", "step", "--preset", "lab-arm", "--duration", "0.3", "--no-plots", "--out", str(out)]
    assert main(args) == 0
    before = snapshot(out)
    capsys.readouterr()
    assert main(args) == 2
    line = one_error_line(capsys, "run")
    assert f"--out {out} exists and is not empty; pass --force" in line
    assert snapshot(out) == before
    assert main([*args, "--force", "--duration", "0.2"]) == 0      # asked: overwritten
    assert len(load_run(out / "run.mcap")["/srarm/measurement"]["volts"]) == 200


@pytest.mark.realtime
def test_a_hardware_log_is_never_overwritten_even_with_force(tmp_path, capsys):
    """A recording made on the (emulated) bench: `hw run --force` and `run --force` into its
    folder each write to the next numbered folder and say so; the recording stays byte for byte."""
    out = tmp_path / "bench"
    with Emulator(LAB) as emu:
        emu.start()
        assert main(["hw", "run", "--daq", f"{emu.url}?watchdog_ms=500", "--preset", "lab-arm", "--scenario", "step",
                     "--duration", "0.3", "--no-plots", "--estop-keys", "", "--override-interlock", "--watchdog",
                     "0.5", "--max-consecutive-misses", "off", "--max-miss-rate", "off", "--out", str(out)]) == 0
    assert load_run(out / "run.mcap", topics=[]).metadata["srarm"]["daq"].startswith("serial://")
    recording = snapshot(out)
    capsys.readouterr()
    assert main([*HW_TWIN, "--scenario", "step", "--duration", "0.2", "--out", str(out)]) == 2
    assert "exists and is not empty" in one_error_line(capsys)
    assert main([*HW_TWIN, "--scenario", "step", "--duration", "0.2", "--force", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert f"holds a hardware log (run.mcap), which is never overwritten; writing to {out}-2 instead" in printed
    assert main(["run", "--scenario", "step", "--preset", "lab-arm", "--duration", "0.2", "--no-plots", "--force",
                 "--out", str(out)]) == 0
    assert f"writing to {out}-3 instead" in capsys.readouterr().out
    assert (tmp_path / "bench-2" / "run.mcap").is_file() and (tmp_path / "bench-3" / "run.mcap").is_file()
    # and the library under the CLI refuses too
    for run in (lambda: run_experiment(RunConfig(scenario="step", params="lab-arm", duration=0.2, out=out,
                                                 plots=False)),
                lambda: run_hardware(RunConfig(scenario="step", params="lab-arm", duration=0.2, out=out, plots=False),
                                     HardwareOptions(daq="twin://lab-arm", override_interlock=True, live=False,
                                                     estop_keys=None, estop_signals=()))):
        with pytest.raises(OutputExists, match="is a hardware log, which is never overwritten"):
            run()
    assert snapshot(out) == recording


def test_a_log_that_cannot_be_read_counts_as_a_hardware_log_and_is_kept(tmp_path, capsys):
    """A cut twin log still names its DAQ (twin://, overwritable); an .mcap whose metadata cannot
    be read at all might be a recording: --force keeps it and writes beside it."""
    twin = tmp_path / "twin"
    assert main(["run", "--scenario", "step", "--preset", "lab-arm", "--duration", "2", "--no-plots",
                 "--out", str(twin)]) == 0
    data = (twin / "run.mcap").read_bytes()
    (twin / "run.mcap").write_bytes(data[: len(data) // 2])           # killed mid-run: no summary
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "run.mcap").write_bytes(b"\x89MCAP0\r\n garbage")
    capsys.readouterr()
    base = ["run", "--scenario", "step", "--preset", "lab-arm", "--duration", "0.2", "--no-plots", "--force"]
    assert main([*base, "--out", str(twin)]) == 0 and "never overwritten" not in capsys.readouterr().out
    assert main([*base, "--out", str(junk)]) == 0
    assert f"{junk} holds a hardware log (run.mcap)" in capsys.readouterr().out
    assert (junk / "run.mcap").read_bytes() == b"\x89MCAP0\r\n garbage" and (tmp_path / "junk-2" / "run.mcap").is_file()


@pytest.mark.parametrize("command, option", [
    (["validate", "--suite", "step", "--variants", "0", "--out", "{dir}"], "--out"),
    (["compare", "rec.csv", "--preset", "lab-arm", "--out", "{dir}"], "--out"),
    (["thesis", "--out", "{dir}"], "--out"),
    (["demo", "--out", "{dir}"], "--out"),
    (["rerun", "{log}", "--out", "{dir}"], "--out"),
    (["export", "{log}", "--csv", "{dir}"], "--csv"),
    (["render", "{log}", "--keyframes", "{dir}"], "--keyframes"),
    (["render", "{log}", "-o", "{file}"], "--output"),
    (["calibrate", "{log}", "--preset", "lab-arm", "--fit", "joint.damping", "--out", "{file}"], "--out"),
])
def test_every_command_that_writes_refuses_an_existing_output(tmp_path, capsys, command, option):
    log_dir = tmp_path / "log"
    assert main(["run", "--scenario", "step", "--preset", "lab-arm", "--duration", "0.2", "--no-plots",
                 "--out", str(log_dir)]) == 0
    target = tmp_path / "earlier"
    target.mkdir()
    (target / "keep.txt").write_text("an earlier result\n")
    file = tmp_path / "earlier.out"
    file.write_text("an earlier result\n")
    args = [a.format(dir=target, file=file, log=log_dir / "run.mcap") for a in command]
    capsys.readouterr()
    assert main(args) == 2
    line = one_error_line(capsys, args[0])
    assert f"{option} {file if '{file}' in command else target} exists" in line and "--force" in line
    assert (target / "keep.txt").read_text() == file.read_text() == "an earlier result\n"
    assert sorted(p.name for p in target.iterdir()) == ["keep.txt"]


def test_make_demo_runs_twice_because_it_passes_force():
    demo = [line for line in (REPO / "Makefile").read_text().splitlines() if "srarm_twin demo" in line]
    assert demo and all("--force" in line.split() for line in demo), demo


# ---- input sizes

@pytest.fixture
def inputs(tmp_path):
    """Hostile input files: a 1e8-tap AFIR config, a 1e6 V scenario, an empty and a binary params file."""
    files = {"taps": tmp_path / "taps.toml", "amplitude": tmp_path / "huge.toml", "empty": tmp_path / "empty.toml",
             "binary": tmp_path / "binary.toml"}
    files["taps"].write_text("taps = 100000000\n")
    files["amplitude"].write_text('kind = "step"\namplitude = 1e6\nduration = 2\n')
    files["empty"].write_text("# nothing yet\n")
    files["binary"].write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR" + bytes(range(256)))
    return files


SIZE_FAULTS = [
    (["--config", "{taps}"], "AFIRConfig.taps must be an integer in 1..1000, got 100000000"),
    (["--rate", "inf"], "--rate must be a number of Hz in (0, 100000] (100 kHz), got inf"),
    (["--rate", "1e9"], "--rate must be a number of Hz in (0, 100000] (100 kHz), got 1000000000.0"),
    (["--duration", "inf"], "--duration must be a number of seconds in (0, 86400] (24 h), got inf"),
    (["--duration", "1e12"], "--duration must be a number of seconds in (0, 86400] (24 h), got 1000000000000.0"),
    (["--rate", "100000", "--duration", "86400"], "would be 8.64e+09 ticks; the limit is 8.64e+07"),
    (["--scenario", "{amplitude}"], "reaches 1e+06 V; a reference must stay within the sensor's and the DAQ's "
                                    "range of lab-arm, ±10 V"),
    (["--params", "{empty}"], "is empty: it would mean the built-in defaults"),
    (["--params", "{binary}"], "parameter file '{binary}' is not UTF-8 text (a binary file?): byte 0 is 0x89"),
]


def _with_plant(extra: list[str]) -> list[str]:
    return extra if "--params" in extra else ["--preset", "lab-arm", *extra]


@pytest.mark.parametrize("extra, message", SIZE_FAULTS)
def test_sizes_that_would_exhaust_the_machine_are_refused_on_the_twin(tmp_path, capsys, inputs, extra, message):
    args = [a.format(**inputs) for a in ["run", "--scenario", "step", *_with_plant(extra), "--no-plots",
                                          "--out", str(tmp_path / "run")]]
    assert main(args) == 2
    line = one_error_line(capsys, "run")
    assert message.format(**inputs) in line, line
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("extra, message", SIZE_FAULTS)
def test_sizes_that_would_exhaust_the_machine_are_refused_before_the_bench_moves(tmp_path, capsys, inputs,
                                                                                  extra, message):
    with Emulator(LAB) as emu:
        emu.start()
        args = [a.format(**inputs) for a in ["hw", "run", "--daq", emu.url, "--scenario", "step", *_with_plant(extra),
                                              "--no-plots", "--estop-keys", "", "--override-interlock",
                                              "--out", str(tmp_path / "run")]]
        assert main(args) == 2
        line = one_error_line(capsys)
        assert message.format(**inputs) in line, line
        untouched(emu)
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("args, message", [
    (["validate", "--rate", "inf"], "rate must be a number of Hz in (0, 100000] (100 kHz), got inf"),
    (["validate", "--sweep-duration", "1e12"], "sweep_duration must be a number of seconds in (0, 86400]"),
    (["validate", "--rate", "100000", "--sweep-duration", "3600"], "would be 3.6e+08 ticks; the limit is 8.64e+07"),
    (["validate", "--variants", "1000000"], "variants must be at most 4096"),
    (["hw", "lateness", "--seconds", "inf"], "--seconds must be a number of seconds in (0, 86400] (24 h), got inf"),
    (["hw", "lateness", "--rate", "1e9"], "--rate must be a number of Hz in (0, 100000] (100 kHz)"),
])
def test_validation_and_the_clock_measurement_refuse_sizes_alike(tmp_path, capsys, args, message):
    out = ["--out", str(tmp_path / "val")] if args[0] == "validate" else []
    assert main([*args, *out]) == 2
    assert message in one_error_line(capsys, args[0])
    assert not (tmp_path / "val").exists()


def test_the_input_limits_are_in_the_help(capsys):
    for command in (["run"], ["hw", "run"], ["validate"]):
        with pytest.raises(SystemExit):
            main([*command, "--help"])
        text = " ".join(capsys.readouterr().out.split())
        assert "86400 s (24 h)" in text and "100000 Hz" in text and "--force" in text, command


# --- signals, device watchdog, exits, emulator faults

def stop_of(folder: Path) -> tuple[dict, dict]:
    """(the log's stop event, summary.json's "stop") of a run folder."""
    run = load_run(folder / "run.mcap")
    return run.stop_event(), json.loads((folder / "summary.json").read_text())["stop"]


def last_command(folder: Path) -> float:
    return float(load_run(folder / "run.mcap")["/srarm/command"]["volts"][-1])


def err_line(err: str, start: str) -> str:
    """The one stderr line that starts with `start` (the override warning has others)."""
    lines = [line for line in err.splitlines() if line.startswith(start)]
    assert len(lines) == 1, err
    return lines[0]



class Commands(OpenLoopController):
    """Commands `value` V from tick `at` on, the reference before ("test_fault_table:Commands*")."""

    value, at = 0.0, 20

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.k = 0

    def step(self, reference, measurement):
        u = super().step(reference, measurement)
        self.k += 1
        return self.value if self.k > self.at else u


class CommandsNaN(Commands):
    value = math.nan


class CommandsMinusInf(Commands):
    value = -math.inf


class CommandsHuge(Commands):
    value = 1e9


class CommandsTwelve(Commands):
    value = 12.0   # finite, beyond the ±10 V seam: clamped and counted


class Raises(Commands):
    """Raises `error()` at tick `at` ("test_fault_table:Raises*")."""

    error: type[BaseException] = ZeroDivisionError

    def step(self, reference, measurement):
        if self.k >= self.at:
            raise self.error("from the controller")
        return super().step(reference, measurement)


class RaisesSystemExit(Raises):
    error = SystemExit


class RaisesKeyboardInterrupt(Raises):
    error = KeyboardInterrupt


class RaisesSignal(Commands):
    """Sends its own process `signum` at tick 50, while the tick is being computed."""

    signum = signal.SIGHUP

    def step(self, reference, measurement):
        if self.k == 50:
            signal.raise_signal(self.signum)
        return super().step(reference, measurement)


RUN_TWIN = ["run", "--scenario", "step", "--preset", "lab-arm", "--duration", "0.3", "--no-plots"]
HW_RUN_TWIN = ["hw", "run", "--daq", "twin://lab-arm", "--scenario", "step", "--duration", "0.3", "--no-plots",
           "--estop-keys", "", "--no-live", "--override-interlock"]


def emu_args(emu: Emulator, out: Path, *, url: str = "timeout=0.2&watchdog_ms=500", duration: float = 3.0,
             extra: tuple[str, ...] = ()) -> list[str]:
    """`hw run` on the emulator, robust on a loaded machine where timing is not the subject."""
    return ["hw", "run", "--daq", f"{emu.url}?{url}", "--preset", "lab-arm", "--scenario", "step",
            "--duration", str(duration), "--no-plots", "--estop-keys", "", "--no-live", "--override-interlock",
            "--watchdog", "0.5", "--max-consecutive-misses", "off", "--miss-window", "off", *extra,
            "--out", str(out)]


NAMED = ["SIGHUP", "SIGINT", "SIGQUIT", "SIGPIPE", "SIGALRM", "SIGTERM", "SIGUSR1", "SIGUSR2", "SIGXCPU",
         "SIGXFSZ", "SIGVTALRM", "SIGPROF", "SIGIO", "SIGPWR"]


@pytest.mark.parametrize("name", [n for n in NAMED if hasattr(signal, n)] + ["SIGRTMIN+3"])
def test_every_stop_signal_ends_a_twin_run_at_0_V_with_128_plus_n(tmp_path, capsys, monkeypatch, name):
    """The signal lands while tick 50 is being computed: tick 50 is logged whole, 0 V at 51."""
    signum = signal.SIGRTMIN + 3 if name == "SIGRTMIN+3" else getattr(signal, name)
    monkeypatch.setattr(RaisesSignal, "signum", signum)
    code = main([*RUN_TWIN, "--controller", "test_fault_table:RaisesSignal", "--out", str(tmp_path)])
    line = err_line(capsys.readouterr().err, "srarm-twin run: ")
    assert code == 128 + signum
    assert line == (f"srarm-twin run: stopped by {name} at tick 51; output commanded to 0 V; this DAQ cannot "
                    f"read its output back (exit {128 + signum})")
    event, summary = stop_of(tmp_path)
    assert event["reason"] == "interrupted" and event["detail"] == f"stopped by {name}" and event["tick"] == 51
    assert summary["signal"] == name and summary["ticks"] == 51 and last_command(tmp_path) == 0.0
    assert signal.getsignal(signal.SIGHUP) is signal.SIG_DFL   # the handlers are back


@pytest.mark.realtime  # the emulated device runs in wall time: here and below, its runs are realtime tests
def test_sighup_from_outside_stops_hw_run_on_the_emulator_with_the_device_at_0_V(tmp_path):
    """The terminal closes (SIGHUP) during `hw run` in its own process: 0 V, confirmed by the
    device, exit 129, summary.json and a complete log."""
    with Emulator(LAB) as emu:
        emu.start()
        env = {**os.environ, "PYTHONPATH": str(REPO / "tests")}
        proc = subprocess.Popen([sys.executable, "-m", "srarm_twin", *emu_args(emu, tmp_path, duration=30.0)],
                                cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                start_new_session=True)
        try:
            deadline = time.monotonic() + 60
            while not (emu.device.started and emu.device.tick > 300) and time.monotonic() < deadline:
                time.sleep(0.05)
            assert emu.device.started, "hw run never started the device"
            proc.send_signal(signal.SIGHUP)
            out, err = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
        output = emu.device.output
    assert proc.returncode == 129, err
    assert re.search(r"^srarm-twin hw run: stopped by SIGHUP at tick \d+; output commanded to 0 V; the device "
                     r"confirmed it \(exit 129\)$", err, re.M), err
    assert output == 0.0
    event, summary = stop_of(tmp_path)
    assert event["reason"] == "interrupted" and summary["signal"] == "SIGHUP" and summary["zero_volts"] == "confirmed"
    assert last_command(tmp_path) == 0.0 and summary["ticks"] < 10000


@pytest.mark.parametrize("cls, name", [("RaisesSystemExit", "SystemExit"),
                                       ("RaisesKeyboardInterrupt", "KeyboardInterrupt"),
                                       ("Raises", "ZeroDivisionError")])
def test_an_exception_of_any_kind_in_the_controller_is_a_fault_exit_3(tmp_path, capsys, cls, name):
    code = main([*RUN_TWIN, "--controller", f"test_fault_table:{cls}", "--out", str(tmp_path)])
    line = err_line(capsys.readouterr().err, "srarm-twin run: ")
    assert code == 3
    assert line == (f"srarm-twin run: stopped by a fault: {name}: from the controller (raised by the controller "
                    "at tick 20); output commanded to 0 V; this DAQ cannot read its output back (exit 3)")
    event, summary = stop_of(tmp_path)
    assert event["reason"] == summary["reason"] == "error" and name in event["detail"] and event["tick"] == 20
    assert last_command(tmp_path) == 0.0


@pytest.mark.realtime
def test_a_controller_exception_on_hardware_writes_summary_json_and_the_device_confirms_0_V(tmp_path, capsys):
    with Emulator(LAB) as emu:
        emu.start()
        code = main([*emu_args(emu, tmp_path)[:-2], "--controller", "test_fault_table:Raises", "--out", str(tmp_path)])
        output = emu.device.output
    line = err_line(capsys.readouterr().err, "srarm-twin hw run: ")
    assert code == 3 and output == 0.0
    tick = re.fullmatch(r"srarm-twin hw run: stopped by a fault: ZeroDivisionError: from the controller \(raised by "
                        r"the controller at tick (\d+)\); output commanded to 0 V; the device confirmed it \(exit 3\)",
                        line)
    assert tick, line                 # tick 20 of the host's, or later where the host skipped device ticks
    event, summary = stop_of(tmp_path)
    assert summary["reason"] == "error" and summary["zero_volts"] == "confirmed"
    assert event["tick"] == int(tick.group(1)) >= 20
    assert last_command(tmp_path) == 0.0


@pytest.mark.parametrize("cls, what", [("CommandsNaN", "NaN"), ("CommandsMinusInf", "infinite"),
                                       ("CommandsHuge", "absurd")])
@pytest.mark.parametrize("where", ["run", "hw run"])
def test_non_finite_and_absurd_commands_stop_twin_and_hardware_alike(tmp_path, capsys, cls, what, where):
    args = RUN_TWIN if where == "run" else HW_RUN_TWIN
    code = main([*args, "--controller", f"test_fault_table:{cls}", "--out", str(tmp_path)])
    line = err_line(capsys.readouterr().err, f"srarm-twin {where}: ")
    assert code == 3
    assert f"stopped by the safety layer: safety stop at tick 20: controller command is {what} (" in line
    assert "must be finite and within ±1000 V" in line and line.endswith("(exit 3)")
    run = load_run(tmp_path / "run.mcap")
    trips = [i for i, kind in enumerate(run["/srarm/event"]["kind"]) if kind == "trip"]
    assert len(trips) == 1 and run["/srarm/event"]["reason"][trips[0]] == f"controller command is {what}"
    u = run["/srarm/command"]["volts"]
    assert len(u) == 21 and u[-1] == 0.0 and np.all(np.isfinite(u)) and np.all(np.abs(u) <= 10.0)


@pytest.mark.parametrize("where", ["run", "hw run"])
def test_finite_commands_beyond_the_range_are_clamped_counted_and_warned_about(tmp_path, capsys, where):
    args = RUN_TWIN if where == "run" else [*HW_RUN_TWIN, "--slew", "off"]
    code = main([*args, "--controller", "test_fault_table:CommandsTwelve", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["safety"]["clamped"] == 300 - 20          # every tick from 20 on
    assert f"on {300 - 20} ticks and was clamped" in err_line(err, f"srarm-twin {where}: warning: ")
    run = load_run(tmp_path / "run.mcap")
    assert list(run["/srarm/event"]["reason"]).count("command clamped") == 1   # the first, then counted
    assert np.max(run["/srarm/command"]["volts"]) == 10.0


@pytest.mark.parametrize("option, value", [("watchdog_ms", "65535"), ("watchdog_ms", "70000"), ("watchdog_ms", "-1"),
                                           ("watchdog_ms", "1"), ("timeout", "5"), ("timeout", "0.001"),
                                           ("timeout", "inf")])
def test_the_device_watchdog_and_the_timeout_are_bounded_with_one_line(tmp_path, capsys, option, value):
    with Emulator(LAB) as emu:
        emu.start()
        code = main(emu_args(emu, tmp_path, url=f"{option}={value}"))
        started = emu.device.started
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and not started, err
    unit = "ms" if option == "watchdog_ms" else "s"
    assert (f"{option} must be within [2, 500] ms" if unit == "ms" else
            "timeout must be within [0.002, 0.5] s" if value != "inf" else "timeout must be a finite number") in err[0]
    assert "struct.error" not in err[0] and "Traceback" not in err[0]
    assert not (tmp_path / "run.mcap").exists()


def test_the_device_holds_a_longer_watchdog_to_its_bound_and_the_firmware_has_the_same():
    """A host of another release asking 65535 ms gets the bound, and says so in its Info."""
    from hardware.device import BridgeDevice
    from hardware.framing import unframe
    from hardware.protocol import WATCHDOG_MS_MAX, Hello, Info, ProtocolError, decode, encode

    sent: list[bytes] = []
    front = type("FE", (), {"sample": lambda self: 0.0, "apply": lambda self, v: None})()
    device = BridgeDevice(front, send=sent.append, period_us=1000, watchdog_ms=50)
    device.receive(encode(Hello(1000, 65535), 0))
    info, _ = decode(unframe(sent[-1][:-1]))
    assert isinstance(info, Info) and info.watchdog_ms == device.watchdog_ms == WATCHDOG_MS_MAX == 500
    ino = (REPO / "hardware/firmware/srarm_bridge/srarm_bridge.ino").read_text()
    assert re.search(r"WATCHDOG_MS_MAX = (\d+);", ino).group(1) == str(WATCHDOG_MS_MAX)
    with pytest.raises(ProtocolError, match=r"does not fit the Hello layout"):
        encode(Hello(1000, 70000), 0)


@pytest.mark.realtime
def test_after_a_host_sigkill_the_device_is_at_0_V_within_its_bounded_watchdog(tmp_path):
    with Emulator(LAB) as emu:
        offered = keep_frames(emu)
        emu.start()
        env = {**os.environ, "PYTHONPATH": str(REPO / "tests")}
        proc = subprocess.Popen([sys.executable, "-m", "srarm_twin",
                                 *emu_args(emu, tmp_path, duration=30.0, extra=("--controller", "test_fault_table:CommandsTwelve", "--slew", "off"))],
                                cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True)
        try:
            deadline = time.monotonic() + 60
            while not (emu.device.started and emu.device.output == 10.0) and time.monotonic() < deadline:
                time.sleep(0.02)
            assert emu.device.output == 10.0, "the run never drove the output"
            proc.kill()
            proc.wait(timeout=30)
            deadline = time.monotonic() + 10
            while not emu.device.watchdog_tripped and time.monotonic() < deadline:
                time.sleep(0.02)
            output = emu.device.output
        finally:
            if proc.poll() is None:
                proc.kill()
        frames = list(offered)
    from hardware.framing import unframe
    from hardware.protocol import Fault, FaultCode, Sample, decode

    msgs = [decode(unframe(f[:-1]))[0] for f in frames]
    trip = next(m.tick for m in msgs if isinstance(m, Fault) and m.code == FaultCode.WATCHDOG)
    last_cmd = max(m.cmd_tick for m in msgs if isinstance(m, Sample) and m.cmd_tick != 0xFFFFFFFF)
    assert output == 0.0
    assert 500 <= trip - last_cmd <= 502      # the device's own count: the 500 ms bound, not 65 s


@pytest.mark.realtime
def test_a_device_stall_1_s_into_the_run_shows_its_cause_and_the_unconfirmed_0_V(tmp_path, capsys):
    """stall=1.0:0.5 counts from the host's Start: the host's 200 ms timeout trips ~1.2 s into
    the run; the device, stalled, cannot confirm the 0 V; the CLI says both, cause first."""
    with Emulator(LAB, faults=FaultSpec(stall=(1.0, 0.5))) as emu:
        emu.start()
        time.sleep(0.5)            # the host connects late: the fault still counts from its Start
        code = main(emu_args(emu, tmp_path))
        deadline = time.monotonic() + 5
        while emu.device.output != 0.0 and time.monotonic() < deadline:
            time.sleep(0.02)
        output = emu.device.output
    line = err_line(capsys.readouterr().err, "srarm-twin hw run: ")
    assert code == 3 and output == 0.0
    # the cause first: the host's timeout, or, when the host kept writing to a device that had
    # stopped reading long enough for the pty to fill (a loaded machine), the write timing out
    cause = (r"stopped by the safety layer: safety stop at tick \d+: no sample from the device \(.*nothing within "
             r"200 ms\)|stopped by a fault: LinkLost: .*link lost on write .*Write timeout")
    zero = (r"NOT confirmed by the device \(DAQError: .*did not confirm 0 V within 200 ms\)"
            r"|not sent, the link is lost: the device's own watchdog must set it")
    assert re.match(rf"srarm-twin hw run: ({cause}); output commanded to 0 V; ({zero}) \(exit 3\)$", line), line
    event, summary = stop_of(tmp_path)
    # 1.0 s into the run, not into the emulator's life (it served 0.5 s + the host's start-up
    # before): the run ran clean for most of a second. Ticks count samples, which lag the
    # device's time when the emulator itself overruns on a loaded machine: a band, then
    assert 300 <= event["tick"] <= 1001, event
    assert re.match(cause.replace("stopped by the safety layer: ", "").replace("stopped by a fault: ", ""),
                    event["detail"]) and re.search(r"; 0 V (NOT confirmed|not sent)", event["detail"]), event
    assert summary["zero_volts"] in ("unconfirmed", "link lost") and last_command(tmp_path) == 0.0


@pytest.mark.realtime
def test_unplug_1_5_s_into_the_run_counts_from_the_hosts_start(tmp_path, capsys):
    with Emulator(LAB, faults=FaultSpec(unplug=1.5)) as emu:
        emu.start()
        time.sleep(2.0)            # longer than 1.5 s: nothing fires before the host's Start
        assert not emu.stats.unplugged
        code = main(emu_args(emu, tmp_path))
    line = err_line(capsys.readouterr().err, "srarm-twin hw run: ")
    assert code == 3 and "stopped by a fault: LinkLost: " in line and "link lost on" in line
    assert re.search(r"output commanded to 0 V; (not sent, the link is lost|NOT confirmed)", line), line
    event, summary = stop_of(tmp_path)
    assert 500 <= event["tick"] <= 1501 and summary["reason"] == "error", event   # see the stall's band
    assert last_command(tmp_path) == 0.0


@pytest.mark.realtime
def test_half_the_commands_lost_on_the_way_stops_the_run_on_the_loss_rate(tmp_path, capsys):
    with Emulator(LAB, faults=FaultSpec(rx_drop=0.5), seed=2) as emu:
        emu.start()
        code = main(emu_args(emu, tmp_path / "a"))
        output = emu.device.output
    line = err_line(capsys.readouterr().err, "srarm-twin hw run: ")
    assert code == 3 and output == 0.0
    rate = re.search(r"the link lost ([\d.]+) % of its frames host -> device over the last \d+ ticks \(limit 5 %\)",
                     line)
    assert rate and 35 <= float(rate.group(1)) <= 65, line
    event, _ = stop_of(tmp_path / "a")
    assert 900 <= event["tick"] <= 1300     # one whole 1000-tick window, then the first check
    # the limit is the supervisor's, overridable: at 0.8 the same link runs to the end
    with Emulator(LAB, faults=FaultSpec(rx_drop=0.5), seed=2) as emu:
        emu.start()
        assert main(emu_args(emu, tmp_path / "b", duration=1.5, extra=("--max-loss-rate", "0.8"))) == 0
    limits = json.loads(load_run(tmp_path / "b" / "run.mcap").metadata["srarm"]["hardware"])["limits"]
    assert limits["max_loss_rate"] == 0.8 and limits["loss_window"] == 1000
    worst = json.loads((tmp_path / "b" / "summary.json").read_text())["hardware"]["link"]["worst_loss_rate"]
    assert 0.35 <= worst <= 0.65          # measured, and kept in summary.json


def test_an_ignored_sighup_stays_ignored_and_the_estop_keeps_its_signals(tmp_path, capsys, monkeypatch):
    """nohup's SIG_IGN is the user's choice: the run goes on. SIGUSR1 is `hw run`'s e-stop:
    a safety stop (exit 3), not a 'stopped by SIGUSR1'."""
    monkeypatch.setattr(RaisesSignal, "signum", signal.SIGHUP)
    previous = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        assert main([*RUN_TWIN, "--controller", "test_fault_table:RaisesSignal", "--out", str(tmp_path / "a")]) == 0
    finally:
        signal.signal(signal.SIGHUP, previous)
    assert stop_of(tmp_path / "a")[1]["reason"] == "completed"
    monkeypatch.setattr(RaisesSignal, "signum", signal.SIGUSR1)
    code = main([*HW_RUN_TWIN, "--controller", "test_fault_table:RaisesSignal", "--out", str(tmp_path / "b")])
    line = err_line(capsys.readouterr().err, "srarm-twin hw run: ")
    assert code == 3 and "stopped by the safety layer: safety stop at tick 51: e-stop (e-stop by signal SIGUSR1)" in line
    assert stop_of(tmp_path / "b")[0]["reason"] == "safety" and last_command(tmp_path / "b") == 0.0


@pytest.mark.parametrize("argv", [["--help"], ["run", "--help"], ["hw", "run", "--help"]])
def test_the_exit_statuses_are_in_the_help(capsys, argv):
    with pytest.raises(SystemExit):
        main(argv)
    text = " ".join(capsys.readouterr().out.split())
    assert ("Exit status: 0 done; 1 a check failed (validate, rerun --check); 2 bad input, refused before anything "
            "moved; 3 a run was stopped by a fault") in text and "128+N stopped by signal N (129 SIGHUP" in text


class RaisesBareSystemExit(Raises):
    def step(self, reference, measurement):
        if self.k >= self.at:
            raise SystemExit   # exit status 0, were it to reach the interpreter
        return super().step(reference, measurement)


def test_a_controller_exiting_during_validation_is_an_error_never_a_silent_exit_0(tmp_path, capsys):
    code = main(["validate", "--preset", "lab-arm", "--controller", "test_fault_table:RaisesBareSystemExit",
                 "--suite", "step", "--duration", "0.5", "--variants", "0", "--workers", "1", "--no-plots",
                 "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and err == ["srarm-twin validate: error: SystemExit (raised by the controller at tick 20)"]
    assert not (tmp_path / "validation.json").exists()


@pytest.mark.parametrize("url, message", [("twin://lab-arm?rate=0", "option rate must be > 0 Hz, got 0.0"),
                                          ("twin://lab-arm?rate=abc", "option rate must be a finite number, got 'abc'"),
                                          ("twin://lab-arm?rate=inf", "option rate must be a finite number, got 'inf'")])
def test_a_daq_url_rate_that_is_no_usable_number_is_one_line(tmp_path, capsys, url, message):
    code = main(["hw", "run", "--daq", url, "--scenario", "step", "--duration", "0.1", "--override-interlock",
                 "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and message in err[0], err
    assert not (tmp_path / "run" / "run.mcap").exists()
