"""The serial bridge end to end against the emulator (the twin speaking the protocol on a pty).

These runs are paced in real time by the emulator's clock, so they last as long as their
references (a few seconds each). Nothing asserts on timing: missed ticks are tolerated
(`OverrunPolicy.never()` where timing is not the subject), since this machine is shared.
"""

from __future__ import annotations

import dataclasses
import json
import re
import select
import signal

import numpy as np
import pytest
import serial

from hardware import OverrunPolicy, TuningRequest, open_daq
from hardware.faults import FaultSpec, FaultSpecError
from hardware.framing import unframe
from hardware.serial_daq import SerialDAQ
from hw_fakes import keep_frames, validation_stub
from srarm_twin.plant.emulator import Emulator
from srarm_twin.experiments.experiment import RunConfig, run_experiment
from srarm_twin.experiments.hw import HardwareOptions, run_hardware
from srarm_twin.experiments.loop import run_loop
from srarm_twin.core.params import load_params
from srarm_twin.logs.reader import load_run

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


@pytest.mark.realtime
def test_with_dropped_frames_and_bit_flips_no_corrupt_frame_is_accepted_and_every_loss_counted():
    spec = FaultSpec(drop=0.02, flip=0.02, rx_drop=0.02, rx_flip=0.02)
    with Emulator(LAB, faults=spec, seed=3) as emu:
        frames = keep_frames(emu)
        emu.start()
        port = serial.serial_for_url(emu.path, timeout=0.005)
        with SerialDAQ(port, url=emu.url, timeout=0.5, watchdog_ms=500, keep_frames=True) as daq:
            clock = daq.native_clock(1e-3)
            clock.policy = OverrunPolicy.never()
            result = run_loop(Const(0.5), daq, clock, np.zeros(2000))
            device_rx_errors = daq.device_rx_errors
        link, accepted = daq.link.stats, daq.link.accepted   # from Hello to close
        emu.stop()
        offered = [unframe(f[:-1]) for f in frames]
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


@pytest.mark.realtime
def test_a_burst_of_lost_frames_stops_the_run_safely_and_the_log_says_why(tmp_path):
    with Emulator(LAB, faults=FaultSpec(drop=0.02, burst=(0.8, 6)), seed=1) as emu:
        emu.start()
        out = run_hardware(RunConfig(scenario="step", params="lab-arm", duration=3.0, out=tmp_path, plots=False),
                           options(f"{emu.url}?losses=5&timeout=0.5&watchdog_ms=500"))
        output_after = emu.device.output
    assert out.result.reason == "safety"
    # the burst's 6, or 7+ when a random drop (2 %) falls right next to it
    lost = re.search(r"(\d+) consecutive frames lost \(limit 5\)", out.result.detail)
    assert lost and int(lost.group(1)) >= 6, out.result.detail
    assert output_after == 0.0
    run = load_run(out.log_path)
    n = len(run["/srarm/measurement"]["volts"])
    assert n + out.result.missed == out.result.ticks == out.summary["stop"]["ticks"]   # missed ticks: not run
    assert run["/srarm/command"]["volts"][-1] == 0.0
    stop = [e for e in events(run) if e["kind"] == "stop"]
    assert stop and stop[-1]["reason"] == "safety" and "consecutive frames lost" in stop[-1]["detail"]
    counts = json.loads(next(e for e in events(run) if e["reason"] == "counts")["detail"])
    assert counts["link"]["max_gap"] >= int(lost.group(1)) and counts["link"]["lost"] >= 6
    assert json.loads(run.metadata["srarm"]["hardware"])["interlock"]["status"] == "OVERRIDDEN"


@pytest.mark.realtime
def test_unplugging_ends_the_run_with_zero_volts_a_clear_message_and_a_complete_log(tmp_path):
    emu = Emulator(LAB, faults=FaultSpec(unplug=1.2))
    emu.start()
    out = run_hardware(RunConfig(scenario="step", params="lab-arm", duration=5.0, out=tmp_path, plots=False),
                       options(f"{emu.url}?timeout=0.5&watchdog_ms=200"))
    assert out.result.reason == "error" and isinstance(out.result.error, OSError)
    assert re.search(r"link lost on (read|write) \(device unplugged or closed its end\?\)", out.result.detail)
    assert out.result.safe_state in ("link lost", "unconfirmed")      # the device's watchdog must do it
    assert json.loads((tmp_path / "summary.json").read_text())["stop"]["reason"] == "error"
    emu._thread.join(timeout=5.0)             # the device runs on unheard until its watchdog trips
    assert emu.stats.unplugged and emu.device.watchdog_tripped, emu.report()
    assert emu.device.output == 0.0 and emu.twin.data.ctrl[0] == 0.0, emu.report()
    emu.close()
    run = load_run(tmp_path / "run.mcap")
    n = len(run["/srarm/measurement"]["volts"])
    assert 100 < n < 5000 and len(run["/srarm/reference"]["volts"]) == n
    assert run["/srarm/command"]["volts"][-1] == 0.0
    stop = [e for e in events(run) if e["kind"] == "stop"]
    assert stop[-1]["reason"] == "error" and "link lost" in stop[-1]["detail"]
    # the log is complete up to the failure: the stop's tick follows the last logged tick, past
    # the device ticks the host skipped just before it (each skip is logged as a "missed" event)
    last_tick = round(run.time("/srarm/measurement")[-1] / 1e-3)
    skipped = sum(int(re.match(r"(\d+) device tick", e["detail"]).group(1)) for e in events(run)
                  if e["kind"] == "clock" and e["reason"] == "missed" and e["tick"] == stop[-1]["tick"])
    assert stop[-1]["tick"] == last_tick + 1 + skipped, (stop[-1], last_tick, skipped)


@pytest.mark.realtime
def test_a_stalled_device_trips_the_host_watchdog(tmp_path):
    """A 150 ms stall 0.8 s into the run: the host's 50 ms timeout trips, and the device, back
    well inside the host's 200 ms confirm window, confirms the 0 V it is then sent. (The device
    watchdog is 500 ms here, as in every test where it is not the subject: a host starved for
    50 ms on a loaded machine would trip the default one first.)"""
    with Emulator(LAB, faults=FaultSpec(stall=(0.8, 0.15))) as emu:
        emu.start()
        out = run_hardware(RunConfig(scenario="step", params="lab-arm", duration=3.0, out=tmp_path, plots=False),
                           options(f"{emu.url}?timeout=0.05&watchdog_ms=500"))
        output = emu.device.output
    assert out.result.reason == "safety" and "no sample from the device" in out.result.detail
    assert output == 0.0 and out.summary["stop"]["ticks"] < 1500


@pytest.mark.realtime
def test_a_disconnected_sensor_makes_the_device_report_a_sensor_fault(tmp_path):
    """The emulator's "disconnect" (an open wiper at the positive rail) 0.6 s into the run: the
    device flags SENSOR_FAULT after SENSOR_FAULT_SAMPLES samples at the rail and puts 0 V out
    itself; the host stops on the flag, before the supervisor's own stuck-at-rail check (200).
    (The supervisor's jump and soft limits, which a reading at the rail trips first, are off.)"""
    from hardware.device import SENSOR_FAULT_SAMPLES

    with Emulator(LAB, faults=FaultSpec(disconnect=(0.6, None))) as emu:
        emu.start()
        out = run_hardware(RunConfig(scenario="step", params="lab-arm", duration=3.0, out=tmp_path, plots=False),
                           options(f"{emu.url}?timeout=0.5&watchdog_ms=500", max_rate=None, soft_limits=None))
        assert emu.device.output == 0.0 and emu.device.sensor_fault and emu.device.stats.sensor_faults == 1
    assert out.result.reason == "safety" and "device reports a sensor fault" in out.result.detail
    assert f"for {SENSOR_FAULT_SAMPLES} samples" in out.result.detail
    run = load_run(out.log_path)
    y, ticks = run["/srarm/measurement"]["volts"], np.round(run.time("/srarm/measurement") / 1e-3).astype(int)
    at_rail = ticks[np.abs(y) > 9.99]
    assert 1 <= len(at_rail) < SENSOR_FAULT_SAMPLES        # the host stopped at the device's flag
    assert out.result.ticks - at_rail[0] <= SENSOR_FAULT_SAMPLES
    assert run["/srarm/command"]["volts"][-1] == 0.0


def _twin_with_the_same_timing(config: RunConfig, emu: Emulator, frames: list[bytes], host_ticks: np.ndarray,
                               host_y: np.ndarray) -> np.ndarray:
    """The emulator run replayed on a lockstep twin with the same timing: the controller steps
    only on the ticks the host ran (`host_ticks`, counted from the device tick its clock started
    on), over each device period the twin holds the command the device had on its DAC then
    (each Sample's cmd_tick: late commands act late), periods the emulator itself overran are
    stepped too, and what crossed the wire is rounded to float32 as the protocol does.
    frames: what the device offered (`keep_frames`). host_y: the readings the host logged (they place its
    tick 0 among the device's).
    Returns the replayed angle volts at host_ticks."""
    from hardware import SafetyLimits, SafetySupervisor, VoltageRange
    from hardware.protocol import NO_TICK, Sample, decode
    from srarm_twin.experiments.experiment import prepare
    from srarm_twin.plant.twin import Twin

    f32 = lambda v: float(np.float32(v))  # noqa: E731
    samples = [m for m in (decode(unframe(f[:-1]))[0] for f in frames) if type(m) is Sample]
    samples = samples[next(i for i, m in enumerate(samples) if m.tick == 0 and m.cmd_tick == NO_TICK):]
    assert [m.tick for m in samples] == list(range(len(samples)))
    # the host's tick 0 is the device tick its clock started on (0, or later when the host came
    # late): the one offset at which the host's readings are the device's samples
    ain = np.array([m.ain for m in samples])
    offsets = [t0 for t0 in range(len(ain) - int(host_ticks[-1]))
               if np.array_equal(ain[host_ticks + t0], host_y)]
    assert len(offsets) == 1, f"the host's readings are the device's samples at offsets {offsets}"
    t0 = offsets[0]
    prep = prepare(config)
    full = VoltageRange(-LAB.daq.range, LAB.daq.range)
    supervisor = SafetySupervisor(SafetyLimits.for_hardware(full, full, watchdog=None), period=prep.period)
    twin = Twin(LAB, control_period=prep.period)
    overran = dict(emu.stats.overruns_at)
    run_on = set((host_ticks + t0).tolist())
    refs, commands, y_at = prep.references, {}, {}
    for j in range(int(host_ticks[-1] + t0) + 1):
        y = f32(twin.measure())
        if j in run_on:
            y_at[j] = y
            supervisor.check_measurement(j - t0, y)
            commands[j] = f32(supervisor.filter_command(j - t0, prep.controller.step(float(refs[j - t0]), y)))
        held = samples[j + 1].cmd_tick if j + 1 < len(samples) else NO_TICK
        twin.apply_command(commands.get(held, 0.0) if held != NO_TICK else 0.0)
        twin.advance(1 + overran.get(j, 0))
    return np.array([y_at[j] for j in (host_ticks + t0).tolist()])


def _fit(y: np.ndarray, ref: np.ndarray) -> float:
    return 100 * (1 - np.linalg.norm(y - ref) / np.linalg.norm(ref - ref.mean()))


@pytest.mark.realtime
def test_afir_through_the_emulator_tracks_like_the_twin(tmp_path, capsys):
    """The issue's bar: the angle of a 3 s AFIR square-wave run through the emulator fits the
    direct twin run at >= 98 %. That holds for a clean run (no tick missed by the host, no
    command applied late, no emulator overrun). On a loaded machine those timing effects are
    the machine's, not the protocol's: every run is therefore also compared with the twin
    replayed under the very same timing (`_twin_with_the_same_timing`), which it must match
    (>= 99.9 %; it is exact in practice), and the plain fit of an unclean run is printed."""
    config = RunConfig(scenario="square", params="lab-arm", duration=3.0, out=tmp_path / "twin", plots=False)
    twin = run_experiment(config)
    validation = validation_stub(tmp_path / "validation.json", config)
    # real time on a shared 2-core machine: both sides ask for SCHED_FIFO (granted or not)
    with Emulator(LAB, fifo=20) as emu:
        frames = keep_frames(emu)
        emu.start()
        hw = run_hardware(dataclasses.replace(config, out=tmp_path / "emu"),
                          options(f"{emu.url}?timeout=0.5&watchdog_ms=500", override_interlock=False,
                                  validation=validation,
                                  tuning=TuningRequest(fifo=20)))
        emu.stop()
        device = dict(vars(emu.device.stats))
        fifo = emu.fifo_result
        assert hw.result.completed, hw.result.detail
        b = load_run(hw.log_path)
        t_emu, y_emu = b.time("/srarm/measurement"), b["/srarm/measurement"]["volts"]
        ticks = np.round(t_emu / 1e-3).astype(int)     # ticks the host missed are not in its log
        same_timing = _twin_with_the_same_timing(config, emu, frames, ticks, y_emu)
        overruns = emu.stats.overruns
    assert hw.summary["hardware"]["interlock"] == "passed"
    y_twin = load_run(twin.log_path)["/srarm/measurement"]["volts"]
    fit = _fit(y_emu, y_twin[ticks])
    fit_timed = _fit(y_emu, same_timing)
    worst = float(np.max(np.abs(y_emu - same_timing)))
    latency = hw.hardware["link"]["command_latency_ticks"]
    late = sum(v for k, v in latency.items() if k != "0")
    missed = hw.hardware["clock"]["missed"]
    clean = missed == 0 and late == 0 and device["late_commands"] == 0 and overruns == 0
    with capsys.disabled():
        print(f"\n  AFIR square 3 s on lab-arm, emulator vs twin: angle fit {fit:.2f} % "
              f"({'clean run' if clean else 'not clean'}), vs the twin with the same timing {fit_timed:.3f} % "
              f"(max |dy| {worst:.2g} V); host missed {missed} ticks, emulator overran {overruns}; "
              f"commands applied late by (ticks: count) {latency}; device saw "
              f"{device['late_commands']} late commands; SCHED_FIFO: {fifo}")
    # the replay is exact in practice (max |dy| 0 V): the emulator and the protocol add nothing
    # but timing; 99.9 % leaves room only for a rounding difference, not for a divergence
    assert fit_timed >= 99.9, f"the emulator does not reproduce the twin under its own timing (max |dy| {worst} V)"
    if clean:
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


@pytest.mark.realtime
def test_emulate_command_prints_the_pty_and_serves_a_host(tmp_path):
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-m", "srarm_twin", "emulate", "--preset", "lab-arm", "--duration", "30",
                             "--stats", str(tmp_path / "stats.json")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 60.0)   # never wait forever for it
        assert ready, "`srarm-twin emulate` printed no pty path within 60 s"
        path = proc.stdout.readline().strip()
        assert path.startswith("/dev/")
        with open_daq(f"serial://{path}?timeout=0.5&watchdog_ms=500") as daq:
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
    assert report["device"]["samples_sent"] >= 50 and report["output"] == 0.0
    assert proc.returncode == 128 + signal.SIGTERM and "stopped by SIGTERM; output at 0 V" in err
    assert json.loads((tmp_path / "stats.json").read_text()) == report
    assert "connect with --daq serial://" in err


def test_a_failure_of_the_background_device_thread_is_raised_when_it_is_stopped():
    emu = Emulator(LAB)

    def failing_tick(skipped: int) -> None:
        raise ValueError("an ADC that cannot be read")

    emu.device.on_tick = failing_tick
    emu.start()
    emu._thread.join(timeout=5.0)  # the first tick fails: the thread ends by itself
    with pytest.raises(RuntimeError, match="device's thread failed: ValueError: an ADC that cannot be read"):
        emu.close()
    assert not emu._open and emu.device.output == 0.0, "closed and at 0 V all the same"
    emu.close()  # raised once: a second close is quiet


def test_an_error_in_the_with_block_is_not_hidden_by_the_device_threads_failure():
    def failing_tick(skipped: int) -> None:
        raise ValueError("an ADC that cannot be read")

    with pytest.raises(KeyError, match="the block's own") as exc:
        with Emulator(LAB) as emu:
            emu.device.on_tick = failing_tick
            emu.start()
            emu._thread.join(timeout=5.0)
            raise KeyError("the block's own")
    assert any("device's thread failed: ValueError" in note for note in exc.value.__notes__)
