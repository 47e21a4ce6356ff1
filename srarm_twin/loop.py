"""The one control loop: controller × DAQ × clock × reference, for twin and hardware alike.

  result = run_loop(controller, daq, clock, references, safety=SafetyStage(daq.output_range),
                    recorder=logger)

At tick k: read y(k), check it, compute u(k) from r(k) and y(k), condition it through the
safety stage, write it, let the recorder note the tick, and let the clock advance to the
next tick. Nothing here knows what is behind the DAQ: the twin, a serial bridge, a card,
or a scripted fake in a test. The output is at 0 V before the first tick and on every way
out (normal end, safety trip, exception, SIGINT, SIGTERM); a signal stops the run at once
while the loop waits on the device or the clock, otherwise at the end of the tick.
"""

from __future__ import annotations

import contextlib
import signal
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from hardware import Clock, DAQ, SafetyStage, SafetyTrip


class RunInterrupted(BaseException):
    """SIGINT or SIGTERM arrived during a run (a BaseException, like KeyboardInterrupt)."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        super().__init__(signal.Signals(signum).name)


class Recorder(Protocol):
    """What listens to the loop: the MCAP logger, an in-memory recorder, a live display."""

    def record(self, tick: int, reference: Any, measurement: Any, command: Any,
               controller_state: Mapping[str, Any], truth: Mapping[str, Any] | None) -> None:
        """One tick: r(k), y(k), u(k) as written, the controller's state, ground truth."""

    def stopped(self, tick: int, reason: str, detail: str) -> None:
        """The run ended at tick (the first tick not run); the output is now 0 V."""


@dataclass(frozen=True)
class LoopResult:
    """How a run ended. ticks: ticks completed. missed: ticks the clock skipped.
    reason: "completed", "safety", "interrupted", "error". detail: the message."""

    ticks: int
    missed: int
    reason: str
    detail: str
    wall_time: float

    @property
    def completed(self) -> bool:
        return self.reason == "completed"


class _Interrupts:
    """SIGINT and SIGTERM during a run, honoured at tick boundaries.

    While the loop waits — in the DAQ's read() or the clock's tick(), where a device can
    block — a signal raises RunInterrupted at once; anywhere else it is noted and raised at
    the next wait, so a stop never splits a tick (tick k is either logged whole or not at
    all, and the 0 V lands on the first tick not run).
    """

    def __init__(self) -> None:
        self.pending = 0
        self.waiting = False

    def handler(self, signum: int, _frame: Any) -> None:
        self.pending = signum
        if self.waiting:
            raise RunInterrupted(signum)

    def wait(self) -> None:
        """About to block: raise a signal that came during the tick, take the next at once."""
        self.waiting = True
        if self.pending:
            raise RunInterrupted(self.pending)

    @contextlib.contextmanager
    def installed(self) -> Iterator[_Interrupts]:
        """Within the block the handler catches SIGINT and SIGTERM (main thread only)."""
        try:
            previous = {s: signal.signal(s, self.handler) for s in (signal.SIGINT, signal.SIGTERM)}
        except ValueError:  # not the main thread: leave signals alone
            yield self
            return
        try:
            yield self
        finally:
            for s, h in previous.items():
                signal.signal(s, h)


def run_loop(
    controller: Any,
    daq: DAQ,
    clock: Clock,
    references: Sequence[float] | np.ndarray,
    *,
    safety: SafetyStage | None = None,
    recorder: Recorder | None = None,
    progress: Callable[[int, int], None] | None = None,
    progress_every: int = 1000,
) -> LoopResult:
    """Run len(references) ticks (or until a stop) and return how the run ended.

    references: r(k) in volts, shape (n,) for one bench or (n, B) for a batch. The
    controller's dt must equal the clock period (RateMismatchError otherwise). A safety
    trip or SIGINT/SIGTERM ends the run cleanly (reported in the result); any other
    exception is re-raised after the output is at 0 V and the recorder was told.
    """
    clock.check_rate(controller.dt)
    safety = safety if safety is not None else SafetyStage(daq.output_range)
    refs = references.tolist() if isinstance(references, np.ndarray) and references.ndim == 1 else references
    n = len(refs)
    reason, detail, k, done = "completed", "", 0, 0
    started = time.perf_counter()
    read, write, step = daq.read, daq.write, controller.step
    check, condition = safety.check_measurement, safety.filter_command
    truth = daq.ground_truth
    irq = _Interrupts()
    try:
        with irq.installed():
            irq.wait()
            daq.safe_state()  # 0 V before enabling
            clock.start()
            while k < n:
                irq.waiting = True  # irq.wait() inlined: about to block in the device's read
                if irq.pending:
                    raise RunInterrupted(irq.pending)
                y = read()
                irq.waiting = False
                check(k, y)
                r = refs[k]
                u = condition(k, step(r, y))
                write(u)
                if recorder is not None:
                    recorder.record(k, r, y, u, controller.state, truth())
                done = k + 1  # tick k is complete even if the clock raises (a timing trip) below
                irq.waiting = True  # and in the clock's wait
                if irq.pending:
                    raise RunInterrupted(irq.pending)
                k = clock.tick()
                irq.waiting = False
                if progress is not None and k % progress_every == 0:
                    progress(k, n)
    except SafetyTrip as trip:
        reason, detail = "safety", str(trip)
    except RunInterrupted as stop:
        reason, detail = "interrupted", f"stopped by {stop}"
    except BaseException as exc:
        reason, detail = "error", f"{type(exc).__name__}: {exc}"
        _stop(daq, clock, recorder, min(max(k, done), n), reason, detail)
        raise
    end = min(max(k, done), n)
    _stop(daq, clock, recorder, end, reason, detail)
    return LoopResult(end, clock.stats.missed, reason, detail, time.perf_counter() - started)


def _stop(daq: DAQ, clock: Clock, recorder: Recorder | None, tick: int, reason: str, detail: str) -> None:
    """Output to 0 V first, then tell the recorder and release the clock."""
    try:
        daq.safe_state()
    finally:
        try:
            if recorder is not None:
                recorder.stopped(tick, reason, detail)
        finally:
            clock.stop()


class TickArrays:
    """A recorder that keeps preallocated (n, B) arrays, no I/O: y the measurement, V; u the
    command as written, V; q the link angle from ground truth, rad (nan where none came);
    stop = (tick, reason, detail) once the run ended."""

    def __init__(self, n: int, batch: int | None = None) -> None:
        b = 1 if batch is None else batch
        self.n, self.batch = n, b
        self.y, self.u, self.q = (np.full((n, b), np.nan) for _ in range(3))
        self.stop: tuple[int, str, str] | None = None

    def record(self, tick: int, reference: Any, measurement: Any, command: Any,
               controller_state: Mapping[str, Any], truth: Mapping[str, Any] | None) -> None:
        self.y[tick] = measurement
        self.u[tick] = command
        if truth is not None:
            self.q[tick] = truth["q"]

    def stopped(self, tick: int, reason: str, detail: str) -> None:
        self.stop = (tick, reason, detail)
