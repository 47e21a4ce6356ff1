"""The software e-stop: a key in the terminal or a signal stops the run at the next tick.

  estop = EStop()
  with estop.armed(signals=(signal.SIGUSR1, signal.SIGQUIT), keys="e q"):
      run_loop(..., safety=SafetySupervisor(limits, period=T, estop=estop))

`triggered` holds the reason ("" until triggered); the supervisor checks it every tick and
trips, so the loop puts the output at 0 V. A software e-stop is no substitute for the
bench's hardware e-stop button, which must cut the amplifier's power on its own.
"""

from __future__ import annotations

import contextlib
import os
import select
import signal
import sys
import threading
from collections.abc import Iterable, Iterator


class EStop:
    """A latch set by `trigger(reason)`, a signal or a key; cleared by `reset()`."""

    def __init__(self) -> None:
        self.triggered = ""

    def trigger(self, reason: str = "e-stop") -> None:
        if not self.triggered:
            self.triggered = reason

    def reset(self) -> None:
        self.triggered = ""

    @contextlib.contextmanager
    def armed(self, *, signals: Iterable[int] = (signal.SIGUSR1,), keys: str | None = "e",
              stream: object | None = None) -> Iterator[EStop]:
        """Within the block, each signal and each key in `keys` (read from the terminal in
        cbreak mode when `stream`, default stdin, is a terminal) triggers the e-stop."""
        previous: dict[int, object] = {}
        for s in signals:
            try:
                previous[s] = signal.signal(s, lambda signum, _f: self.trigger(
                    f"e-stop by signal {signal.Signals(signum).name}"))
            except (ValueError, OSError):  # not the main thread
                pass
        stop = threading.Event()
        reader = None
        restore = None
        stream = sys.stdin if stream is None else stream
        if keys and isatty(stream):
            restore = _cbreak(stream)
            reader = threading.Thread(target=self._watch_keys, args=(stream, set(keys.replace(" ", "")), stop),
                                      name="estop-keys", daemon=True)
            reader.start()
        try:
            yield self
        finally:
            stop.set()
            if reader is not None:
                reader.join(timeout=0.5)
            if restore is not None:
                restore()
            for s, h in previous.items():
                signal.signal(s, h)  # type: ignore[arg-type]

    def _watch_keys(self, stream: object, keys: set[str], stop: threading.Event) -> None:
        fd = stream.fileno()  # type: ignore[attr-defined]
        while not stop.is_set():
            ready, _, _ = select.select([fd], [], [], 0.1)
            if ready:
                ch = os.read(fd, 1).decode(errors="replace")
                if not ch:
                    return
                if ch in keys:
                    self.trigger(f"e-stop by key {ch!r}")


def isatty(stream: object) -> bool:
    """Whether stream is a terminal (False for anything without a working isatty())."""
    try:
        return bool(stream.isatty())  # type: ignore[attr-defined]
    except (AttributeError, ValueError):
        return False


def _cbreak(stream: object):
    """Put a terminal in cbreak mode (keys without Enter); returns the restore function."""
    import termios
    import tty

    fd = stream.fileno()  # type: ignore[attr-defined]
    saved = termios.tcgetattr(fd)
    tty.setcbreak(fd)
    return lambda: termios.tcsetattr(fd, termios.TCSADRAIN, saved)
