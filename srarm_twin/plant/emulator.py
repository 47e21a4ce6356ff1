"""The twin behind a pseudo-terminal, speaking the bridge protocol in real time.

  with Emulator(load_params("lab-arm"), faults=FaultSpec.parse("drop=0.02")) as emu:
      emu.start()                                  # serve in a thread (or emu.serve() here)
      daq = open_daq(f"serial://{emu.path}")       # the host side cannot tell it from a board
  emu.faults.record, emu.device.stats              # what was injected, what the device saw

`hardware.device.BridgeDevice` with the twin as its front end, paced by a `RealTimeClock`; its
timing and fault clock: docs/ARCHITECTURE.md ("Fitting, validating, watching": emulator).
"""

from __future__ import annotations

import contextlib
import errno
import os
import select
import threading
import time
import tty
from dataclasses import dataclass, field
from typing import Any

from hardware.device import BridgeDevice
from hardware.faults import FaultInjector, FaultSpec
from hardware.realtime import OverrunPolicy, RealTimeClock
from hardware.tuning import TuningRequest, realtime_tuning

from srarm_twin.core.params import TwinParams
from srarm_twin.plant.twin import Twin


@dataclass
class EmulatorStats:
    ticks: int = 0
    overruns: int = 0
    tx_overflow: int = 0
    rx_bytes: int = 0
    unplugged: bool = False
    #: (device tick, periods skipped) each time the emulator was late: 1 + skipped periods of physics
    overruns_at: list[tuple[int, int]] = field(default_factory=list)


class Emulator(contextlib.AbstractContextManager):
    """The SR-ARM bridge device, emulated on a pty.

    rate: Hz. faults: what to inject (seeded by `seed`). watchdog_ms: the watchdog's default (the host's
    Hello may change it). link: a symlink to the pty at this path. fifo: SCHED_FIFO priority (1-99)
    where permitted (`fifo_result`). live: a Recorder (`live.LiveView`) told each started device
    tick's sample, output and ground truth. What the device sends passes through `device.send_bytes`."""

    def __init__(self, params: TwinParams, *, rate: float = 1000.0, faults: FaultSpec | None = None,
                 seed: int = 0, watchdog_ms: int = 50, link: str | None = None, fifo: int | None = None,
                 live: Any = None) -> None:
        self.live = live
        self._k0: int | None = None  # the device tick of the host's first Start: fault time 0
        self.params = params
        self.period = 1.0 / rate
        self.twin = Twin(params, control_period=self.period)
        self._override: float | None = None   # a disconnected sensor's reading
        self.faults = FaultInjector(faults or FaultSpec(), seed=seed)
        self.stats = EmulatorStats()
        self._tuning = TuningRequest(fifo=fifo)
        self.fifo_result = "not asked"
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.path = os.ttyname(self._slave)
        self.link = link
        if link:
            if os.path.lexists(link):
                os.unlink(link)
            os.symlink(self.path, link)
        self.device = BridgeDevice(self, send=self._send, period_us=round(self.period * 1e6),
                                   watchdog_ms=watchdog_ms, full_scale=params.daq.range,
                                   adc_bits=params.daq.adc_bits, dac_bits=params.daq.dac_bits)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t = 0.0            # device time, s
        self._open = True
        self.error: BaseException | None = None
        self.clock: RealTimeClock | None = None

    @property
    def url(self) -> str:
        return f"serial://{self.path}"

    # -- the device's front end (`hardware.device.FrontEnd`): volts through the twin's sensor and amplifier chain
    def sample(self) -> float:
        y = self.twin.measure()
        return y if self._override is None else self._override

    def apply(self, volts: float) -> None:
        self.twin.apply_command(volts)

    def _send(self, frame: bytes) -> None:
        out = self.faults.outgoing(frame, self._t)
        if not out or not self._open:
            return
        try:
            os.write(self._master, out)
        except BlockingIOError:
            self.stats.tx_overflow += 1   # nobody reads the other end: the frame is lost
        except OSError as exc:
            if exc.errno not in (errno.EIO, errno.EBADF):
                raise

    def _service(self, seconds: float) -> None:
        """Sleep for seconds, handling the host's bytes as they arrive (the clock's sleep)."""
        end = time.monotonic() + seconds
        while (remaining := end - time.monotonic()) > 0:
            if not self._open:
                time.sleep(remaining)
                return
            try:
                ready, _, _ = select.select([self._master], [], [], remaining)
            except (OSError, ValueError):
                continue
            if not ready:
                return
            try:
                data = os.read(self._master, 4096)
            except BlockingIOError:
                continue
            except OSError:
                time.sleep(max(0.0, end - time.monotonic()))
                return
            if self.faults.stalled(self._t):
                continue
            self.stats.rx_bytes += len(data)
            self.device.receive(self.faults.incoming(data))

    def serve(self, duration: float | None = None) -> None:
        """Run the device until stop(), `duration` s of device time, or an unplug fault; the
        output is at 0 V when this returns or raises."""
        clock = self.clock = RealTimeClock(self.period, policy=OverrunPolicy.never(), spin=0.0,
                                           sleep=self._service)
        n_end = None if duration is None else round(duration / self.period)
        with realtime_tuning(self._tuning) as tuned:  # SCHED_FIFO: the calling thread only (Linux: pid 0)
            self.fifo_result = tuned.results.get("SCHED_FIFO", "not asked")
            clock.start()
            k = 0
            try:
                stalled_ticks = 0
                while not self._stop.is_set() and (n_end is None or k < n_end):
                    if self._k0 is None and self.device.started:
                        self._k0 = k
                    self._t = (k - self._k0) * self.period if self._k0 is not None else -1.0
                    if self._open and self.faults.unplugged(self._t):
                        self._unplug()
                    self._override = self.faults.sensor_override(self._t, self.params.sensor.range)
                    if self.faults.stalled(self._t):
                        stalled_ticks += 1
                    else:
                        self.device.on_tick(skipped=stalled_ticks)
                        stalled_ticks = 0
                        live = self.live
                        if live is not None and self.device.started and live.due(self.device.tick):
                            live.record(self.device.tick, None, self.device.last_ain, self.device.output, {},
                                        self.twin.truth())
                    if not self._open and (self.device.watchdog_tripped or not self.device.started):
                        break   # unplugged: ran until the device's own watchdog put 0 V out
                    nxt = clock.tick()
                    skipped = nxt - k - 1
                    self.stats.overruns += skipped
                    if skipped and self.device.started:
                        self.stats.overruns_at.append((self.device.tick, skipped))
                    self.twin.advance(nxt - k)
                    self.stats.ticks += nxt - k
                    k = nxt
            except BaseException as exc:  # noqa: BLE001 - reported to the thread's owner
                self.error = exc
                raise
            finally:
                clock.stop()
                self.device.power_off()   # however serving ends, the emulated output ends at 0 V

    def _unplug(self) -> None:
        """Close the device's end: the host's next read fails; the device runs on unheard."""
        self._open = False
        self.stats.unplugged = True
        for fd in (self._master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)

    def start(self, duration: float | None = None) -> Emulator:
        """Serve in a background thread."""
        self._thread = threading.Thread(target=self._serve_quietly, args=(duration,), name="srarm-emulator",
                                        daemon=True)
        self._thread.start()
        return self

    def _serve_quietly(self, duration: float | None) -> None:
        with contextlib.suppress(BaseException):  # kept in self.error, raised by stop()
            self.serve(duration)

    def stop(self) -> None:
        """Stop serving; if the background thread of `start` failed, raise its error here (once)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
            error, self.error = self.error, None
            if error is not None:
                raise RuntimeError(f"the emulated device's thread failed: {type(error).__name__}: {error}") from error

    def close(self) -> None:
        """Stop serving and close the pty; harmless twice. Raises as `stop` does, the pty closed."""
        try:
            self.stop()
        finally:
            if self._open:
                self._unplug()
                self.stats.unplugged = False
            if self.link and os.path.islink(self.link):
                os.unlink(self.link)

    def __exit__(self, exc_type: object, exc: BaseException | None, tb: object) -> None:
        try:
            self.close()
        except RuntimeError as failed:  # the device's thread failed too: the block's error stays the one raised
            if exc is None:
                raise
            exc.add_note(str(failed))

    def report(self) -> dict[str, object]:
        """Counts for a person or a test: ticks, overruns, faults injected, device counters."""
        return {"ticks": self.stats.ticks, "overruns": self.stats.overruns, "tx_overflow": self.stats.tx_overflow,
                "unplugged": self.stats.unplugged, "fifo": self.fifo_result, "faults": self.faults.record.to_dict(),
                "device": vars(self.device.stats).copy(), "output": self.device.output,
                "lateness_us": self.clock.stats.lateness_percentiles() if self.clock else {}}
