"""The signals that would end the process, caught so that a run stops with its output at 0 V.

  with stop_signals_raise():          # the CLI, around a whole command: RunInterrupted(signum)
      with stop_signals_caught(h):    # the loop, the emulator: h(signum, frame) instead
          ...

One set (`STOP_SIGNALS`) and one rule for which handlers may be taken over (`_takeable`),
shared by `srarm_twin.experiments.loop.run_loop`, the CLI's guard and `srarm-twin emulate`. numpy-free,
so that the CLI can import it for every command.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Callable, Iterator
from typing import Any

#: The signals that end a process by default (signal(7): action "Term" or "Core") and that a
#: program can catch and survive: HUP, INT, QUIT, PIPE, ALRM, TERM, USR1, USR2, XCPU, XFSZ,
#: VTALRM, PROF, IO, PWR, STKFLT and the real-time signals, where the platform has them. Left
#: out: KILL and STOP (cannot be caught) and the synchronous faults (SEGV, BUS, FPE, ILL, TRAP,
#: SYS, ABRT), after which the interpreter cannot go on safely.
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
    """A stop signal (one of `STOP_SIGNALS`) arrived during a run (a BaseException, like
    KeyboardInterrupt); `signum` is its number, the conventional exit status 128 + signum."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        super().__init__(signal_name(signum))


def _raise_interrupted(signum: int, _frame: Any) -> None:
    raise RunInterrupted(signum)


_raise_interrupted.srarm_stop_guard = True  # type: ignore[attr-defined]


#: Stop signals the interpreter itself ignores at startup, so that a write fails with EPIPE or
#: EFBIG instead of ending the process. During a run (`stop_signals_caught(...,
#: interpreter_ignored=True)`, run_loop) they stop it like any other: the pipeline the run
#: reports to is gone, or its files hit their size limit.
INTERPRETER_IGNORED: frozenset[int] = frozenset(
    getattr(signal, name) for name in ("SIGPIPE", "SIGXFSZ") if hasattr(signal, name))


def _takeable(signum: int, handler: Any, interpreter_ignored: bool) -> bool:
    """Whether a stop signal's handler may be taken over: the default action, Python's
    KeyboardInterrupt, the process guard of `stop_signals_raise`, and with
    interpreter_ignored the SIG_IGN Python gives SIGPIPE and SIGXFSZ. Any other ignored
    signal (nohup's SIGHUP) and a handler someone else installed (the e-stop's SIGUSR1 and
    SIGQUIT) are left as they are."""
    if handler is signal.SIG_IGN:
        return interpreter_ignored and signum in INTERPRETER_IGNORED
    return (handler is signal.SIG_DFL or handler is signal.default_int_handler
            or getattr(handler, "srarm_stop_guard", False))


@contextlib.contextmanager
def stop_signals_caught(handler: Callable[[int, Any], None], *,
                        interpreter_ignored: bool = False) -> Iterator[tuple[int, ...]]:
    """Within the block, handler(signum, frame) handles every `STOP_SIGNALS` member whose
    handler may be taken over (see `_takeable`); yields those taken. Main thread only
    (elsewhere nothing is taken). The one mechanism behind the loop's stop, the CLI's guard,
    the log's deferral and the emulator's stop."""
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
    """Within the block every stop signal raises RunInterrupted (SIGINT included), so that
    context managers unwind (a DAQ's close puts its output at 0 V) and the CLI can say which
    signal it was and exit 128 + signum. run_loop takes these over for its own stop."""
    return stop_signals_caught(_raise_interrupted)
