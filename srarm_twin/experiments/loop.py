"""The one control loop: controller × DAQ × clock × reference, for twin and hardware alike.

  result = run_loop(controller, daq, clock, references, safety=SafetyStage(daq.output_range),
                    recorder=logger)

A tick: read y(k), check it, u(k) = step(r(k), y(k)), condition, write, record, clock.tick().
0 V before the first tick and on every way out (docs/ARCHITECTURE.md, "A tick")."""

from __future__ import annotations

import contextlib
import signal
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from hardware import Clock, DAQ, SafetyStage, SafetyTrip

from srarm_twin.core.stopsignals import RunInterrupted, stop_signals_caught

__all__ = ["LoopResult", "Recorder", "RunError", "SAFE_STATES", "TickArrays", "describe_error", "run_loop"]


class RunError(RuntimeError):
    """A non-Exception BaseException (SystemExit, ...) raised inside a run, re-raised by run_loop(catch=False)."""


class Recorder(Protocol):
    """What listens to the loop (logger, live view). Optional: ready(), called before the clock
    starts; reads_state = False: record() gets controller_state None."""

    def record(self, tick: int, reference: Any, measurement: Any, command: Any,
               controller_state: Mapping[str, Any] | None, truth: Mapping[str, Any] | None) -> None:
        """One tick: r(k), y(k), u(k) as written, the controller's state, ground truth."""

    def stopped(self, tick: int, reason: str, detail: str) -> None:
        """The run ended at tick (the first tick not run); the output is now 0 V."""


#: LoopResult.safe_state: what is known of the 0 V the loop commanded at the stop
SAFE_STATES = {
    "confirmed": "the device confirmed it",
    "commanded": "this DAQ cannot read its output back",
    "link lost": "not sent, the link is lost: the device's own watchdog must set it",
    "unconfirmed": "NOT confirmed by the device",
}


@dataclass(frozen=True)
class LoopResult:
    """How a run ended. ticks: completed; missed: skipped by the clock; reason: "completed",
    "safety", "interrupted" (signum: its signal) or "error" (error: the exception, catch=True);
    detail: the message; wall_time: s; safe_state: a `SAFE_STATES` key, safe_state_detail: why it was not confirmed."""

    ticks: int
    missed: int
    reason: str
    detail: str
    wall_time: float
    signum: int = 0
    error: BaseException | None = None
    safe_state: str = "commanded"
    safe_state_detail: str = ""

    @property
    def completed(self) -> bool:
        return self.reason == "completed"

    def zero_volts(self) -> str:
        """One phrase for a person: "output commanded to 0 V; the device confirmed it"."""
        text = f"output commanded to 0 V; {SAFE_STATES.get(self.safe_state, self.safe_state)}"
        return text + (f" ({self.safe_state_detail})" if self.safe_state_detail else "")


class _Interrupts:
    """Stop signals during a run: RunInterrupted at once while waiting (read, tick), else at the
    next wait, so a tick is logged whole or not at all; once `stopping`, only noted (`late`)."""

    def __init__(self) -> None:
        self.pending, self.waiting, self.stopping = 0, False, False
        self.late: list[int] = []    # signals noted while stopping

    def handler(self, signum: int, _frame: Any) -> None:
        if self.stopping:
            self.late.append(signum)
            return
        self.pending = self.pending or signum
        if self.waiting:
            raise RunInterrupted(self.pending)

    @contextlib.contextmanager
    def installed(self) -> Iterator[_Interrupts]:
        """The handler on the takeable stop signals; one noted while stopping is raised after the block."""
        with stop_signals_caught(self.handler, interpreter_ignored=True):
            yield self
        for signum in self.late[:1]:
            signal.raise_signal(signum)


def run_loop(controller: Any, daq: DAQ, clock: Clock, references: Sequence[float] | np.ndarray, *,
             safety: SafetyStage | None = None, recorder: Recorder | None = None,
             progress: Callable[[int, int], None] | None = None, progress_every: int = 1000, catch: bool = False,
             inputs: Mapping[str, Sequence[float] | np.ndarray] | None = None) -> LoopResult:
    """Run len(references) ticks (or until a stop) and return how the run ended.

    references: r(k), V, (n,) or (n, B) for a batch. inputs: name -> (n,) or (n, B) recorded
    signals; those in controller.inputs reach step(r, y, inputs) at tick k. Raises
    RateMismatchError (controller.dt is not the clock's period), ValueError (a declared input
    missing). A trip or a stop signal is a result; any other exception is re-raised after the
    0 V (a non-Exception as RunError), or with catch=True returned as reason "error". An
    unconfirmed 0 V turns a completed run into an "error"."""
    clock.check_rate(controller.dt)
    safety = safety if safety is not None else SafetyStage(daq.output_range)
    refs = references.tolist() if isinstance(references, np.ndarray) and references.ndim == 1 else references
    n = len(refs)
    feeds = tick_inputs(controller, inputs, n)  # None: the controller reads none
    reason, detail, k, done, signum, error = "completed", "", 0, 0, 0, None
    started = time.perf_counter()
    read, write, step = daq.read, daq.write, controller.step
    check, condition = safety.check_measurement, safety.filter_command
    truth = daq.ground_truth
    state = getattr(recorder, "reads_state", True)
    compiled = getattr(daq, "compiled_ticks", None)  # a DAQ that runs whole chunks of ticks compiled
    fused = compiled(controller, clock, safety, recorder, feeds) if compiled is not None else None
    irq = _Interrupts()
    with irq.installed():
        try:
            try:
                irq.waiting = True  # about to block: a signal from now on is raised at once
                if irq.pending:
                    raise RunInterrupted(irq.pending)
                daq.safe_state()  # 0 V before enabling
                if hasattr(recorder, "ready"):
                    recorder.ready()  # its writer up before the clock starts
                clock.start()
                irq.waiting = False  # a signal in a fused chunk (its log hand-over) is raised after it
                while fused is not None and k < n:  # whole chunks, compiled; stop signals between them
                    if irq.pending:
                        raise RunInterrupted(irq.pending)
                    k, failure = fused.run(k, min(n, (k // progress_every + 1) * progress_every), references)
                    done = k
                    if failure is not None:
                        failure()  # raises what the per-tick path raises at tick k
                    if progress is not None and k % progress_every == 0:
                        progress(k, n)
                while k < n:
                    irq.waiting = True  # about to block in read
                    if irq.pending:
                        raise RunInterrupted(irq.pending)
                    y = read()
                    irq.waiting = False
                    check(k, y)
                    r = refs[k]
                    try:
                        c = step(r, y) if feeds is None else step(r, y, feeds[k])
                    except BaseException as exc:
                        exc.add_note(f"raised by the controller at tick {k}")
                        raise
                    u = condition(k, c)
                    write(u)
                    if recorder is not None:
                        recorder.record(k, r, y, u, controller.state if state else None, truth())
                    done = k + 1  # tick k is complete even if the clock raises (a timing trip) below
                    irq.waiting = True  # and in the clock's wait
                    if irq.pending:
                        raise RunInterrupted(irq.pending)
                    k = clock.tick()
                    irq.waiting = False
                    if progress is not None and k % progress_every == 0:
                        progress(k, n)
            finally:
                irq.stopping = True  # from here a signal is noted, never raised
        except SafetyTrip as trip:
            reason, detail = "safety", str(trip)
        except RunInterrupted as stop:
            reason, detail, signum = "interrupted", f"stopped by {stop}", stop.signum
        except BaseException as exc:  # noqa: BLE001 - re-raised below unless catch
            reason, detail, error = "error", describe_error(exc), exc
        end = min(max(k, done), n)
        reason, detail, safe, safe_detail = _stop(daq, clock, recorder, end, reason, detail)
        if reason == "interrupted":
            irq.late.clear()  # the run stopped for a signal already
    if error is not None and not catch:
        if not isinstance(error, Exception):  # SystemExit, KeyboardInterrupt from a controller: never
            raise RunError(detail) from error  # end the program silently as if all were well
        raise error
    return LoopResult(end, clock.stats.missed, reason, detail, time.perf_counter() - started, signum, error,
                      safe, safe_detail)


class TickInputs:
    """feeds[k]: {name: value at tick k}, a float of an (n,) column, a (B,) row of an (n, B) one."""

    def __init__(self, names: tuple[str, ...], columns: list[Any]) -> None:
        self.names, self.columns = names, columns

    def __getitem__(self, k: int) -> dict[str, Any]:
        return {name: column[k] for name, column in zip(self.names, self.columns)}


def tick_inputs(controller: Any, inputs: Mapping[str, Any] | None, n: int) -> TickInputs | None:
    """The declared inputs of controller for ticks k < n (`TickInputs`); None when it declares
    none. ValueError for a missing input or one with fewer than n values."""
    names = tuple(getattr(controller, "inputs", ()))
    if not names:
        return None
    given = dict(inputs or {})
    missing = [name for name in names if name not in given]
    if missing:
        have = ", ".join(repr(k) for k in given) or "none"
        raise ValueError(f"{type(controller).__name__} reads the recorded input(s) {', '.join(map(repr, missing))}, "
                         f"which the run does not give (it gives {have}); map them from the recording "
                         "(ColumnMapping inputs, --input NAME=COLUMN)")
    columns = []
    for name in names:
        arr = np.asarray(given[name], dtype=float)
        if arr.ndim not in (1, 2) or len(arr) < n:
            raise ValueError(f"recorded input {name!r} must have one value per tick ({n}), got shape {arr.shape}")
        columns.append(arr[:n].tolist() if arr.ndim == 1 else arr[:n])
    return TickInputs(names, columns)


def describe_error(exc: BaseException) -> str:
    """"ZeroDivisionError: bug (raised by the controller at tick 3)": type, message, PEP 678 notes."""
    text = type(exc).__name__ + (f": {exc}" if str(exc) else "")
    notes = getattr(exc, "__notes__", None) or []
    return text + "".join(f" ({note})" for note in notes)


def _stop(daq: DAQ, clock: Clock, recorder: Recorder | None, tick: int, reason: str,
          detail: str) -> tuple[str, str, str, str]:
    """0 V, then the recorder's stop, then the clock's. Returns (reason, detail, safe_state,
    safe_state_detail); a DAQ raising here is reported, never raised."""
    safe, safe_detail = "commanded", ""
    try:
        confirmed = daq.safe_state()
        safe = "confirmed" if confirmed is True else "link lost" if confirmed is False else "commanded"
    except Exception as exc:  # noqa: BLE001 - reported in the result and the log
        safe, safe_detail = "unconfirmed", describe_error(exc)
    if safe == "unconfirmed" and reason == "completed":
        reason, detail = "error", "the output was not confirmed at 0 V after the last tick"
    logged = detail
    if safe in ("unconfirmed", "link lost"):
        logged += f"; 0 V {SAFE_STATES[safe]}" + (f": {safe_detail}" if safe_detail else "")
    try:
        if recorder is not None:
            recorder.stopped(tick, reason, logged)
    finally:
        clock.stop()
    return reason, detail, safe, safe_detail


class TickArrays:
    """A recorder that keeps preallocated (n, B) arrays, no I/O: y the measurement, V; u the
    command as written, V; q the link angle from ground truth, rad (nan where none came);
    stop = (tick, reason, detail) once the run ended."""

    @property
    def reads_state(self) -> bool:
        """False: this record() ignores the controller's state (a subclass's own record() may read it)."""
        return type(self).record is not TickArrays.record

    def __init__(self, n: int, batch: int | None = None) -> None:
        self.n, self.batch = n, 1 if batch is None else batch
        self.y, self.u, self.q = (np.full((n, self.batch), np.nan) for _ in range(3))
        self.stop: tuple[int, str, str] | None = None

    def record(self, tick: int, reference: Any, measurement: Any, command: Any,
               controller_state: Mapping[str, Any], truth: Mapping[str, Any] | None) -> None:
        self.y[tick] = measurement
        self.u[tick] = command
        if truth is not None:
            self.q[tick] = truth["q"]

    def record_block(self, first_tick: int, columns: Mapping[str, np.ndarray]) -> None:
        """Ticks first_tick.. at once (`RunLogger.record_block`'s columns, (c,) each)."""
        rows = slice(first_tick, first_tick + len(columns["reference"]))
        self.y[rows] = columns["measurement"][:, None]
        self.u[rows] = columns["command"][:, None]
        if "t.q" in columns:
            self.q[rows] = columns["t.q"][:, None]

    def stopped(self, tick: int, reason: str, detail: str) -> None:
        self.stop = (tick, reason, detail)
