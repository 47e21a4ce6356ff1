"""`serial://` — the microcontroller bridge over a serial port (USB CDC, UART, or a pty).

  daq = open_daq("serial:///dev/ttyACM0?baud=2000000&watchdog_ms=50&losses=5")
  clock = daq.native_clock(1e-3)          # the device owns the 1 kHz clock

The device speaks `hardware.protocol` (COBS + CRC-16 frames). Opening sends Hello and
checks the Info answer (protocol version, period, watchdog); the clock's start sends Start
(again until a Sample comes), and from then on each `tick()` blocks for the next Sample. `write()` sends a Command for the current
tick. A run is stopped safely (`LinkFault`, a SafetyTrip) when `losses` frames in a row were
lost, when the device's watchdog tripped, or when the device reports a sensor fault (its ADC
within a code of a rail for `device.SENSOR_FAULT_SAMPLES` samples in a row: a potentiometer
past its range, an open wiper or an unplugged sensor; the device has put 0 V out itself); a
transport failure (unplugged, the emulator's end closed) is `LinkLost`, a DAQError. In both
cases the device's own watchdog puts its output at 0 V within watchdog_ms of the last
command, whatever the host does.

URL options: baud (default 2000000; ignored by USB CDC and ptys), rate (Hz, 1000),
watchdog_ms (50), losses (consecutive lost frames that stop a run, 5), timeout (s without
a sample that stops a run, 0.05), hello_timeout (s, 1.0). watchdog_ms and timeout must lie
within [2 control periods, `daq.MAX_SILENCE_S`] (2-500 ms at 1 kHz): see there why. A hardware
run also stops when the link loses more than `SafetyLimits.max_loss_rate` of its frames in
either direction (`supervise_link`, `LossMonitor`).
"""

from __future__ import annotations

import time
from collections import Counter, deque
from collections.abc import Callable, Mapping
from typing import Any

import numpy.typing as npt

from .daq import DAQError, VoltageRange, check_silence
from .device import SENSOR_FAULT_SAMPLES
from .link import Link, LinkLost
from .paced import PacedDAQ
from .protocol import NO_TICK, VERSION, Command, Fault, FaultCode, Flags, Hello, Info, Sample, Start, Status, Stop
from .safety import SafetyTrip
from .url import ParsedURL


class LinkFault(SafetyTrip):
    """The bridge reported or suffered a fault that must stop the run (frames lost in a row,
    device watchdog, sensor fault)."""


class SerialDAQ(PacedDAQ):
    """A PacedDAQ over a `Link` to a bridge device; see the module docstring.

    port: an open pyserial-like port (serial_for_url(...), a pty, loop://). losses: consecutive
    lost frames that stop a run. timeout: s without a sample that stops it. confirm_timeout: s
    to wait for the device to confirm 0 V. keep_frames: keep every accepted payload in
    `link.accepted`.
    """

    def __init__(self, port: Any, *, url: str = "serial://", rate: float = 1000.0, watchdog_ms: int = 50,
                 losses: int = 5, timeout: float = 0.05, hello_timeout: float = 1.0,
                 confirm_timeout: float = 0.2, keep_frames: bool = False) -> None:
        if not (isinstance(losses, int) and losses >= 1):
            raise DAQError(f"{url}: losses must be an integer >= 1 frame, got {losses!r}")
        check_silence(url, "watchdog_ms", watchdog_ms, rate=rate, unit="ms")
        check_silence(url, "timeout", timeout, rate=rate)
        if rate > 1e6:
            raise DAQError(f"{url}: rate must be at most 1000000 Hz (a period of 1 µs), got {rate!r}")
        if not (0 < hello_timeout <= 60):
            raise DAQError(f"{url}: hello_timeout must be within (0, 60] s, got {hello_timeout!r}")
        self.url = url
        self.link = Link(port, name=url)
        if keep_frames:  # every accepted payload, from the handshake on (tests, diagnostics)
            self.link.accepted = []
        self.rate = float(rate)
        self.timeout = float(timeout)
        self.watchdog_ms = int(watchdog_ms)
        self.loss_limit = int(losses)
        self.confirm_timeout = confirm_timeout
        self.info: Info | None = None
        self.last: Sample | None = None
        self.faults: list[Fault] = []
        self.latency = Counter()        # ticks by which each applied command was late (0 = on time)
        self.device_rx_errors = 0
        self.loss: LossMonitor | None = None   # the supervisor's loss-rate limit (supervise_link)
        self._tick = 0
        self._commanded = False
        try:
            self.info = self._hello(hello_timeout)
        except BaseException:
            self.link.close()
            self._closed = True
            raise
        fs = self.info.full_scale_mv / 1000.0
        self.input_range = VoltageRange(-fs, fs)
        self.output_range = VoltageRange(-fs, fs)

    # -- handshake ------------------------------------------------------------------------------
    def _hello(self, timeout: float) -> Info:
        period_us = round(1e6 / self.rate)
        tries = 0

        def hello() -> Hello:
            nonlocal tries
            tries += 1
            return Hello(period_us, self.watchdog_ms)

        def accept(msg: Any) -> Info | None:
            if isinstance(msg, Info):
                if msg.period_us != period_us:
                    raise DAQError(f"{self.url}: device runs at period {msg.period_us} µs, "
                                   f"asked for {period_us} µs (rate {self.rate:g} Hz)")
                if msg.watchdog_ms != self.watchdog_ms:
                    raise DAQError(f"{self.url}: device took a watchdog of {msg.watchdog_ms} ms, asked for "
                                   f"{self.watchdog_ms} ms; flash the firmware of this release (hardware/firmware/)")
                return msg
            if isinstance(msg, Fault) and msg.code == FaultCode.BAD_VERSION:
                raise DAQError(f"{self.url}: device refused protocol version {VERSION}; "
                               "flash the firmware of this release (hardware/firmware/)")
            return None

        info = self._until_answered(hello, accept, timeout=timeout, resend_every=timeout / 4)
        if info is None:
            raise DAQError(f"{self.url}: no answer to Hello within {timeout:g} s ({tries} tries, "
                           f"{self.link.stats.bad_frames} bad frames); is the bridge firmware running "
                           "and the baud rate right?")
        return info

    def _until_answered(self, message: Callable[[], Any], accept: Callable[[Any], Any], *,
                        timeout: float, resend_every: float) -> Any:
        """Send message(), again every resend_every s (frames may be lost either way), until
        accept(reply) returns something other than None, or timeout s pass (then None)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.link.send(message())
            end = min(deadline, time.monotonic() + resend_every)
            while time.monotonic() < end:
                got = self.link.receive(end - time.monotonic())
                if got is None:
                    break
                result = accept(got[0])
                if result is not None:
                    return result
        return None

    # -- PacedDAQ -------------------------------------------------------------------------------
    def _begin(self, period: float) -> None:
        if round(period * 1e6) != self.info.period_us:
            raise DAQError(f"{self.url}: loop period {period * 1e6:g} µs differs from the device's "
                           f"{self.info.period_us} µs; open with ?rate={1.0 / period:g}")
        self.link.discard_input()
        self._commanded = False
        self.last = None
        # Start again until the first Sample shows the device streaming (a lossy link loses a
        # Start as it loses any frame); none within the timeout: the clock's first fetch trips
        self._until_answered(Start, lambda msg: msg if type(msg) is Sample else None, timeout=self.timeout,
                             resend_every=min(self.timeout / 2, max(0.01, 3 * period)))

    def _end(self) -> None:
        if self.link.is_lost:
            return
        self._stop_confirmed(self.confirm_timeout)

    def _await(self, timeout: float) -> tuple[float, int] | None:
        deadline = time.monotonic() + timeout
        self.link.poll()
        latest: Sample | None = None
        while True:
            while self.link.pending():
                msg, gap = self.link.receive(0)
                self._check_gap(gap)
                if type(msg) is Sample:
                    latest = msg
                    self._note_sample(msg)
                elif isinstance(msg, Fault):
                    self._note_fault(msg)
            if latest is not None:
                self._tick = latest.tick
                return latest.ain, latest.tick
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            got = self.link.receive(remaining)
            if got is None:
                return None
            msg, gap = got
            self._check_gap(gap)
            if type(msg) is Sample:
                latest = msg
                self._note_sample(msg)
            elif isinstance(msg, Fault):
                self._note_fault(msg)

    def supervise_link(self, max_rate: float | None, window: int) -> None:
        """Stop the run (LinkFault) when more than max_rate of the last `window` device ticks'
        frames were lost, either way (None: off); from `SafetyLimits.max_loss_rate`."""
        self.loss = None if max_rate is None else LossMonitor(max_rate, window, self.url)

    def _check_gap(self, gap: int) -> None:
        if gap >= self.loss_limit:
            raise LinkFault(f"{gap} consecutive frames lost (limit {self.loss_limit})", self._tick + 1,
                            f"{self.url}: {self.link.stats.lost} lost and {self.link.stats.bad_frames} "
                            "bad frames in all")

    def _note_sample(self, s: Sample) -> None:
        self.last = s
        self.device_rx_errors = s.rx_errors
        if self.loss is not None and self._running:
            self.loss.note(s.tick, self.link.stats.lost, s.rx_errors, self.link.stats.sent)
        if s.cmd_tick != NO_TICK and s.tick > 0:
            self.latency[max(0, s.tick - 1 - s.cmd_tick)] += 1
        if s.flags & Flags.WATCHDOG and self._commanded:
            raise LinkFault("device watchdog tripped", s.tick,
                            f"no command reached the device for {self.info.watchdog_ms} ms; its output is at 0 V")
        if s.flags & Flags.SENSOR_FAULT:
            raise LinkFault("device reports a sensor fault", s.tick,
                            f"its ADC read {s.ain:.3f} V, at a rail, for {SENSOR_FAULT_SAMPLES} samples: open wiper, "
                            f"unplugged sensor or past the potentiometer's range? (flags 0x{s.flags:02X}); output at 0 V")

    def _note_fault(self, f: Fault) -> None:
        self.faults.append(f)

    # -- DAQ ------------------------------------------------------------------------------------
    def _write(self, volts: npt.ArrayLike) -> None:
        v = float(volts)
        v = min(max(v, self.output_range.low), self.output_range.high) if v == v else 0.0
        self.link.send(Command(self._tick, v))
        if self._running:
            self._commanded = True

    def safe_state(self) -> bool:
        """Command 0 V and wait until the device's next frame shows 0 V on its output: True.

        False when the link is already lost (the device's watchdog sets 0 V on its own) or the
        DAQ is closed. DAQError when the device is alive but does not confirm within
        confirm_timeout."""
        if self._closed or self.link.is_lost:
            return False
        if not self._running:
            if not self._stop_confirmed(self.confirm_timeout):
                raise DAQError(f"{self.url}: device did not confirm Stop (0 V) within "
                               f"{self.confirm_timeout * 1e3:.0f} ms")
            return True

        def accept(msg: Any) -> bool | None:
            if isinstance(msg, Sample):
                self.last = msg
                self._tick = msg.tick
                if msg.aout == 0.0:
                    return True
            return None

        if self._until_answered(lambda: Command(self._tick, 0.0), accept, timeout=self.confirm_timeout,
                                resend_every=0.005):
            return True
        raise DAQError(f"{self.url}: device did not confirm 0 V within {self.confirm_timeout * 1e3:.0f} ms")

    def _stop_confirmed(self, timeout: float) -> bool:
        """Send Stop (again every 10 ms, frames may be lost) until a Status shows 0 V."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                self.link.send(Stop())
            except LinkLost:
                return False
            if self._await_status(min(0.01, max(0.0, deadline - time.monotonic()))):
                return True
        return False

    def _await_status(self, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                got = self.link.receive(deadline - time.monotonic())
            except LinkLost:
                return False
            if got is None:
                return False
            if type(got[0]) is Status:
                self.last = got[0]
                return got[0].aout == 0.0
        return False

    def _close(self) -> None:
        try:
            super()._close()
        except (DAQError, SafetyTrip):
            pass
        finally:
            self.link.close()

    def metadata(self) -> Mapping[str, object]:
        info = self.info
        return {**super().metadata(), "protocol_version": VERSION,
                "firmware": f"{info.fw_major}.{info.fw_minor}" if info else None,
                "device_period_us": info.period_us if info else None,
                "watchdog_ms": info.watchdog_ms if info else None,
                "adc_bits": info.adc_bits if info else None, "dac_bits": info.dac_bits if info else None,
                "loss_limit": self.loss_limit}

    def link_report(self) -> dict[str, object]:
        """What the link counted (for the run's log): frames, losses, latency histogram, the
        worst windowed loss rate either way (None without a loss limit)."""
        return {**self.link.stats.to_dict(), "device_rx_errors": self.device_rx_errors,
                "command_latency_ticks": {str(k): v for k, v in sorted(self.latency.items())},
                "faults": [(int(f.code), f.tick) for f in self.faults],
                "worst_loss_rate": self.loss.worst if self.loss is not None else None}


class LossMonitor:
    """Frames lost per direction over the last `window` device ticks; LinkFault past max_rate.

    down: frames the host missed (its sequence gaps), per device tick (the device sends one a
    tick); up: the host's frames the device found lost or bad (each Sample's rx_errors, a count
    that saturates at 65535, which stops the run too: past it the device can no longer tell), per
    frame the host sent in the window (a loaded host that sends fewer frames than the device has
    ticks must not dilute the rate). Checked once a whole window has passed."""

    def __init__(self, max_rate: float, window: int, url: str) -> None:
        self.max_rate, self.window, self.url = float(max_rate), int(window), url
        self._ring: deque[tuple[int, int, int, int]] = deque(maxlen=self.window + 1)
        self.worst = 0.0   # the highest windowed rate seen, either way

    def note(self, tick: int, down: int, up: int, sent: int) -> None:
        """Counts at device tick `tick`: frames lost down, host frames lost up, host frames sent."""
        ring = self._ring
        ring.append((tick, down, up, sent))
        t0, d0, u0, s0 = ring[0]
        span = tick - t0
        if span < self.window:
            return
        for way, lost, frames in (("device -> host", down - d0, span), ("host -> device", up - u0, sent - s0)):
            rate = lost / max(frames, lost, 1)
            self.worst = max(self.worst, rate)
            if rate > self.max_rate:
                raise LinkFault(f"the link lost {100 * rate:.1f} % of its frames {way} over the last {span} ticks "
                                f"(limit {100 * self.max_rate:g} %)", tick,
                                f"{self.url}: {lost} frames lost or bad; a link this poor no longer controls the arm")
        if up >= 0xFFFF:
            raise LinkFault("the device's count of lost or bad host frames saturated (65535)", tick,
                            f"{self.url}: it can no longer tell how many commands are lost")


def open_serial(url: ParsedURL) -> SerialDAQ:
    """serial:///dev/ttyACM0?baud=2000000&rate=1000&watchdog_ms=50&losses=5&timeout=0.05."""
    try:
        import serial
    except ImportError as exc:  # pragma: no cover - pyserial is a dependency
        raise DAQError("serial:// needs pyserial (pip install pyserial)") from exc
    if not url.target:
        raise DAQError(f"{url.text!r} names no port; expected serial:///dev/ttyACM0")
    known = {"baud", "rate", "watchdog_ms", "losses", "timeout", "hello_timeout"}
    unknown = set(url.options) - known
    if unknown:
        raise DAQError(f"{url.text!r}: unknown option(s) {', '.join(sorted(unknown))}; known: {', '.join(sorted(known))}")
    baud = url.number("baud", 2000000, integer=True)
    try:
        port = serial.serial_for_url(url.target, baudrate=baud, timeout=0.005,
                                     write_timeout=0.1, exclusive=True)
    except (serial.SerialException, ValueError) as exc:
        raise DAQError(f"cannot open {url.target!r}: {exc}") from exc
    try:
        return SerialDAQ(port, url=url.text, rate=url.number("rate", 1000.0),
                         watchdog_ms=url.number("watchdog_ms", 50, integer=True),
                         losses=url.number("losses", 5, integer=True), timeout=url.number("timeout", 0.05),
                         hello_timeout=url.number("hello_timeout", 1.0))
    except BaseException:
        port.close()
        raise
