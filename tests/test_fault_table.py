"""Issue 14's fault table as tests: each fault class a hostile or clumsy user can throw, driven
through the real command line (`srarm_twin.cli.main`), on the twin or on the emulator (the
twin behind a pty speaking the serial bridge's protocol). Each asserts the message (one line),
the exit code, the output at 0 V where hardware is involved, and what was (not) written.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import pytest

from srarm_twin.cli import main
from srarm_twin.emulator import Emulator
from srarm_twin.experiment import RunConfig, run_experiment
from srarm_twin.hw import HardwareOptions, run_hardware
from srarm_twin.outputs import OutputExists
from srarm_twin.params import load_params
from srarm_twin.reader import load_run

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
    scenario for 5 s with MIN_VARIANTS variants (it passes), and the empty one hand-edited to
    say it passed."""
    root = tmp_path_factory.mktemp("validations")
    quick = ["--preset", "lab-arm", "--workers", "1", "--no-plots"]
    assert main(["validate", *quick, "--suite", "none", "--variants", "0", "--out", str(root / "empty")]) == 1
    assert main(["validate", *quick, "--suite", "step", "--duration", "5", "--variants", "64",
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
    ("step5", "8", "ran scenario 'step' for 5 s, this run is 8 s"),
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
    """Without --soft-limits a controller slamming 1e9 V is stopped 10 % short of lab-arm's ±3 rad
    stops: 0.9 · 3 rad · 10/π V/rad = 8.594 V, the soft limits its validation checks."""
    expected = 0.9 * 3.0 * 10.0 / math.pi
    code = main([*HW_TWIN, "--controller", "hw_fakes:ReturnsHuge", "--scenario", "step", "--duration", "5",
                 "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 1 and "soft angle limit exceeded" in out and "the output is at 0 V" in out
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
    code = main([*HW_TWIN, "--controller", "hw_fakes:ReturnsHuge", "--scenario", "step", "--duration", "5",
                 *form, "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 1 and "limits [-8, 8] V" in out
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
             "--watchdog", "off", "--max-consecutive-misses", "off", "--max-miss-rate", "off"]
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
