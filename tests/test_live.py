"""The live view: a Foxglove WebSocket client watches real `srarm-twin run --live` processes.

The client (benchmarks.live_client) is a plain `websockets` client speaking the Foxglove
WebSocket protocol (subprotocol "foxglove.sdk.v1", the one foxglove-sdk's server accepts): it
subscribes to every channel the server advertises and decodes the binary Message Data frames
(opcode 1: u32 subscription id, u64 timestamp ns, payload). What it receives is checked
against the run's own MCAP log, which is written by other code (srarm_twin.logs.runlog and
logwriter), and each message against the JSON schema the server advertised (jsonschema).
"""

from __future__ import annotations

import json
import math
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import psutil
import pytest
from mcap.reader import make_reader

from srarm_twin.logs import foxglove
from srarm_twin.live import QUEUE_FRAMES, LiveOptions, LiveView, WallPaced
from benchmarks.live_client import LiveClient
from srarm_twin.core.params import load_params
from srarm_twin.logs.reader import load_run

ROOT = Path(__file__).resolve().parents[1]
TOPICS = ("/srarm/reference", "/srarm/measurement", "/srarm/command", "/srarm/controller", "/srarm/twin",
          "/srarm/transform", "/srarm/transform_true", "/srarm/scene", "/srarm/event")


# --------------------------------------------------------------------------- helpers
def start_run(out: Path, *extra: str, duration: float = 2.0) -> subprocess.Popen:
    """`srarm-twin run` in a child process (square wave on thesis-square, 1 kHz)."""
    cmd = [sys.executable, "-m", "srarm_twin", "run", "--scenario", "square", "--preset", "thesis-square",
           "--duration", str(duration), "--seed", "3", "--no-plots", "--out", str(out), *extra]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def live_url(proc: subprocess.Popen, timeout: float = 60.0) -> str:
    """The ws:// URL from the child's "live view: ws://..." line on stderr."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if not line:
            break
        if line.startswith("live view: ws://"):
            threading.Thread(target=proc.stderr.read, daemon=True).start()  # keep the pipe flowing
            return line.split()[2]
    raise AssertionError(f"no 'live view:' line from the run (exit {proc.poll()})")


def watch_run(out: Path, *extra: str, duration: float, exit_code: int = 0, **client: Any) -> LiveClient:
    """A `start_run` with a LiveClient (client: its options) watching it, waited for until it exits
    with exit_code; returns the client, still to be joined."""
    proc = start_run(out, *extra, duration=duration)
    try:
        viewer = LiveClient(live_url(proc), **client)
        assert proc.wait(timeout=120) == exit_code
    finally:
        proc.kill()
    return viewer


def log_schemas(path: Path) -> dict[str, tuple[str, dict]]:
    """topic -> (schema name, JSON schema) of an MCAP log."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    return {c.topic: (summary.schemas[c.schema_id].name, json.loads(summary.schemas[c.schema_id].data))
            for c in summary.channels.values()}


def angle_of(transform: dict) -> float:
    """The rotation about +y of a foxglove.FrameTransform, rad."""
    rot = transform["rotation"]
    assert rot["x"] == 0.0 and rot["z"] == 0.0
    return 2.0 * math.atan2(rot["y"], rot["w"])


# --------------------------------------------------------------------------- options
@pytest.mark.parametrize("text, host, port", [("8765", "127.0.0.1", 8765), ("0.0.0.0:9001", "0.0.0.0", 9001),
                                              ("[::1]:0", "::1", 0), ("localhost:8765", "localhost", 8765)])
def test_address(text, host, port):
    opts = LiveOptions.parse(text)
    assert (opts.host, opts.port) == (host, port)
    assert opts.loopback == (host != "0.0.0.0")


@pytest.mark.parametrize("text", ["", "x", "host:", ":8765", "1.2.3.4:99999", "-1"])
def test_bad_address(text):
    with pytest.raises(ValueError, match=r"\[HOST:\]PORT|0-65535"):
        LiveOptions.parse(text)


def test_cli_refuses_a_bad_address(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "srarm_twin", "run", "--live", "port", "--out", str(tmp_path)],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "--live expects [HOST:]PORT" in proc.stderr


def test_a_port_in_use_is_one_line_and_no_log(tmp_path):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        proc = subprocess.run([sys.executable, "-m", "srarm_twin", "run", "--live", str(port), "--duration", "0.1",
                               "--out", str(tmp_path / "run")], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert f"cannot listen on 127.0.0.1:{port}" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "run" / "run.mcap").exists()


def test_a_listener_beyond_localhost_is_announced_loudly():
    import io

    stream = io.StringIO()
    with LiveView(LiveOptions(host="0.0.0.0", port=0), period=1e-3, stream=stream) as view:
        assert view.port > 0
    assert "!!! live view listening on ws://0.0.0.0:" in stream.getvalue()
    quiet = io.StringIO()
    LiveView(LiveOptions(port=0), period=1e-3, stream=quiet).close()
    assert "!!!" not in quiet.getvalue() and "ws://127.0.0.1:" in quiet.getvalue()


# --------------------------------------------------------------------------- a live twin run
@pytest.mark.realtime  # paced to the wall clock; 'dropped == 0' holds while the viewer has a core to read on
def test_live_run_carries_the_log(tmp_path):
    """Every channel decodes against its advertised schema, which is the log's; every number is
    the log's at the same tick; the FrameTransform angle is the logged measurement's angle."""
    out = tmp_path / "run"
    viewer = watch_run(out, "--live", "0", duration=2.0)
    viewer.join()
    summary = json.loads((out / "summary.json").read_text())
    live = summary["live"]
    assert live["viewers"] == 1 and live["dropped"] == 0
    assert live["frames"] == 2000 // live["stride"] == live["published"]

    schemas = log_schemas(out / "run.mcap")
    advertised = {c["topic"]: c for c in viewer.channels.values()}
    assert set(advertised) == set(TOPICS) == set(schemas)
    for topic, c in advertised.items():
        assert c["encoding"] == "json" and c["schemaEncoding"] == "jsonschema"
        assert (c["schemaName"], json.loads(c["schema"])) == schemas[topic], topic

    run = load_run(out / "run.mcap")
    period_ns = 1_000_000
    logged = {topic: dict(zip((run.time(topic) * 1e9).round().astype(np.int64) // period_ns,
                              range(len(run.time(topic))))) for topic in TOPICS[:5]}
    geometry = foxglove.ArmGeometry.from_params(load_params("thesis-square"))
    seen: dict[str, int] = {}
    for topic, stamp, payload in viewer.messages:
        message = json.loads(payload)
        jsonschema.validate(message, json.loads(advertised[topic]["schema"]))
        seen[topic] = seen.get(topic, 0) + 1
        assert stamp % period_ns == 0
        tick = stamp // period_ns
        if topic in ("/srarm/reference", "/srarm/measurement") or (topic == "/srarm/command" and tick < 2000):
            assert message["volts"] == run[topic]["volts"][logged[topic][tick]]
        elif topic == "/srarm/command":  # the stop: 0 V at the first tick not run, as logged
            assert message["volts"] == 0.0 == run[topic]["volts"][-1] and tick == 2000
        elif topic == "/srarm/controller":
            i = logged[topic][tick]
            assert message["error"] == run[topic]["error"][i]
            assert message["weights"] == run[topic]["weights"][i].tolist()
        elif topic == "/srarm/twin":
            assert message["q"] == run[topic]["q"][logged[topic][tick]]
        elif topic == "/srarm/transform":
            y = run["/srarm/measurement"]["volts"][logged["/srarm/measurement"][tick]]
            assert angle_of(message) == pytest.approx(float(geometry.angle(y)), abs=1e-12)
            assert message["translation"] == {"x": 0.0, "y": 0.0, "z": foxglove.HINGE[2]}
        elif topic == "/srarm/transform_true":
            assert angle_of(message) == pytest.approx(run["/srarm/twin"]["q"][logged["/srarm/twin"][tick]],
                                                      abs=1e-12)
        elif topic == "/srarm/event":
            assert message["kind"] == "stop" and message["reason"] == "completed" and tick == 2000
    assert set(seen) == set(TOPICS)
    assert seen["/srarm/measurement"] >= 0.8 * live["published"]  # the viewer joined at the start
    assert seen["/srarm/scene"] >= 1 and seen["/srarm/event"] == 1
    # paced and watched, the run is the one without --live: its rerun (no --live) matches bit for bit
    again = subprocess.run([sys.executable, "-m", "srarm_twin", "rerun", str(out / "run.mcap"), "--out",
                            str(tmp_path / "again"), "--no-plots", "--check"], cwd=ROOT, capture_output=True,
                           text=True, timeout=120)
    assert again.returncode == 0 and "identical to the original's, bit for bit" in again.stdout, again.stdout


@pytest.mark.realtime  # 8 s paced to the wall clock: the claim is about the pacing (behind, missed)
def test_a_stuck_viewer_costs_live_frames_only(tmp_path):
    """A viewer that stops reading: the run completes, no tick skipped and not held behind (the
    paced clock's own count), its log is complete, the view's counts add up, and the viewer
    missed what the server dropped for it (the SDK drops a slow viewer's oldest messages)."""
    out = tmp_path / "run"
    # every tick published, 8 s: ~6 MB, more than the sockets (4 MB) and the server's backlog hold
    viewer = watch_run(out, "--live", "0", "--live-rate", "1000", duration=8.0, stall_after=20)
    viewer.resume.set()
    viewer.join()
    summary = json.loads((out / "summary.json").read_text())
    assert (summary["stop"]["reason"], summary["stop"]["ticks"]) == ("completed", 8000)
    live = summary["live"]
    assert live["viewers"] == 1 and live["stuck_viewer"] is True
    assert live["frames"] == 8000 == live["published"] + live["dropped"]
    pacing = live["pacing"]
    assert pacing["ticks"] == 8000 and pacing["missed"] == 0
    # the viewer stalls a few ms into the run: a loop held by it would be behind for the rest of
    # the run (~8000); a loaded 2-core machine puts some hundreds a period behind anyway
    assert pacing["behind"] < 0.5 * 8000, pacing
    run = load_run(out / "run.mcap")
    assert len(run["/srarm/measurement"]["volts"]) == 8000 and len(run["/srarm/command"]["volts"]) == 8001
    assert np.array_equal(np.round(run.time("/srarm/measurement") * 1e3), np.arange(8000))  # no tick missing
    # 7 messages a frame (and the scenes): the viewer got fewer, the server dropped the rest
    assert len(viewer.messages) < 7 * live["published"]


@pytest.mark.realtime  # paced to the wall clock, stopped by the viewer
def test_read_only_unless_asked_and_a_viewer_stop_is_a_ctrl_c(tmp_path):
    """Without --live-stop the server offers no capability (nothing to publish, call or set);
    with it, the one parameter srarm.stop = true ends the run as SIGINT does: "interrupted",
    0 V logged at the first tick not run, the same stop event."""
    out = tmp_path / "plain"
    viewer = watch_run(out, "--live", "0", duration=0.5)
    viewer.join()
    info = next(op for op in viewer.texts if op["op"] == "serverInfo")
    assert info["capabilities"] == []

    out = tmp_path / "stopped"
    stop = {"op": "setParameters", "parameters": [{"name": "srarm.stop", "value": True}], "id": "stop"}
    viewer = watch_run(out, "--live", "0", "--live-stop", duration=60.0, send_after=(50, stop),
                       exit_code=128 + signal.SIGINT)   # as on Ctrl-C
    viewer.join()
    info = next(op for op in viewer.texts if op["op"] == "serverInfo")
    assert set(info["capabilities"]) == {"parameters", "parametersSubscribe"}
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stop"]["reason"] == "interrupted" and summary["stop"]["signal"] == "SIGINT"
    assert 0 < summary["stop"]["ticks"] < 60000 and summary["live"]["stop_requests"] == 1
    run = load_run(out / "run.mcap")
    ticks = summary["stop"]["ticks"]
    assert len(run["/srarm/measurement"]["volts"]) == ticks and run["/srarm/command"]["volts"][-1] == 0.0
    assert round(run.time("/srarm/command")[-1] * 1e3) == ticks
    logged = run.stop_event()
    assert logged["reason"] == "interrupted" and logged["tick"] == ticks
    live_stop = [json.loads(p) for topic, _, p in viewer.messages if topic == "/srarm/event"]
    assert live_stop == [{k: logged[k] for k in ("tick", "kind", "reason", "detail")}]


@pytest.mark.realtime
def test_hw_run_and_the_emulator_publish_live(tmp_path):
    """`hw run --live` through the emulator, itself `emulate --live`: the host's view counts a
    frame per stride of its ticks; the emulator's view carries what the device has (no
    reference, no controller), each message valid against its schema."""
    from hardware import OverrunPolicy
    from srarm_twin.plant.emulator import Emulator
    from srarm_twin.experiments.experiment import RunConfig
    from srarm_twin.experiments.hw import HardwareOptions, run_hardware

    lab = load_params("lab-arm")
    with Emulator(lab) as emu:
        emu.live = LiveView(LiveOptions(port=0), period=emu.period, params=lab, reference=False,
                            truth=emu.twin.truth())
        viewer = LiveClient(emu.live.url)
        assert viewer.connected.wait(10)
        emu.start()
        out = run_hardware(RunConfig(scenario="step", params="lab-arm", duration=1.0, out=tmp_path, plots=False),
                           HardwareOptions(daq=f"{emu.url}?timeout=0.5&watchdog_ms=500", override_interlock=True,
                                           policy=OverrunPolicy.never(), live=False, estop_keys=None,
                                           estop_signals=(), watchdog=0.5),
                           live=LiveOptions(port=0))
        time.sleep(0.1)
        emu.live.close()
    viewer.join()
    assert out.result.completed
    live = out.summary["live"]
    assert live["published"] == live["frames"] and live["dropped"] == 0
    assert abs(live["frames"] - out.result.ticks // live["stride"]) <= 1 + out.result.missed // live["stride"]
    advertised = {c["topic"]: json.loads(c["schema"]) for c in viewer.channels.values()}
    assert set(advertised) == set(TOPICS) - {"/srarm/reference", "/srarm/controller"}
    seen = {topic for topic, _, _ in viewer.messages}
    assert seen >= {"/srarm/measurement", "/srarm/command", "/srarm/twin", "/srarm/transform", "/srarm/scene"}
    for topic, _, payload in viewer.messages:
        jsonschema.validate(json.loads(payload), advertised[topic])


def test_a_stuck_publisher_drops_frames_and_never_holds_the_loop(monkeypatch):
    """When the publisher cannot hand frames to the server (its log call blocks), record()
    still returns at once: QUEUE_FRAMES frames wait, each later one is dropped and counted."""
    gate = threading.Event()
    with LiveView(LiveOptions(port=0, rate=1000.0), period=1e-3) as view:
        monkeypatch.setattr(view, "_publish", lambda item: gate.wait())
        time.sleep(0.05)  # the publisher takes nothing yet: it wakes every period
        state = {"error": 0.1, "weights": np.arange(10.0)}
        for k in range(500):
            view.record(k, 1.0, 0.5, 0.2, state, None)
        taken_before_block = 500 - view.dropped - QUEUE_FRAMES
        gate.set()
    assert view.frames == 500
    assert 0 <= taken_before_block <= 2  # at most the batch the publisher took as it blocked
    assert view.dropped == 500 - QUEUE_FRAMES - taken_before_block


@pytest.mark.realtime
def test_wall_paced_holds_ticks_to_the_wall_clock_and_skips_none():
    """A fake time source: each tick waits until k·period; a tick that comes late runs at
    once and is counted behind when a whole period late."""
    from hardware import StepClock

    now = [0]
    sleeps: list[float] = []

    def sleep(s: float) -> None:
        sleeps.append(s)
        now[0] += round(s * 1e9)

    clock = WallPaced(StepClock(1e-3), now_ns=lambda: now[0], sleep=sleep)
    clock.start()
    assert clock.tick() == 1 and now[0] == 1_000_000
    now[0] += 2_500_000                       # the tick's work took 2.5 periods
    assert clock.tick() == 2 and sleeps[-1] == pytest.approx(1e-3)  # tick 2 was due at 2 ms: now 3.5 ms
    assert clock.tick() == 3 and len(sleeps) == 1                    # 3 ms is past: no wait
    assert clock.tick() == 4 and sleeps[-1] == pytest.approx(0.5e-3)
    assert clock.stats.missed == 0 and clock.stats.behind == 1 and clock.stats.ticks == 4


# --------------------------------------------------------------------------- no listener without --live
def _listening(pid: int) -> list:
    try:
        return [c for c in psutil.Process(pid).net_connections(kind="inet") if c.status == psutil.CONN_LISTEN]
    except (psutil.NoSuchProcess, psutil.ZombieProcess):
        return []


def _listeners_during(proc: subprocess.Popen) -> tuple[list, int]:
    """Every listening socket of proc seen while it ran, and how many polls saw it running."""
    found, polls = [], 0
    while proc.poll() is None:
        found += _listening(proc.pid)
        polls += 1
        time.sleep(0.02)
    return found, polls


def test_no_port_is_open_without_live(tmp_path):
    proc = start_run(tmp_path / "quiet", duration=3.0)  # start-up, loop, log and summary: polled throughout
    quiet, polls = _listeners_during(proc)
    assert proc.returncode == 0 and polls >= 10
    assert quiet == []
    # the same check sees the listener of a --live run, bound to 127.0.0.1 only
    proc = start_run(tmp_path / "live", "--live", "0", duration=1.0)
    loud, _ = _listeners_during(proc)
    assert proc.returncode == 0
    assert loud and {c.laddr.ip for c in loud} == {"127.0.0.1"}
