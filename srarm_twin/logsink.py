"""Where a log's chunks get encoded: right there, on a thread, or in a child process.

  sink = open_sink("run.mcap", mode="process")     # or "thread", "inline"
  sink.submit("schema", 1, "srarm.Volts", "jsonschema", b"{...}")
  sink.submit("channel", 1, "/srarm/command", 1, "json", {})
  sink.submit("batch", batch)                      # see logwriter.encode_chunk for the layout
  sink.close()                                     # summary, index, footer; raises on failure

"inline" encodes and writes in submit() (a 1 kHz hardware loop would stall ~10 ms per
chunk). "thread" does it on a background thread, formatting in slices so the GIL changes
hands often, but a twin run gains nothing (the GIL serialises the work). "process" (the
default of runlog.RunLogger) starts like "thread" and, for a run still going after half a
second, hands the open file to a child Python process running logwriter.child_main: the
encoding then uses another core and never holds this process's GIL; only pickling each
batch (~0.2 µs a tick, on the worker thread) stays here.

Crash behaviour in "process" mode: a child whose parent vanished (its pipe closed without
"finish") finishes the file itself and notes it in a metadata record "srarm.writer", so
killing only the run's process loses only the ticks not yet handed over (the chunk in
progress). Killing everything, or the run before the child took over, can also lose the
chunk being encoded at that moment: at most two chunks.
"""

from __future__ import annotations

import pickle
import queue
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from . import logwriter
from .logwriter import LogWriteError, McapChunkWriter, _dispatch

MODES = ("inline", "thread", "process")


class _InlineSink:
    """Runs every operation on the caller's thread."""

    def __init__(self, path: Path, options: Mapping[str, Any]) -> None:
        self._writer = McapChunkWriter(path, **options)

    def submit(self, op: str, *args: Any) -> None:
        _dispatch(self._writer, op, args)

    def close(self) -> None:
        try:
            self._writer.finish()
        finally:
            self._writer.close()

    def abort(self) -> None:
        self._writer.close()


class _ThreadSink:
    """Runs the operations on a background thread, at most `depth` batches behind."""

    def __init__(self, path: Path, options: Mapping[str, Any], depth: int = 1) -> None:
        self._writer = McapChunkWriter(path, **options)
        self._queue: queue.Queue = queue.Queue(maxsize=depth)
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._work, name="srarm-log-writer", daemon=True)
        self._thread.start()

    def _work(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            if self._error is None:
                try:
                    _dispatch(self._writer, item[0], item[1])
                except BaseException as exc:  # reported on the caller's next submit/close
                    self._error = exc

    def _raise(self) -> None:
        if self._error is not None:
            raise LogWriteError(f"log writer failed: {self._error}") from self._error

    def submit(self, op: str, *args: Any) -> None:
        self._raise()
        self._queue.put((op, args))

    def close(self) -> None:
        self._queue.put(None)
        self._thread.join()
        try:
            self._raise()
            self._writer.finish()
        finally:
            self._writer.close()

    def abort(self) -> None:
        self.close()


class _ProcessSink:
    """Encodes on a background thread at first, then in a child process (logwriter.child_main).

    The file is opened (its header written) right here, and every operation goes through one
    queue to a worker thread, so their order holds. A run that is still going after
    `spawn_after` s of wall time starts the child process (short runs never do); once the
    child says it is ready, the worker hands it the open file (`McapChunkWriter.export_state`)
    and from then on only pickles each operation into a pipe big enough for a chunk, which
    leaves the encoding to another core and this process's GIL alone. Until then the worker
    encodes itself (in slices, like "thread"). A child that cannot start changes nothing.
    At most `depth` operations wait in the queue (backpressure, not unbounded memory).
    """

    def __init__(self, path: Path, options: Mapping[str, Any], depth: int = 2, spawn_after: float = 0.5) -> None:
        self._writer: McapChunkWriter | None = McapChunkWriter(path, **options)
        self._queue: queue.Queue = queue.Queue(maxsize=depth)
        self._error: BaseException | None = None
        self._closed = False
        self._proc: subprocess.Popen | None = None
        self._ready = threading.Event()
        self._spawn_at = time.monotonic() + spawn_after
        self._thread = threading.Thread(target=self._work, name="srarm-log-writer", daemon=True)
        self._thread.start()

    @property
    def handed_over(self) -> bool:
        """Whether the child process writes the file now."""
        return self._writer is None

    def _spawn(self) -> None:
        code = ("import importlib.util as u, sys; s = u.spec_from_file_location('_srarm_logwriter', sys.argv[1]); "
                "m = u.module_from_spec(s); s.loader.exec_module(m); m.child_main()")
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-P", "-c", code, str(Path(logwriter.__file__).resolve())],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        except OSError:
            self._spawn_at = float("inf")  # no child: the worker thread goes on encoding
            return
        try:  # a pipe that holds a whole chunk survives this process: the child still reads it
            import fcntl
            fcntl.fcntl(self._proc.stdin.fileno(), getattr(fcntl, "F_SETPIPE_SZ", 1031), 1 << 20)
        except (ImportError, OSError):
            pass
        threading.Thread(target=self._wait_ready, name="srarm-log-ready", daemon=True).start()

    def _wait_ready(self) -> None:
        try:
            if self._proc.stdout.read(1) == b"R":
                self._ready.set()
        except (OSError, ValueError):
            pass

    def _send(self, item: tuple[str, Any]) -> None:
        data = pickle.dumps(item, protocol=pickle.HIGHEST_PROTOCOL)
        pipe = self._proc.stdin
        pipe.write(struct.pack("<Q", len(data)))
        pipe.write(data)
        pipe.flush()

    def _work(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            if self._error is not None:
                continue
            try:
                if self._writer is not None and self._ready.is_set():
                    state = self._writer.export_state()
                    self._writer = None
                    self._send(("adopt", (state,)))
                if self._writer is not None:
                    _dispatch(self._writer, item[0], item[1])
                else:
                    self._send(item)
            except BaseException as exc:  # reported on the caller's next submit/close
                self._error = exc

    def _raise(self) -> None:
        if self._error is not None:
            raise LogWriteError(f"log writer failed: {self._child_error() or self._error}") from None

    def _child_error(self) -> str:
        if self._proc is None or self._proc.poll() is None:
            return ""
        lines = (self._proc.stderr.read() or b"").decode(errors="replace").strip().splitlines()
        return lines[-1] if lines else f"exit status {self._proc.returncode}"

    def submit(self, op: str, *args: Any) -> None:
        self._raise()
        if self._proc is None and op == "batch" and time.monotonic() >= self._spawn_at:
            self._spawn()
        self._queue.put((op, args))

    def _dismiss(self) -> None:
        """The child never took the file: send it away."""
        if self._proc is None:
            return
        for stream in (self._proc.stdin, self._proc.stdout, self._proc.stderr):
            try:
                stream.close()
            except OSError:
                pass
        self._proc.kill()
        self._proc.wait()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._queue.put(("finish", ()))
        self._queue.put(None)
        self._thread.join()
        if self._writer is not None:  # never handed over: the worker finished the file here
            self._writer.close()
            self._dismiss()
            self._raise()
            return
        try:
            self._proc.stdin.close()
        except OSError:
            pass
        try:
            status = self._proc.wait(timeout=120)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            raise LogWriteError("the log writer process did not finish the file within 120 s") from None
        stderr = (self._proc.stderr.read() or b"").decode(errors="replace").strip()
        for stream in (self._proc.stdout, self._proc.stderr):
            stream.close()
        if status != 0 or self._error is not None:
            detail = stderr.splitlines()[-1] if stderr else (str(self._error) if self._error else f"exit {status}")
            raise LogWriteError(f"log writer process failed: {detail}")

    def abort(self) -> None:
        self.close()


def open_sink(path: str | Path, *, mode: str = "process", **options: Any) -> _InlineSink | _ThreadSink | _ProcessSink:
    """A writer for path in one of MODES; options go to McapChunkWriter (compression, level, library)."""
    path = Path(path)
    if mode == "inline":
        return _InlineSink(path, options)
    if mode == "thread":
        return _ThreadSink(path, options)
    if mode == "process":
        return _ProcessSink(path, options)
    raise ValueError(f"log writer mode must be one of {', '.join(MODES)}, got {mode!r}")


