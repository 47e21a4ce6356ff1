"""The serial bridge end to end against the emulator (the twin speaking the protocol on a pty).

These runs are paced in real time by the emulator's clock, so they last as long as their
references (a few seconds each). Nothing asserts on timing: missed ticks are tolerated
(`OverrunPolicy.never()` where timing is not the subject), since this machine is shared.
"""

from __future__ import annotations

import dataclasses
import json
import signal

import numpy as np
import pytest
import serial

from hardware import OverrunPolicy, TuningRequest, open_daq
from hardware.faults import FaultSpec, FaultSpecError
from hardware.framing import unframe
from hardware.serial_daq import SerialDAQ
from hw_fakes import validation_stub
from srarm_twin.emulator import Emulator
from srarm_twin.experiment import RunConfig, run_experiment
from srarm_twin.hw import HardwareOptions, run_hardware
from srarm_twin.loop import run_loop
from srarm_twin.params import load_params
from srarm_twin.reader import load_run

LAB = load_params("lab-arm")


def options(daq: str, **kw) -> HardwareOptions:
    base = dict(daq=daq, override_interlock=True, policy=OverrunPolicy.never(), live=False, estop_keys=None,
                estop_signals=(), watchdog=0.5)
    base.update(kw)
    return HardwareOptions(**base)


def events(run) -> list[dict]:
    ev = run.topics.get("/srarm/event", {})
    n = len(ev.get("tick", []))
    return [{k: ev[k][i] for k in ev} for i in range(n)]


class Const:
    def __init__(self, value: float) -> None:
        self.dt, self.value, self.state = 1e-3, value, {}

    def step(self, r, y):
        return self.value


def test_with_dropped_frames_and_bit_flips_no_corrupt_frame_is_accepted_and_every_loss_counted():
    spec = FaultSpec(drop=0.02, flip=0.02, rx_drop=0.02, rx_flip=0.02)
    with Emulator(LAB, faults=spec, seed=3, keep_frames=True) as emu:
        emu.start()
        port = serial.serial_for_url(emu.path, timeout=0.005)
        with SerialDAQ(port, url=emu.url, timeout=0.5, watchdog_ms=500, keep_frames=True) as daq:
            clock = daq.native_clock(1e-3)
            clock.policy = OverrunPolicy.never()
            result = run_loop(Const(0.5), daq, clock, np.zeros(2000))
            device_rx_errors = daq.device_rx_errors
        link, accepted = daq.link.stats, daq.link.accepted   # from Hello to close
        emu.stop()
        offered = [unframe(f[:-1]) for f in emu.stats.frames]
        damaged = set(emu.faults.record.damaged)
    assert result.completed, result.detail
    index = {p: i for i, p in enumerate(offered)}
    # no corrupt frame accepted: everything taken is byte for byte a frame the device sent intact
    assert all(p in index for p in accepted)
    assert not {index[p] for p in accepted} & damaged
    # every loss counted: between the first and the last frame taken, taken + lost = sent
    first, last = index[accepted[0]], index[accepted[-1]]
    assert len(accepted) == link.frames
    assert link.frames + link.lost == last - first + 1
    assert link.lost >= len([i for i in damaged if first <= i <= last]) > 20
    assert link.bad_frames > 0
    # the device counted what the host's frames suffered, and told the host in its samples
    assert emu.device.stats.rx_bad + emu.device.stats.rx_lost > 0 and device_rx_errors > 0


def test_a_burst_of_lost_frames_stops_the_run_safely_and_the_log_says_why(tmp_path):
    with Emulator(LAB, faults=FaultSpec(drop=0.02, burst=(0.8, 6)), seed=1) as emu:
        emu.start()
        out = run_hardware(RunConfig(scenario="step", params="lab-arm", duration=3.0, out=tmp_path, plots=False),
                           options(f"{emu.url}?losses=5&timeout=0.5&watchdog_ms=500"))
        output_after = emu.device.output
    assert out.result.reason == "safety"
    assert "6 consecutive frames lost (limit 5)" in out.result.detail
    assert output_after == 0.0
    run = load_run(out.log_path)
    n = len(run["/srarm/measurement"]["volts"])
    assert n + out.result.missed == out.result.ticks == out.summary["stop"]["ticks"]   # missed ticks: not run
    assert run["/srarm/command"]["volts"][-1] == 0.0
    stop = [e for e in events(run) if e["kind"] == "stop"]
    assert stop and stop[-1]["reason"] == "safety" and "consecutive frames lost" in stop[-1]["detail"]
    counts = json.loads(next(e for e in events(run) if e["reason"] == "counts")["detail"])
    assert counts["link"]["max_gap"] >= 6 and counts["link"]["lost"] >= 6
    assert json.loads(run.metadata["srarm"]["hardware"])["interlock"]["status"] == "OVERRIDDEN"


def test_unplugging_ends_the_run_with_zero_volts_a_clear_message_and_a_complete_log(tmp_path):
    emu = Emulator(LAB, faults=FaultSpec(unplug=1.2))
    emu.start()
    with pytest.raises(OSError, match=r"link lost on (read|write) \(device unplugged or closed its end\?\)"):
        run_hardware(RunConfig(scenario="step", params="lab-arm", duration=5.0, out=tmp_path, plots=False),
                     options(f"{emu.url}?timeout=0.5"))
    emu._thread.join(timeout=5.0)             # the device runs on unheard until its watchdog trips
    assert emu.stats.unplugged and emu.device.watchdog_tripped
    assert emu.device.output == 0.0 and emu.twin.data.ctrl[0] == 0.0
    emu.close()
    run = load_run(tmp_path / "run.mcap")
    n = len(run["/srarm/measurement"]["volts"])
    assert 100 < n < 5000 and len(run["/srarm/reference"]["volts"]) == n
    assert run["/srarm/command"]["volts"][-1] == 0.0
    stop = [e for e in events(run) if e["kind"] == "stop"]
    last_tick = round(run.time("/srarm/measurement")[-1] / 1e-3)
    assert stop[-1]["reason"] == "error" and "link lost" in stop[-1]["detail"] and stop[-1]["tick"] == last_tick + 1


def test_a_stalled_device_trips_the_host_watchdog_and_a_disconnected_sensor_the_supervisor(tmp_path):
    with Emulator(LAB, faults=FaultSpec(stall=(0.8, 0.3))) as emu:
        emu.start()
        out = run_hardware(RunConfig(scenario="step", params="lab-arm", duration=3.0, out=tmp_path / "a", plots=False),
                           options(f"{emu.url}?timeout=0.1"))
    assert out.result.reason == "safety" and "no sample from the device" in out.result.detail
    with Emulator(LAB, faults=FaultSpec(disconnect=(0.6, None))) as emu:
        emu.start()
        out = run_hardware(RunConfig(scenario="step", params="lab-arm", duration=3.0, out=tmp_path / "b", plots=False),
                           options(f"{emu.url}?timeout=0.5", max_rate=None, stuck_ticks=20))
        assert emu.device.output == 0.0
    assert out.result.reason == "safety" and "stuck at a rail" in out.result.detail


def test_afir_through_the_emulator_tracks_like_the_twin(tmp_path, capsys):
    config = RunConfig(scenario="square", params="lab-arm", duration=3.0, out=tmp_path / "twin", plots=False)
    twin = run_experiment(config)
    validation = validation_stub(tmp_path / "validation.json", config)
    # real time on a shared 2-core machine: both sides ask for SCHED_FIFO (granted or not)
    with Emulator(LAB, fifo=20) as emu:
        emu.start()
        hw = run_hardware(dataclasses.replace(config, out=tmp_path / "emu"),
                          options(f"{emu.url}?timeout=0.5", override_interlock=False, validation=validation,
                                  tuning=TuningRequest(fifo=20)))
        device = dict(vars(emu.device.stats))
        fifo = emu.fifo_result
    assert hw.result.completed, hw.result.detail
    assert hw.summary["hardware"]["interlock"] == "passed"
    a, b = load_run(twin.log_path), load_run(hw.log_path)
    y_twin = a["/srarm/measurement"]["volts"]
    t_emu, y_emu = b.time("/srarm/measurement"), b["/srarm/measurement"]["volts"]
    ticks = np.round(t_emu / 1e-3).astype(int)     # ticks the host missed are not in its log
    ref = y_twin[ticks]
    fit = 100 * (1 - np.linalg.norm(y_emu - ref) / np.linalg.norm(ref - ref.mean()))
    latency = hw.hardware["link"]["command_latency_ticks"]
    on_time = latency.get("0", 0) / max(1, sum(latency.values()))
    with capsys.disabled():
        print(f"\n  AFIR square 3 s on lab-arm, emulator vs twin: angle fit {fit:.2f} %, host missed "
              f"{hw.hardware['clock']['missed']} ticks; commands applied late by (ticks: count) {latency} "
              f"({100 * on_time:.1f} % on time); device saw {device['late_commands']} late commands; "
              f"SCHED_FIFO: {fifo}")
    missed = hw.hardware["clock"]["missed"] / hw.result.ticks
    if missed > 0.02 and fit < 98.0:
        # each missed tick is a controller step not taken and a command held: on an overloaded
        # machine (other jobs on both cores; the pty's bytes cross the kernel on a normal-priority
        # worker even when both ends run SCHED_FIFO) this is not the protocol's doing
        pytest.skip(f"no real time to be had here: {100 * missed:.1f} % of ticks missed (fit {fit:.2f} %)")
    assert fit >= 98.0
    assert np.max(np.abs(y_twin)) > 3.0          # it did track the +4 V step


def test_fault_specs_parse_and_refuse_typos():
    spec = FaultSpec.parse("drop=0.02, flip=0.01,burst=2:6,stall=3:0.2,disconnect=4,unplug=5")
    assert spec.drop == 0.02 and spec.burst == (2.0, 6) and spec.disconnect == (4.0, None) and spec.unplug == 5.0
    assert FaultSpec.parse(spec.describe()) == spec
    with pytest.raises(FaultSpecError, match="did you mean 'drop'"):
        FaultSpec.parse("dorp=0.1")
    with pytest.raises(FaultSpecError, match=r"\[0, 1\)"):
        FaultSpec.parse("flip=2")


def test_emulate_command_prints_the_pty_and_serves_a_host(tmp_path):
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-m", "srarm_twin", "emulate", "--preset", "lab-arm", "--duration", "30",
                             "--stats", str(tmp_path / "stats.json")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        path = proc.stdout.readline().strip()
        assert path.startswith("/dev/")
        with open_daq(f"serial://{path}?timeout=0.5") as daq:
            clock = daq.native_clock(1e-3)
            clock.policy = OverrunPolicy.never()
            clock.start()
            ys = [daq.read()]
            for _ in range(50):
                daq.write(0.0)
                clock.tick()
                ys.append(daq.read())
            clock.stop()
        assert all(abs(y) < 0.1 for y in ys)      # the arm hangs at rest
    finally:
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=20)
    report = json.loads(out.strip().splitlines()[-1])
    assert report["device"]["samples_sent"] >= 50 and proc.returncode == 0
    assert json.loads((tmp_path / "stats.json").read_text()) == report
    assert "connect with --daq serial://" in err
