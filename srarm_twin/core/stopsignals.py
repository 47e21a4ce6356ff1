"""The signals that would end the process, caught so that a run stops with its output at 0 V.

  with stop_signals_raise():          # the CLI, around a whole command: RunInterrupted(signum)
      with stop_signals_caught(h):    # the loop, the emulator: h(signum, frame) instead
          ...
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Callable, Iterator
from typing import Any

#: Signals whose default action ends the process and that can be caught and survived (signal(7));
#: not KILL/STOP (uncatchable) nor the synchronous faults (SEGV, BUS, FPE, ILL, TRAP, SYS, ABRT).
STOP_SIGNALS: tuple[int, ...] = tuple(sorted(
    {getattr(signal, name) for name in ("SIGHUP", "SIGINT", "SIGQUIT", "SIGPIPE", "SIGALRM", "SIGTERM",
                                         "SIGUSR1", "SIGUSR2", "SIGXCPU", "SIGXFSZ", "SIGVTALRM", "SIGPROF",
                                         "SIGIO", "SIGPWR", "SIGSTKFLT") if hasattr(signal, name)}
    | (set(range(signal.SIGRTMIN, signal.SIGRTMAX + 1)) & signal.valid_signals()
       if hasattr(signal, "SIGRTMIN") else set())))


def signal_name(signum: int) -> str:
    """"SIGHUP", "SIGRTMIN+3", ... (Python's Signals enum names only some real-time signals)."""
    try:
        return signal.Signals(signum).name
    except ValueError:
        if hasattr(signal, "SIGRTMIN") and signal.SIGRTMIN < signum <= signal.SIGRTMAX:
            return f"SIGRTMIN+{signum - signal.SIGRTMIN}"
        return f"signal {signum}"


class RunInterrupted(BaseException):
    """A stop signal `signum` (`STOP_SIGNALS`) during a run; a BaseException, like KeyboardInterrupt."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        super().__init__(signal_name(signum))


def _raise_interrupted(signum: int, _frame: Any) -> None:
    raise RunInterrupted(signum)


_raise_interrupted.srarm_stop_guard = True  # type: ignore[attr-defined]


#: Stop signals Python ignores at startup (EPIPE/EFBIG instead); during a run they stop it too.
INTERPRETER_IGNORED: frozenset[int] = frozenset(
    getattr(signal, name) for name in ("SIGPIPE", "SIGXFSZ") if hasattr(signal, name))


def _takeable(signum: int, handler: Any, interpreter_ignored: bool) -> bool:
    """Whether a stop signal's handler may be taken over: the default, KeyboardInterrupt, our own
    guard, and (interpreter_ignored) Python's SIG_IGN of SIGPIPE/SIGXFSZ. Other ignored signals
    (nohup's SIGHUP) and foreign handlers (the e-stop's) are left alone."""
    if handler is signal.SIG_IGN:
        return interpreter_ignored and signum in INTERPRETER_IGNORED
    return (handler is signal.SIG_DFL or handler is signal.default_int_handler
            or getattr(handler, "srarm_stop_guard", False))


@contextlib.contextmanager
def stop_signals_caught(handler: Callable[[int, Any], None], *,
                        interpreter_ignored: bool = False) -> Iterator[tuple[int, ...]]:
    """Within the block, handler(signum, frame) handles every takeable `STOP_SIGNALS` member; yields
    those taken. Main thread only (elsewhere nothing is taken)."""
    if threading.current_thread() is not threading.main_thread():
        yield ()
        return
    previous: dict[int, Any] = {}
    try:
        for s in STOP_SIGNALS:
            if _takeable(s, signal.getsignal(s), interpreter_ignored):
                previous[s] = signal.signal(s, handler)
        yield tuple(previous)
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def stop_signals_raise() -> contextlib.AbstractContextManager[tuple[int, ...]]:
    """Within the block every stop signal raises RunInterrupted (SIGINT included): the CLI exits 128 + signum."""
    return stop_signals_caught(_raise_interrupted)
