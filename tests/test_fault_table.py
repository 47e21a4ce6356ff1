"""Issue 14's fault table: each fault class thrown at the real CLI, against the twin or the
emulator, with the message, the exit status, the 0 V and what the log kept asserted.

Emulator rows run in real time on a shared machine: host-side timing limits that are not
the row's subject are relaxed (`--watchdog 0.5`, no miss limits, 500 ms device watchdog),
and times are asserted as bands, never exactly.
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
from srarm_twin.emulator import Emulator
from srarm_twin.params import load_params
from srarm_twin.reader import load_run

ROOT = Path(__file__).resolve().parents[1]
LAB = load_params("lab-arm")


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


# --- signals, device watchdog, exits, emulator faults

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


RUN = ["run", "--scenario", "step", "--preset", "lab-arm", "--duration", "0.3", "--no-plots"]
HW_TWIN = ["hw", "run", "--daq", "twin://lab-arm", "--scenario", "step", "--duration", "0.3", "--no-plots",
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
    code = main([*RUN, "--controller", "test_fault_table:RaisesSignal", "--out", str(tmp_path)])
    line = err_line(capsys.readouterr().err, "srarm-twin run: ")
    assert code == 128 + signum
    assert line == (f"srarm-twin run: stopped by {name} at tick 51; output commanded to 0 V; this DAQ cannot "
                    f"read its output back (exit {128 + signum})")
    event, summary = stop_of(tmp_path)
    assert event["reason"] == "interrupted" and event["detail"] == f"stopped by {name}" and event["tick"] == 51
    assert summary["signal"] == name and summary["ticks"] == 51 and last_command(tmp_path) == 0.0
    assert signal.getsignal(signal.SIGHUP) is signal.SIG_DFL   # the handlers are back


def test_sighup_from_outside_stops_hw_run_on_the_emulator_with_the_device_at_0_V(tmp_path):
    """The terminal closes (SIGHUP) during `hw run` in its own process: 0 V, confirmed by the
    device, exit 129, summary.json and a complete log."""
    with Emulator(LAB) as emu:
        emu.start()
        env = {**os.environ, "PYTHONPATH": str(ROOT / "tests")}
        proc = subprocess.Popen([sys.executable, "-m", "srarm_twin", *emu_args(emu, tmp_path, duration=30.0)],
                                cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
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
    code = main([*RUN, "--controller", f"test_fault_table:{cls}", "--out", str(tmp_path)])
    line = err_line(capsys.readouterr().err, "srarm-twin run: ")
    assert code == 3
    assert line == (f"srarm-twin run: stopped by a fault: {name}: from the controller (raised by the controller "
                    "at tick 20); output commanded to 0 V; this DAQ cannot read its output back (exit 3)")
    event, summary = stop_of(tmp_path)
    assert event["reason"] == summary["reason"] == "error" and name in event["detail"] and event["tick"] == 20
    assert last_command(tmp_path) == 0.0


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
    args = RUN if where == "run" else HW_TWIN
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
    args = RUN if where == "run" else [*HW_TWIN, "--slew", "off"]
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
    ino = (ROOT / "hardware/firmware/srarm_bridge/srarm_bridge.ino").read_text()
    assert re.search(r"WATCHDOG_MS_MAX = (\d+);", ino).group(1) == str(WATCHDOG_MS_MAX)
    with pytest.raises(ProtocolError, match=r"does not fit the Hello layout"):
        encode(Hello(1000, 70000), 0)


def test_after_a_host_sigkill_the_device_is_at_0_V_within_its_bounded_watchdog(tmp_path):
    with Emulator(LAB, keep_frames=True) as emu:
        emu.start()
        env = {**os.environ, "PYTHONPATH": str(ROOT / "tests")}
        proc = subprocess.Popen([sys.executable, "-m", "srarm_twin",
                                 *emu_args(emu, tmp_path, duration=30.0, extra=("--controller", "test_fault_table:CommandsTwelve", "--slew", "off"))],
                                cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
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
        frames = list(emu.stats.frames)
    from hardware.framing import unframe
    from hardware.protocol import Fault, FaultCode, Sample, decode

    msgs = [decode(unframe(f[:-1]))[0] for f in frames]
    trip = next(m.tick for m in msgs if isinstance(m, Fault) and m.code == FaultCode.WATCHDOG)
    last_cmd = max(m.cmd_tick for m in msgs if isinstance(m, Sample) and m.cmd_tick != 0xFFFFFFFF)
    assert output == 0.0
    assert 500 <= trip - last_cmd <= 502      # the device's own count: the 500 ms bound, not 65 s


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
    assert re.match(r"srarm-twin hw run: stopped by the safety layer: safety stop at tick \d+: no sample from the "
                    r"device \(.*nothing within 200 ms\); output commanded to 0 V; NOT confirmed by the device "
                    r"\(DAQError: .*did not confirm 0 V within 200 ms\) \(exit 3\)$", line), line
    event, summary = stop_of(tmp_path)
    # 1.0 s into the run, not into the emulator's life (it served 0.5 s + the host's start-up
    # before): the run ran clean for most of a second. Ticks count samples, which lag the
    # device's time when the emulator itself overruns on a loaded machine: a band, then
    assert 300 <= event["tick"] <= 1001, event
    assert "no sample from the device" in event["detail"] and "NOT confirmed" in event["detail"]
    assert summary["zero_volts"] == "unconfirmed" and last_command(tmp_path) == 0.0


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


def test_an_ignored_sighup_stays_ignored_and_the_estop_keeps_its_signals(tmp_path, capsys, monkeypatch):
    """nohup's SIG_IGN is the user's choice: the run goes on. SIGUSR1 is `hw run`'s e-stop:
    a safety stop (exit 3), not a 'stopped by SIGUSR1'."""
    monkeypatch.setattr(RaisesSignal, "signum", signal.SIGHUP)
    previous = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        assert main([*RUN, "--controller", "test_fault_table:RaisesSignal", "--out", str(tmp_path / "a")]) == 0
    finally:
        signal.signal(signal.SIGHUP, previous)
    assert stop_of(tmp_path / "a")[1]["reason"] == "completed"
    monkeypatch.setattr(RaisesSignal, "signum", signal.SIGUSR1)
    code = main([*HW_TWIN, "--controller", "test_fault_table:RaisesSignal", "--out", str(tmp_path / "b")])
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
