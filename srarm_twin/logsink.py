"""Where a log's chunks get encoded: right there, on a thread, or in a child process.

  sink = open_sink("run.mcap", mode="process")     # or "thread", "inline"
  sink.submit("schema", 1, "srarm.Volts", "jsonschema", b"{...}")
  sink.submit("channel", 1, "/srarm/command", 1, "json", {})
  sink.submit("batch", batch)                      # see logwriter.encode_chunk for the layout
  sink.close()                                     # summary, index, footer; raises on failure

"inline" encodes and writes in submit() (a 1 kHz hardware loop would stall ~10 ms per
chunk). "thread" does it on a background thread, formatting in slices so the GIL changes
hands often, but a twin run gains nothing (the GIL serialises the work). "process" (the
default of runlog.RunLogger) hands the open file to a child Python process that runs
logwriter.child_main: the encoding then uses another core and never holds this process's
GIL; only pickling the batch (~0.2 µs a tick, on a sender thread) stays here.

Crash behaviour in "process" mode: a child whose parent vanished (its pipe closed without
"finish") finishes the file itself and notes it in a metadata record "srarm.writer", so
killing only the run's process loses only the ticks not yet handed over (the chunk in
progress). Killing both can also lose the chunk the child was encoding (at most two).
"""

from __future__ import annotations

import pickle
import queue
import struct
import subprocess
import sys
import threading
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
    """Runs the operations in a child process (this file, loaded on its own).

    The file is opened, and its header, metadata and attachments written, right here; so are
    the first chunks, while the child starts (a fraction of a second: a short run never
    waits for it). Once the child says it is ready, the open file is handed over to it
    (`McapChunkWriter.export_state`) and from then on a sender thread pickles the batches
    into a pipe big enough for a chunk, with at most `depth` batches queued, so the caller
    never waits on the encoder. A child that cannot start leaves everything here (inline).
    """

    def __init__(self, path: Path, options: Mapping[str, Any], depth: int = 1) -> None:
        self._writer: McapChunkWriter | None = McapChunkWriter(path, **options)
        code = ("import importlib.util as u, sys; s = u.spec_from_file_location('_srarm_logwriter', sys.argv[1]); "
                "m = u.module_from_spec(s); s.loader.exec_module(m); m.child_main()")
        self._proc = subprocess.Popen(
            [sys.executable, "-P", "-c", code, str(Path(logwriter.__file__).resolve())],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        try:  # a pipe that holds a whole chunk survives this process: the child still reads it
            import fcntl
            fcntl.fcntl(self._proc.stdin.fileno(), getattr(fcntl, "F_SETPIPE_SZ", 1031), 1 << 20)
        except (ImportError, OSError):
            pass
        self._ready = threading.Event()
        threading.Thread(target=self._wait_ready, name="srarm-log-ready", daemon=True).start()
        self._queue: queue.Queue = queue.Queue(maxsize=depth)
        self._error: BaseException | None = None
        self._closed = False
        self._thread: threading.Thread | None = None

    @property
    def handed_over(self) -> bool:
        """Whether the child process writes the file now."""
        return self._writer is None

    def _wait_ready(self) -> None:
        try:
            if self._proc.stdout.read(1) == b"R":
                self._ready.set()
        except (OSError, ValueError):
            pass

    def _hand_over(self) -> None:
        state = self._writer.export_state()
        self._writer = None
        self._thread = threading.Thread(target=self._send, name="srarm-log-sender", daemon=True)
        self._thread.start()
        self._queue.put(("adopt", (state,)))

    def _send(self) -> None:
        pipe = self._proc.stdin
        while True:
            item = self._queue.get()
            if item is None:
                break
            if self._error is not None:
                continue
            try:
                data = pickle.dumps(item, protocol=pickle.HIGHEST_PROTOCOL)
                pipe.write(struct.pack("<Q", len(data)))
                pipe.write(data)
                pipe.flush()
            except (OSError, ValueError) as exc:
                self._error = exc
        try:
            pipe.close()
        except OSError:
            pass

    def _raise(self) -> None:
        if self._error is not None:
            raise LogWriteError(f"log writer process failed: {self._child_error() or self._error}")

    def _child_error(self) -> str:
        if self._proc.poll() is None:
            return ""
        lines = (self._proc.stderr.read() or b"").decode(errors="replace").strip().splitlines()
        return lines[-1] if lines else f"exit status {self._proc.returncode}"

    def submit(self, op: str, *args: Any) -> None:
        if self._writer is not None:
            if not self._ready.is_set():
                _dispatch(self._writer, op, args)
                return
            self._hand_over()
        self._raise()
        self._queue.put((op, args))

    def _dismiss(self) -> None:
        """The child never took the file: send it away."""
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
        if self._writer is not None:
            try:
                self._writer.finish()
            finally:
                self._writer.close()
                self._dismiss()
            return
        self._queue.put(("finish", ()))
        self._queue.put(None)
        self._thread.join()
        try:
            status = self._proc.wait(timeout=120)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            raise LogWriteError("the log writer process did not finish the file within 120 s") from None
        stderr = (self._proc.stderr.read() or b"").decode(errors="replace").strip()
        for stream in (self._proc.stdout, self._proc.stderr):
            stream.close()
        if status != 0 or self._error is not None:
            detail = stderr.splitlines()[-1] if stderr else f"exit status {status}"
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


