"""Where a log's chunks are assembled, encoded and written: right there, on a thread, or in a child process.

  sink = open_sink("run.mcap", mode="process")     # or "thread", "inline"
  sink.submit("schema", 1, "srarm.Volts", "jsonschema", b"{...}")
  sink.submit("channel", 1, "/srarm/command", 1, "json", {})
  sink.submit_chunk(layout, buffers, n, loose, release)   # see logwriter.assemble_batch
  sink.close()                                     # summary, index, footer; raises on failure

The buffers handed to submit_chunk stay the sink's until it calls release() (from its own
thread), once their chunk is in the file: the logger's backpressure. "inline" works inside
submit_chunk; "thread" and "process" put the operation on an unbounded queue (never waits).
Why and how ("process" hands the open file to logwriter.child_main), and what a crash loses:
docs/ARCHITECTURE.md, "Logs".
"""

from __future__ import annotations

import collections
import contextlib
import inspect
import os
import queue
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from srarm_twin.logs import logwriter
from srarm_twin.logs.logwriter import LogWriteError, McapChunkWriter, _dispatch, assemble_batch, write_frame

MODES = ("inline", "thread", "process")

#: release(): the sink is done with the buffers of a chunk (its chunk is in the file).
Release = Callable[[], None]


class _InlineSink:
    """Runs every operation on the caller's thread."""

    def __init__(self, path: Path) -> None:
        self._writer = McapChunkWriter(path)

    def submit(self, op: str, *args: Any) -> None:
        _dispatch(self._writer, op, args)

    def submit_chunk(self, layout: Mapping[str, Any], buffers: Any, n: int, loose: list,
                     release: Release | None = None) -> None:
        try:
            self._writer.write_batch(assemble_batch(layout, buffers, n, loose))
        finally:
            if release is not None and buffers is not None:
                release()

    def check(self) -> None:
        """Raise LogWriteError if writing failed (inline: it raised already)."""

    def drain(self, timeout: float | None = None) -> bool:
        """Wait until everything submitted is in the file (inline: it is)."""
        return True

    def close(self) -> None:
        try:
            self._writer.finish()
        finally:
            self._writer.close()


def _bootstrap_code() -> str:
    """The child's -c program: leave real-time scheduling before the imports, then load logwriter
    from its file under its own name (not the package: that would import mujoco and friends)."""
    return ("import contextlib, os\n" + inspect.getsource(logwriter.leave_realtime) + "\nleave_realtime()\n"
            "import importlib.util as u, sys\n"
            f"s = u.spec_from_file_location({logwriter.__name__!r}, sys.argv[1])\n"
            "m = u.module_from_spec(s); sys.modules[s.name] = m; s.loader.exec_module(m); m.child_main()\n")


def _child_environment() -> dict[str, str]:
    """This process's environment, with glibc's malloc told to keep a chunk's few-MB buffers on
    its heap (mallopt(3): below 32 MiB no mmap, free memory kept up to 64 MiB). By default each
    chunk's arrays are mapped afresh and page-faulted in: a quarter to a third of the child's
    time per chunk. Other C libraries ignore the names; a value the user set is kept."""
    env = dict(os.environ)
    env.setdefault("MALLOC_MMAP_THRESHOLD_", str(32 << 20))
    env.setdefault("MALLOC_TRIM_THRESHOLD_", str(64 << 20))
    return env


class _QueuedSink:
    """Operations run in order by a background thread; errors surface on the next submit/close.
    child ("process"): the thread encodes only until the child process (logwriter.child_main,
    started here, before the run) is ready, then hands it the file and pipes it every operation."""

    def __init__(self, path: Path, child: bool) -> None:
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._error: BaseException | None = None
        self._closed = self._closing = False
        self._done = threading.Condition()
        self._submitted = 0  # by the caller's thread
        self._handled = 0    # by the worker, under _done
        self._writer: McapChunkWriter | None = McapChunkWriter(path)
        self._ready = threading.Event()
        self._lock = threading.Lock()
        self._unacked: collections.deque[Release] = collections.deque()
        self._child_gone = not child
        self._proc: subprocess.Popen | None = None
        self._reader: threading.Thread | None = None
        self._thread = threading.Thread(target=self._work, name="srarm-log-writer", daemon=True)
        if child:
            self._spawn()
        self._thread.start()

    def _work(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            op, args, release = item
            try:
                if self._error is None:
                    release = self._run(op, args, release)
            except BaseException as exc:  # reported on the caller's next submit/close
                self._error = exc
            finally:
                if release is not None:
                    release()
                with self._done:
                    self._handled += 1
                    self._done.notify_all()

    def check(self) -> None:
        """Raise LogWriteError if writing failed."""
        self._raise()

    def submit(self, op: str, *args: Any, release: Release | None = None) -> None:
        self._raise()
        self._submitted += 1
        self._queue.put((op, args, release))

    def submit_chunk(self, layout: Mapping[str, Any], buffers: Any, n: int, loose: list,
                     release: Release | None = None) -> None:
        self.submit("chunk", layout, buffers, n, loose, release=release if buffers is not None else None)

    def drain(self, timeout: float | None = None) -> bool:
        """Wait until everything submitted so far is in the file (False: not within timeout s)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._done:
            while not (self._handled >= self._submitted and not self._unacked):
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    return False
                self._done.wait(0.5 if left is None else min(left, 0.5))
        return True

    @property
    def handed_over(self) -> bool:
        """Whether the child process writes the file now."""
        return self._writer is None

    def _spawn(self) -> None:
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-P", "-c", _bootstrap_code(), str(Path(logwriter.__file__).resolve())],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=_child_environment())
        except (OSError, ValueError, TypeError):  # no interpreter to start, no source to give it
            self._child_gone = True  # no child: the worker thread does it all
            return
        with contextlib.suppress(ImportError, OSError):  # a pipe that holds a whole chunk survives
            import fcntl                                  # this process: the child still reads it
            fcntl.fcntl(self._proc.stdin.fileno(), getattr(fcntl, "F_SETPIPE_SZ", 1031), 1 << 20)
        self._reader = threading.Thread(target=self._read_child, name="srarm-log-acks", daemon=True)
        self._reader.start()

    def _read_child(self) -> None:
        """"R" (ready), then one "W" per chunk written: release the oldest unacknowledged buffers."""
        out = self._proc.stdout
        try:
            if out.read(1) == b"R":
                self._ready.set()
                while out.read(1) == b"W":
                    with self._lock:
                        release = self._unacked.popleft() if self._unacked else None
                    if release is not None:
                        release()
                    with self._done:
                        self._done.notify_all()
        except (OSError, ValueError):
            pass
        finally:
            with self._lock:
                self._child_gone = True
                pending = list(self._unacked)
                self._unacked.clear()
            for release in pending:  # those chunks are lost with the child: free the buffers
                release()
            if self._writer is None and not self._closing and self._error is None:
                self._error = LogWriteError(f"the log writer process ended: {self._child_error()}")
            with self._done:
                self._done.notify_all()

    def _adopt(self) -> None:
        state = self._writer.export_state()
        self._writer = None
        try:
            write_frame(self._proc.stdin, ("adopt", (state,)))
        except OSError:  # the child just went away: go on writing here
            self._writer = McapChunkWriter.resume(state)

    def ready(self, timeout: float = 10.0) -> bool:
        """Wait (at most timeout s) until the child has the file, so that none of its start-up
        overlaps the run (False: it has not; the thread encodes until it has)."""
        deadline = time.monotonic() + timeout
        while not self._ready.wait(0.05):
            if self._child_gone or time.monotonic() > deadline:
                return False
        self.submit("hand over")
        return self.drain(max(0.0, deadline - time.monotonic())) and self.handed_over

    def _run(self, op: str, args: tuple, release: Release | None) -> Release | None:
        """Run one operation; returns the release still to call (None: the ack reader will)."""
        if self._writer is not None and self._ready.is_set() and not self._child_gone:
            self._adopt()
        if op == "hand over":  # `ready`'s: the adoption above was all of it
            return release
        if self._writer is not None:
            _dispatch(self._writer, op, args)
            return release
        entry = None
        if op == "chunk":
            layout, buffers, n, loose = args  # each buffer cut to its n rows: what is sent
            args = (layout, None if buffers is None else {k: v[:n] for k, v in buffers.items()}, n, loose)
            if release is not None:
                with self._lock:
                    if not self._child_gone:  # released by the reader on the child's "W" (or its end)
                        entry = release
                        self._unacked.append(entry)
        try:
            write_frame(self._proc.stdin, (op, args))
        except OSError:
            self._error = LogWriteError(f"the log writer process ended: {self._child_error()}")
            if entry is not None:
                with self._lock:
                    try:
                        self._unacked.remove(entry)  # still ours to release (identity: the one callable)
                    except ValueError:
                        return None  # the reader released it already
                return release
        return None if entry is not None else release

    def _raise(self) -> None:
        if self._error is not None:
            raise LogWriteError(f"log writer failed: {self._error}") from self._error

    def _child_error(self) -> str:
        if self._proc is None:
            return "it never started"
        try:
            self._proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            return "it stopped answering"
        lines = (self._proc.stderr.read() or b"").decode(errors="replace").strip().splitlines()
        return lines[-1] if lines else f"exit status {self._proc.returncode}"

    def _dismiss(self) -> None:
        """The child never took the file: send it away."""
        if self._proc is None:
            return
        self._proc.kill()
        self._proc.wait()
        if self._reader is not None:
            self._reader.join(timeout=10)
        for stream in (self._proc.stdin, self._proc.stdout, self._proc.stderr):
            with contextlib.suppress(OSError):
                stream.close()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = self._closing = True  # closing: the child's end after "finish" is no error
        self._queue.put(("finish", (), None))
        self._queue.put(None)
        self._thread.join()
        if self._writer is not None:  # never handed over: the worker finished the file here
            self._writer.close()
            self._dismiss()
            self._raise()
            return
        with contextlib.suppress(OSError):
            self._proc.stdin.close()
        try:
            status = self._proc.wait(timeout=120)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            raise LogWriteError("the log writer process did not finish the file within 120 s") from None
        if self._reader is not None:
            self._reader.join(timeout=10)
        stderr = (self._proc.stderr.read() or b"").decode(errors="replace").strip()
        for stream in (self._proc.stdout, self._proc.stderr):
            stream.close()
        if status != 0 or self._error is not None:
            detail = stderr.splitlines()[-1] if stderr else (str(self._error) if self._error else f"exit {status}")
            raise LogWriteError(f"log writer process failed: {detail}")


def open_sink(path: str | Path, *, mode: str = "process") -> _InlineSink | _QueuedSink:
    """A writer for path in one of MODES."""
    if mode not in MODES:
        raise ValueError(f"log writer mode must be one of {', '.join(MODES)}, got {mode!r}")
    return _InlineSink(Path(path)) if mode == "inline" else _QueuedSink(Path(path), child=mode == "process")
