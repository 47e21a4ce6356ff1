"""What the loop thread hands the writer and how: buffer sets, the writer process, the stop tick.

The loop thread must only copy numbers and, at a chunk boundary, swap buffer sets; these tests
check that the assembly never runs on it, that the writer process exists before the first
tick and takes the file, that it leaves a hardware run's CPU pin and SCHED_FIFO behind, that
a writer dying mid-run is an error rather than a hang, and the stop-tick contract.
"""

from __future__ import annotations

import json
import os
import signal
import threading
import warnings

import numpy as np
import pytest

from srarm_twin.logs import foxglove

from srarm_twin.logs import logsink

from srarm_twin.logs import logwriter
from srarm_twin.logs.logwriter import LogWriteError
from srarm_twin.logs.reader import TruncatedLogWarning, load_run
from srarm_twin.logs.runlog import RunLogger, _scene_pieces

TRUTH_KEYS = ("q", "qdot", "current", "torque")


def _values(n: int, seed: int = 3) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {"r": rng.normal(size=n), "y": rng.normal(size=n), "u": rng.normal(size=n),
            "w": rng.normal(size=(n, 6)), "truth": rng.normal(size=(n, 4))}


def _record(log: RunLogger, v: dict[str, np.ndarray], ticks, on_tick=None) -> None:
    for k in ticks:
        log.record(int(k), float(v["r"][k]), float(v["y"][k]), float(v["u"][k]),
                   {"error": float(v["r"][k] - v["y"][k]), "weights": v["w"][k]},
                   dict(zip(TRUTH_KEYS, v["truth"][k].tolist())))
        if on_tick is not None:
            on_tick(int(k))


def _assert_logged(path, v: dict[str, np.ndarray], n: int) -> None:
    run = load_run(path)
    assert run.recovery is None
    assert run["/srarm/measurement"]["volts"].tobytes() == v["y"][:n].tobytes()
    assert run["/srarm/command"]["volts"][:n].tobytes() == v["u"][:n].tobytes()
    assert run["/srarm/controller"]["weights"].tobytes() == v["w"][:n].tobytes()
    assert run["/srarm/twin"]["torque"].tobytes() == v["truth"][:n, 3].copy().tobytes()
    q = (v["y"][:n] - 0.0) / (10.0 / np.pi)  # the default arm's potentiometer
    assert run["/srarm/transform"]["rotation.y"].tobytes() == np.sin(q / 2).tobytes()
    assert len(run.time("/srarm/scene")) == -(-n // 100)


@pytest.mark.parametrize("writer", ["thread", "process"])
def test_the_loop_thread_never_assembles_and_reuses_two_buffer_sets(tmp_path, monkeypatch, writer):
    calls: list[str] = []
    real = logwriter.assemble_batch

    def spy(*args, **kwargs):
        calls.append(threading.current_thread().name)
        return real(*args, **kwargs)

    monkeypatch.setattr(logwriter, "assemble_batch", spy)
    monkeypatch.setattr(logsink, "assemble_batch", spy)
    n, v = 1000, _values(1000)
    with RunLogger(tmp_path / "run.mcap", period=1e-3, flush_every=100, writer=writer) as log:
        sets: set[int] = set()
        if writer == "process":
            assert log._sink._proc is not None, "the writer process starts with the logger"
            assert log._sink._ready.wait(60), "the writer process did not come up"
        _record(log, v, range(n), on_tick=lambda k: sets.add(id(log._bufs)))
        assert log._sink.drain(60)
        if writer == "process":
            assert log._sink.handed_over
        log.stopped(n, "completed", "")
    assert len(sets) == RunLogger.BUFFER_SETS, "preallocated buffer sets, swapped, never reallocated"
    assert threading.main_thread().name not in calls
    if writer == "process":
        assert calls == [], "the child process assembles every chunk"
    else:
        assert calls and set(calls) == {"srarm-log-writer"}
    _assert_logged(tmp_path / "run.mcap", v, n)
    end = load_run(tmp_path / "run.mcap").metadata["srarm.log.end"]
    assert end["ticks"] == str(n) and end["chunks"] == "10" and int(end["boundary_waits"]) >= 0


def test_a_buffer_set_lost_mid_hand_over_is_replaced_not_waited_for(tmp_path):
    n, v = 300, _values(300)
    with RunLogger(tmp_path / "run.mcap", period=1e-3, flush_every=100, writer="inline") as log:
        _record(log, v, range(1))
        log._free.get_nowait()  # as if an interrupt struck between taking a set and handing the other over
        _record(log, v, range(1, n))
        log.stopped(n, "completed", "")
    _assert_logged(tmp_path / "run.mcap", v, n)


def test_a_writer_process_that_dies_mid_run_is_an_error_not_a_hang(tmp_path):
    v = _values(2000)
    log = RunLogger(tmp_path / "run.mcap", period=1e-3, flush_every=100, writer="process")
    assert log._sink._ready.wait(60)
    _record(log, v, range(300))
    assert log._sink.drain(60) and log._sink.handed_over
    os.kill(log._sink._proc.pid, signal.SIGKILL)
    log._sink._proc.wait(30)
    with pytest.raises(LogWriteError, match="log writer"):
        _record(log, v, range(300, 2000))
        log.close()
    with pytest.raises(LogWriteError):
        log.close()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TruncatedLogWarning)
        run = load_run(tmp_path / "run.mcap")
    ticks = run.log_times_ns["/srarm/measurement"] // 1_000_000
    assert np.array_equal(ticks, np.arange(len(ticks))) and len(ticks) >= 300


def _spawn_from(tmp_path, tune) -> logsink._QueuedSink:
    """Open a process sink from a thread tuned by tune() (as a hardware run's loop thread is)."""
    out: dict = {}

    def spawn() -> None:
        try:
            tune()
        except PermissionError as exc:
            out["skip"] = str(exc)
            return
        out["sink"] = logsink.open_sink(tmp_path / "t.mcap", mode="process")

    t = threading.Thread(target=spawn)
    t.start()
    t.join()
    if "skip" in out:
        pytest.skip(f"not permitted here: {out['skip']}")
    sink = out["sink"]
    assert sink._ready.wait(60), "the writer process did not come up"
    return sink


@pytest.mark.skipif(not hasattr(os, "sched_getaffinity"), reason="no CPU affinity on this OS")
def test_writer_process_leaves_the_loops_cpu_pin_and_is_niced(tmp_path):
    cpus = os.sched_getaffinity(0)
    if len(cpus) < 2:
        pytest.skip("one CPU: there is no pin to leave")
    pinned = {min(cpus)}
    sink = _spawn_from(tmp_path, lambda: os.sched_setaffinity(0, pinned))  # this thread only (Linux)
    try:
        pid = sink._proc.pid
        assert os.sched_getaffinity(pid) >= cpus, "widened to all CPUs"
        assert os.getpriority(os.PRIO_PROCESS, pid) >= min(19, os.getpriority(os.PRIO_PROCESS, 0) + 5)
        assert os.sched_getscheduler(pid) == os.SCHED_OTHER
    finally:
        sink.close()


@pytest.mark.skipif(not hasattr(os, "SCHED_FIFO"), reason="no SCHED_FIFO on this OS")
def test_writer_process_leaves_sched_fifo(tmp_path):
    def fifo() -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))  # this thread only (Linux)
        except OSError as exc:
            raise PermissionError(f"SCHED_FIFO: {exc}") from None

    sink = _spawn_from(tmp_path, fifo)
    try:
        assert os.sched_getscheduler(sink._proc.pid) == os.SCHED_OTHER
    finally:
        sink.close()


def test_stop_at_a_tick_already_logged_moves_to_the_next_tick(tmp_path):
    """The contract: one message per topic per tick; the 0 V at the first tick not run."""
    v = _values(20)
    cases = {"same": (9, 10), "earlier": (4, 10), "next": (10, 10), "after a gap": (15, 15)}
    for name, (told, expect) in cases.items():
        path = tmp_path / f"{name}.mcap"
        with RunLogger(path, period=1e-3, flush_every=7, writer="inline") as log:
            _record(log, v, range(10))
            log.stopped(told, "interrupted", "stopped by SIGINT")
        run = load_run(path)
        t = run.log_times_ns["/srarm/command"] // 1_000_000
        assert list(t) == list(range(10)) + [expect], name
        assert run["/srarm/command"]["volts"][-1] == 0.0
        assert run.stop_event()["tick"] == expect, name
    with RunLogger(tmp_path / "none.mcap", period=1e-3, writer="inline") as log:
        log.stopped(0, "error", "before the first tick")
    run = load_run(tmp_path / "none.mcap")
    assert list(run.log_times_ns["/srarm/command"]) == [0] and run.stop_event()["tick"] == 0


@pytest.mark.parametrize("truth", [False, True])
def test_the_writers_scene_is_foxgloves_scene_at_the_chunk_time(truth):
    geom = foxglove.ArmGeometry(length=0.4, tip_mass=0.1)
    pieces = _scene_pieces(geom, truth)
    for t_ns in (0, 999_999_999, 1_000_000_000, 123_456_789_012):
        assert logwriter._stamp_json(t_ns).join(pieces) == json.dumps(foxglove.arm_scene(t_ns, geom, truth=truth)).encode()


def test_frames_carry_numpy_buffers_out_of_band(tmp_path):
    a = np.arange(1000, dtype=np.float64)
    with open(tmp_path / "f", "wb") as f:
        logwriter.write_frame(f, ("chunk", ({"x": a, "tick": a[:10].astype(np.int64)}, [{"k": "v"}])))
        logwriter.write_frame(f, ("finish", ()))
    data = (tmp_path / "f").read_bytes()
    assert a.tobytes() in data, "the array's bytes go into the frame as they are"
    with open(tmp_path / "f", "rb") as f:
        op, (bufs, extra) = logwriter.read_frame(f)
        assert op == "chunk" and np.array_equal(bufs["x"], a) and bufs["tick"].dtype == np.int64
        assert extra == [{"k": "v"}]
        assert logwriter.read_frame(f) == ("finish", ())
        assert logwriter.read_frame(f) is None
    with open(tmp_path / "g", "wb") as f:
        f.write(data[:-100])  # cut short: the reader says end of file, not garbage
    with open(tmp_path / "g", "rb") as f:
        assert logwriter.read_frame(f) is None


def test_run_loop_starts_the_clock_once_the_writer_process_has_the_file(tmp_path, monkeypatch):
    """run_loop calls the recorder's ready() before the clock starts, so the child encodes every
    chunk from the first one on: none is assembled in the run's process, none waits for its start."""
    from controllers.afir import AFIRController
    from srarm_twin.core.params import load_params
    from srarm_twin.experiments.loop import run_loop
    from srarm_twin.plant.daq import LockstepClock, open_twin_daq

    calls, order = [], []
    real_assemble, real_ready, real_start = logwriter.assemble_batch, RunLogger.ready, LockstepClock.start

    def assemble(*args, **kwargs):
        calls.append(threading.current_thread().name)
        return real_assemble(*args, **kwargs)

    def ready(self, timeout=10.0):
        order.append(("ready", real_ready(self, 120.0), self._sink.handed_over))  # generous: a loaded machine
        return order[-1][1]

    def start(self):
        order.append(("clock", None, None))
        return real_start(self)

    monkeypatch.setattr(logsink, "assemble_batch", assemble)
    monkeypatch.setattr(RunLogger, "ready", ready)
    monkeypatch.setattr(LockstepClock, "start", start)
    daq = open_twin_daq(load_params("thesis-square"), 1e-3)
    refs = np.where(np.arange(1500) < 750, 3.0, -3.0)
    with RunLogger(tmp_path / "run.mcap", period=1e-3, flush_every=250, writer="process") as log:
        assert run_loop(AFIRController(None, dt=1e-3), daq, daq.native_clock(1e-3), refs, recorder=log).completed
    assert order == [("ready", True, True), ("clock", None, None)]
    assert calls == [], "the child process assembles every chunk"
    run = load_run(tmp_path / "run.mcap")
    assert run.recovery is None and len(run.time("/srarm/measurement")) == len(refs)
