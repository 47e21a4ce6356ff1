"""Optional real-time tuning of the process for a hardware run, each item only when asked.

  with realtime_tuning(TuningRequest(fifo=80, mlock=True, dma_latency=0, gc_freeze=True)) as report:
      print(report.lines())             # what was attempted, and what worked
      run_loop(...)
  # everything undone on exit

Each item is tried on its own; a failure (no CAP_SYS_NICE, no /dev/cpu_dma_latency, ...)
is reported, never fatal. Linux only where it matters (sched_setscheduler, mlockall).
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import gc
import os
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field

MCL_CURRENT, MCL_FUTURE = 1, 2


@dataclass(frozen=True)
class TuningRequest:
    """What to try. fifo: SCHED_FIFO priority 1-99 (None: leave the scheduler alone).
    mlock: lock all memory (mlockall). dma_latency: µs written to /dev/cpu_dma_latency
    (0 keeps CPUs out of deep C-states; None: leave it). gc_freeze: gc.freeze() and disable
    the collector for the run. cpu: pin the process to this CPU (None: leave it)."""

    fifo: int | None = None
    mlock: bool = False
    dma_latency: int | None = None
    gc_freeze: bool = False
    cpu: int | None = None

    def __post_init__(self) -> None:
        if self.fifo is not None and not (1 <= self.fifo <= 99):
            raise ValueError(f"SCHED_FIFO priority must be 1-99, got {self.fifo!r}")
        if self.dma_latency is not None and self.dma_latency < 0:
            raise ValueError(f"dma_latency must be >= 0 µs, got {self.dma_latency!r}")

    @property
    def empty(self) -> bool:
        return (self.fifo is None and not self.mlock and self.dma_latency is None
                and not self.gc_freeze and self.cpu is None)


@dataclass
class TuningReport:
    """One entry per attempted item: name -> "ok ..." or "failed: ..."."""

    results: dict[str, str] = field(default_factory=dict)

    def ok(self, name: str) -> bool:
        return self.results.get(name, "").startswith("ok")

    def lines(self) -> list[str]:
        return [f"{name}: {text}" for name, text in self.results.items()] or ["no real-time tuning requested"]


def _libc() -> ctypes.CDLL:
    return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)


@contextlib.contextmanager
def realtime_tuning(request: TuningRequest) -> Iterator[TuningReport]:
    """Apply what `request` asks, yield the report, undo it all on exit."""
    report = TuningReport()
    undo: list = []
    try:
        if request.cpu is not None:
            try:
                before = os.sched_getaffinity(0)
                os.sched_setaffinity(0, {request.cpu})
                undo.append(lambda: os.sched_setaffinity(0, before))
                report.results["cpu affinity"] = f"ok, pinned to CPU {request.cpu}"
            except (OSError, AttributeError, ValueError) as exc:
                report.results["cpu affinity"] = f"failed: {exc}"
        if request.fifo is not None:
            try:
                policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(request.fifo))
                undo.append(lambda: os.sched_setscheduler(0, policy, param))
                report.results["SCHED_FIFO"] = f"ok, priority {request.fifo}"
            except (OSError, AttributeError) as exc:
                report.results["SCHED_FIFO"] = f"failed: {exc} (needs CAP_SYS_NICE or an rtprio limit)"
        if request.mlock:
            try:
                libc = _libc()
                if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
                    raise OSError(ctypes.get_errno(), os.strerror(ctypes.get_errno()))
                undo.append(libc.munlockall)
                report.results["mlockall"] = "ok"
            except (OSError, AttributeError) as exc:
                report.results["mlockall"] = f"failed: {exc} (needs CAP_IPC_LOCK or a memlock limit)"
        if request.dma_latency is not None:
            try:
                fd = os.open("/dev/cpu_dma_latency", os.O_WRONLY)
                os.write(fd, struct.pack("i", request.dma_latency))
                undo.append(lambda: os.close(fd))  # the request holds while the file is open
                report.results["cpu_dma_latency"] = f"ok, {request.dma_latency} µs"
            except OSError as exc:
                report.results["cpu_dma_latency"] = f"failed: {exc}"
        if request.gc_freeze:
            was_enabled = gc.isenabled()
            gc.collect()
            gc.freeze()
            gc.disable()
            undo.append(lambda: (gc.unfreeze(), gc.enable() if was_enabled else None))
            report.results["gc"] = "ok, frozen and disabled for the run"
        yield report
    finally:
        for step in reversed(undo):
            with contextlib.suppress(Exception):
                step()
