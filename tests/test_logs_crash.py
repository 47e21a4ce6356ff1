"""Crash safety: SIGKILL midway loses at most about one chunk (~1 s), SIGINT/SIGTERM finish the file."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from srarm_twin.logs.reader import TruncatedLogWarning, load_run

# Runs the loop with a RunLogger and kills itself (or its whole process group) with SIGKILL
# right after logging tick K: the precise form of "kill -9 midway". With "wait" the writer
# process is up before the first chunk is handed over (as on hardware, where the first chunk
# comes after 1 s of wall time): it writes every chunk. With "drain" the kill waits until every
# chunk handed over is in the file (no race between the kill and the writer). Just before the
# kill it notes in state.json whether the writer process had the file.
KILLER = textwrap.dedent("""
    import json, os, signal, sys, time
    from pathlib import Path
    from srarm_twin.experiments.experiment import RunConfig, prepare, run_metadata
    from srarm_twin.experiments.loop import run_loop
    from srarm_twin.logs.runlog import RunLogger
    from srarm_twin.plant.daq import open_twin_daq

    mode, out, kill_at, who, wait = sys.argv[1], Path(sys.argv[2]), int(sys.argv[3]), sys.argv[4], sys.argv[5]
    config = RunConfig(scenario="square", duration=30.0, out=out, plots=False, command_line="crash test")
    prep = prepare(config)
    daq = open_twin_daq(prep.params, prep.period)
    log = RunLogger(out / "run.mcap", period=prep.period, metadata=run_metadata(prep, daq, config),
                    flush_every=1000, writer=mode)

    class Killing:
        def record(self, tick, *rest):
            log.record(tick, *rest)
            if wait != "no" and tick == 500:
                assert log._sink._ready.wait(30), "the writer process did not start"
            if tick == kill_at:
                if wait == "drain":
                    assert log._sink.drain(60), "the writer did not write the chunks handed over"
                (out / "state.json").write_text(json.dumps({"handed_over": getattr(log._sink, "handed_over", None)}))
                os.killpg(0, signal.SIGKILL) if who == "group" else os.kill(os.getpid(), signal.SIGKILL)

        def stopped(self, *args):
            log.stopped(*args)

    run_loop(prep.controller, daq, daq.native_clock(prep.period), prep.references, recorder=Killing())
    log.close()
""")


def _killed_run(tmp_path: Path, mode: str, kill_at: int, who: str, wait: str = "no") -> Path:
    done = subprocess.run([sys.executable, "-c", KILLER, mode, str(tmp_path), str(kill_at), who, wait],
                          start_new_session=True, capture_output=True, text=True, timeout=120)
    assert done.returncode == -signal.SIGKILL, done.stderr
    if who == "group":
        return tmp_path / "run.mcap"
    for _ in range(400):  # the orphaned writer process finishes the file on its own: wait for its footer
        data = (tmp_path / "run.mcap").read_bytes()
        if data.endswith(b"\x89MCAP0\r\n") and len(data) > 16:
            break
        time.sleep(0.05)
    return tmp_path / "run.mcap"


def _handed_over(tmp_path: Path) -> bool | None:
    return json.loads((tmp_path / "state.json").read_text())["handed_over"]


def _ticks(run) -> np.ndarray:
    return run.log_times_ns["/srarm/measurement"] // 1_000_000


@pytest.mark.parametrize("mode", ["inline", "process"])
def test_sigkill_of_the_whole_process_group_loses_at_most_the_chunks_in_flight(tmp_path, mode):
    kill_at = 2990  # mid-chunk: ticks 2000..2990 are buffered, not yet written
    path = _killed_run(tmp_path, mode, kill_at, "group")
    with pytest.warns(TruncatedLogWarning, match="truncated log"):
        run = load_run(path)
    ticks = _ticks(run)
    assert len(ticks) and np.array_equal(ticks, np.arange(len(ticks))), "contiguous from tick 0"
    assert len(ticks) % 1000 == 0, "only whole chunks"
    lost = kill_at + 1 - len(ticks)
    # inline writes each chunk as it fills: only the chunk in progress is lost. Process mode this
    # early in a twin run (~0.15 s of wall time) writes on its thread or just handed the file to the
    # child, either of which may still be at the previous chunk when everything dies; the loop gets
    # a buffer set back only once its chunk is in the file, so at most two chunks.
    assert 0 < lost <= (1000 if mode == "inline" else 2000)
    assert run.recovery.truncated and not run.recovery.stopped
    assert run.recovery.planned_duration == pytest.approx(30.0)


def test_sigkill_of_the_group_once_the_writer_process_writes_loses_at_most_two_chunks(tmp_path):
    kill_at = 4990
    path = _killed_run(tmp_path, "process", kill_at, "group", wait="wait")
    assert _handed_over(tmp_path), "the writer process had the file"
    with pytest.warns(TruncatedLogWarning, match="truncated log"):
        run = load_run(path)
    ticks = _ticks(run)
    assert np.array_equal(ticks, np.arange(len(ticks))) and len(ticks) % 1000 == 0
    # the chunk in progress, and at most the one the child was writing: a buffer set comes back
    # to the loop only once the child said its chunk is in the file
    assert 0 < kill_at + 1 - len(ticks) <= 2000


def test_sigkill_of_the_group_after_the_writer_caught_up_loses_only_the_chunk_in_progress(tmp_path):
    path = _killed_run(tmp_path, "process", 4990, "group", wait="drain")
    with pytest.warns(TruncatedLogWarning, match="truncated log"):
        run = load_run(path)
    assert np.array_equal(_ticks(run), np.arange(4000))


def test_sigkill_of_the_run_process_alone_the_writer_finishes_the_file(tmp_path):
    kill_at = 3990
    path = _killed_run(tmp_path, "process", kill_at, "self", wait="drain")
    assert _handed_over(tmp_path)
    with warnings.catch_warnings():
        warnings.simplefilter("error", TruncatedLogWarning)  # a complete, indexed file
        run = load_run(path)
    ticks = _ticks(run)
    assert np.array_equal(ticks, np.arange(3000)), "every chunk handed over before the kill"
    assert not run.recovery.truncated and "writer process wrote the summary" in run.recovery.note
    from mcap.reader import make_reader
    with open(path, "rb") as f:
        assert make_reader(f).get_summary().statistics.message_count > 0


def _start_cli_run(out: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "srarm_twin", "run", "--scenario", "square", "--duration", "600",
                             "--out", str(out), "--no-plots"], start_new_session=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _wait_for_growth(proc: subprocess.Popen, path: Path, size: int, timeout: float = 90.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and path.stat().st_size >= size:
            return
        if proc.poll() is not None:
            raise AssertionError(f"the run ended early: {proc.stderr.read().decode()[-500:]}")
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)
    raise AssertionError(f"{path} did not grow to {size} bytes")


def test_kill_9_a_long_cli_run_midway(tmp_path):
    proc = _start_cli_run(tmp_path)
    try:
        _wait_for_growth(proc, tmp_path / "run.mcap", 1_500_000)  # a few 1 s chunks
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate(timeout=30)
    with pytest.warns(TruncatedLogWarning):
        run = load_run(tmp_path / "run.mcap")
    ticks = _ticks(run)
    assert len(ticks) >= 3000 and len(ticks) % 1000 == 0
    assert np.array_equal(ticks, np.arange(len(ticks)))
    assert run.recovery.truncated and run.recovery.planned_duration == pytest.approx(600.0)
    assert f"{run.recovery.last_time:.3f} s of a planned 600.000 s" in run.recovery.note
    assert len(run.time("/srarm/transform")) == len(ticks) and run.metadata["srarm"]["scenario"]


@pytest.mark.parametrize("sig, to_group", [(signal.SIGINT, True), (signal.SIGTERM, False)],
                         ids=["sigint-ctrl-c", "sigterm"])
def test_interrupt_midway_leaves_a_complete_indexed_file_ending_at_0_V(tmp_path, sig, to_group):
    proc = _start_cli_run(tmp_path)
    try:
        _wait_for_growth(proc, tmp_path / "run.mcap", 1_500_000)
        (os.killpg if to_group else os.kill)(proc.pid, sig)  # Ctrl-C signals the whole group
        _, err = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 128 + sig, err.decode()[-500:]  # `run` exits 128 + N when signal N stopped it
    from mcap.reader import make_reader
    with open(tmp_path / "run.mcap", "rb") as f:
        summary = make_reader(f, validate_crcs=True).get_summary()
        assert summary is not None and summary.chunk_indexes and summary.statistics.message_count > 0
    with warnings.catch_warnings():
        warnings.simplefilter("error", TruncatedLogWarning)
        run = load_run(tmp_path / "run.mcap")
    assert run.recovery is None
    stop = run.stop_event()
    assert stop["reason"] == "interrupted" and signal.Signals(sig).name in stop["detail"]
    n = len(run.time("/srarm/measurement"))
    assert n >= 3000
    # the contract, exactly: each per-tick topic once at every tick 0..n-1, and the command once
    # more, 0 V, at tick n, the first tick not run (never a second command at a logged tick)
    for topic in ("/srarm/reference", "/srarm/measurement", "/srarm/controller", "/srarm/twin", "/srarm/transform"):
        assert np.array_equal(run.log_times_ns[topic], np.arange(n) * 1_000_000), topic
    assert stop["tick"] == n
    assert np.array_equal(run.log_times_ns["/srarm/command"], np.arange(n + 1) * 1_000_000)
    assert run["/srarm/command"]["volts"][-1] == 0.0
    assert run.log_times_ns["/srarm/event"][-1] == n * 1_000_000
