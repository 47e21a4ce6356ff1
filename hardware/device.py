"""The bridge device's logic in Python: what the firmware does, for the emulator and tests.

  dev = BridgeDevice(front_end, send=port.write, period_us=1000, watchdog_ms=50)
  dev.receive(bytes_from_host)     # Hello -> Info, Start, Stop -> Status, Command -> output
  dev.on_tick()                    # every period (the device's clock): sample, send a Sample

It is the same state machine as `hardware/firmware/srarm_bridge/srarm_bridge.ino`, kept in
step with it by hand (the wire format by the shared test vectors). The analog front end is
anything with `sample() -> volts` and `apply(volts)`. The output is 0 V and disabled until
Start, after Stop, when the watchdog trips (no valid Command for watchdog_ms, which a Hello
sets and `protocol.WATCHDOG_MS_MAX` bounds) and on a sensor
fault (the reading within one ADC code of a rail, or not a number, for `sensor_fault_samples`
samples in a row: a potentiometer past its electrical range, an open wiper or an unplugged
sensor, which the front end's pull-up puts on the positive rail); both latch until the next
Start, are flagged in every Sample (WATCHDOG, SENSOR_FAULT) and announced by one Fault.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from .framing import FrameError, FrameSplitter, unframe
from .protocol import (NO_TICK, WATCHDOG_MS_MAX, Command, Fault, FaultCode, Flags, Hello, Info, Message,
                       ProtocolError, Sample, Start, Status, Stop, decode, encode, seq_gap)


class FrontEnd(Protocol):
    """The device's analog side: the ADC (sensor volts) and the DAC (command volts)."""

    def sample(self) -> float: ...

    def apply(self, volts: float) -> None: ...


@dataclass
class DeviceStats:
    ticks: int = 0
    samples_sent: int = 0
    commands: int = 0
    late_commands: int = 0
    rx_bad: int = 0
    rx_lost: int = 0
    watchdog_trips: int = 0
    sensor_faults: int = 0
    overruns: int = 0


#: Consecutive samples at an ADC rail that make a sensor fault (20 ms at 1 kHz); the firmware's
#: SENSOR_FAULT_SAMPLES.
SENSOR_FAULT_SAMPLES = 20


class BridgeDevice:
    """The microcontroller's protocol state machine, transport-free."""

    def __init__(self, front_end: FrontEnd, *, send: Callable[[bytes], None], period_us: int = 1000,
                 watchdog_ms: int = 50, full_scale: float = 10.0, adc_bits: int = 12, dac_bits: int = 12,
                 firmware: tuple[int, int] = (1, 0), sensor_fault_samples: int = SENSOR_FAULT_SAMPLES) -> None:
        if sensor_fault_samples < 1:
            raise ValueError(f"sensor_fault_samples must be >= 1, got {sensor_fault_samples!r}")
        if not (isinstance(watchdog_ms, int) and 1 <= watchdog_ms <= WATCHDOG_MS_MAX):
            raise ValueError(f"watchdog_ms must be an integer in [1, {WATCHDOG_MS_MAX}] ms, got {watchdog_ms!r}")
        self.front_end = front_end
        self.send_bytes = send
        self.period_us = period_us
        self.watchdog_ms = watchdog_ms
        self.full_scale = full_scale
        self.adc_bits, self.dac_bits = adc_bits, dac_bits
        self.firmware = firmware
        self.stats = DeviceStats()
        self._splitter = FrameSplitter()
        self._tx_seq = 0
        self._rx_seq: int | None = None
        self.started = False
        self.watchdog_tripped = False
        self.sensor_fault = False    # latched until the next Start
        self.sensor_fault_samples = sensor_fault_samples
        self._rail_run = 0
        self.tick = -1               # index of the last sample sent since Start
        self.output = 0.0            # volts on the DAC now
        self.cmd_tick = NO_TICK      # for_tick of the command on the DAC now
        self._since_command = 0      # ticks since the last valid command
        self._rx_error = False
        self._overrun = False
        self._late = False
        self.last_ain = 0.0          # the last ADC reading (a Status repeats it, sampling nothing)
        self.front_end.apply(0.0)

    # -- output ----------------------------------------------------------------------------------
    def _set_output(self, volts: float) -> None:
        v = min(max(volts, -self.full_scale), self.full_scale) if volts == volts else 0.0
        self.output = v
        self.front_end.apply(v)

    @property
    def enabled(self) -> bool:
        """Whether the output follows commands: started, no watchdog trip, no sensor fault."""
        return self.started and not self.watchdog_tripped and not self.sensor_fault

    def at_rail(self, volts: float) -> bool:
        """Whether a reading is within one ADC code of a rail (code <= 1 or >= 2**adc_bits - 2,
        codes mapped as the firmware maps them: 0 = -full_scale, 2**adc_bits - 1 = +full_scale);
        NaN and readings beyond full scale count as at a rail."""
        if not abs(volts) <= self.full_scale:
            return True
        top = (1 << self.adc_bits) - 1
        code = round((volts + self.full_scale) / (2.0 * self.full_scale) * top)
        return code <= 1 or code >= top - 1

    def _send(self, msg: Message) -> None:
        self.send_bytes(encode(msg, self._tx_seq))
        self._tx_seq = (self._tx_seq + 1) & 0xFFFF

    def _flags(self) -> int:
        f = Flags(0)
        if self.enabled:
            f |= Flags.OUTPUT_ENABLED
        if self.watchdog_tripped:
            f |= Flags.WATCHDOG
        if self.sensor_fault:
            f |= Flags.SENSOR_FAULT
        if self._late:
            f |= Flags.COMMAND_LATE
        if self._overrun:
            f |= Flags.OVERRUN
        if self._rx_error:
            f |= Flags.RX_ERROR
        return int(f)

    def _status(self, cls: type[Sample]) -> Sample:
        """A Status: the last sample's state, sampling nothing (OVERRUN belongs to a tick's Sample)."""
        return cls(max(self.tick, 0), self.last_ain, self.output,
                   self.cmd_tick, self._flags() & ~Flags.OVERRUN, min(self.stats.rx_bad + self.stats.rx_lost, 0xFFFF))

    def power_off(self) -> None:
        """The device stops: output 0 V and disabled, streaming off (as Stop, answering nothing)."""
        self.started = False
        self._set_output(0.0)
        self.cmd_tick = NO_TICK

    # -- host -> device ----------------------------------------------------------------------------
    def receive(self, data: bytes) -> None:
        """Handle bytes from the host (any chunking)."""
        for chunk in self._splitter.feed(data):
            try:
                msg, seq = decode(unframe(chunk))
            except ProtocolError as exc:
                self.stats.rx_bad += 1
                self._rx_error = True
                if "version" in str(exc):
                    self._send(Fault(FaultCode.BAD_VERSION, max(self.tick, 0)))
                continue
            except FrameError:
                self.stats.rx_bad += 1
                self._rx_error = True
                continue
            gap = seq_gap(self._rx_seq, seq)
            if gap < 0x8000:
                self.stats.rx_lost += gap
                if gap:
                    self._rx_error = True
            self._rx_seq = seq
            self.handle(msg)

    def handle(self, msg: Message) -> None:
        if isinstance(msg, Hello):
            if msg.period_us:
                self.period_us = msg.period_us
            if msg.watchdog_ms:
                self.watchdog_ms = min(msg.watchdog_ms, WATCHDOG_MS_MAX)
            self._send(Info(self.firmware[0], self.firmware[1], self.period_us, self.watchdog_ms,
                            self.adc_bits, self.dac_bits, round(self.full_scale * 1000)))
        elif isinstance(msg, Start):
            self.started = True
            self.watchdog_tripped = False
            self.sensor_fault = False
            self._rail_run = 0
            self.tick = -1
            self.cmd_tick = NO_TICK
            self._since_command = 0
            self._set_output(0.0)
        elif isinstance(msg, Stop):
            self.started = False
            self._set_output(0.0)
            self.cmd_tick = NO_TICK
            self._send(self._status(Status))
        elif isinstance(msg, Command):
            self.stats.commands += 1
            if self.enabled:
                self._set_output(msg.volts)
                self.cmd_tick = msg.for_tick
                self._since_command = 0
        # device -> host messages arriving here are ignored

    # -- the device's clock ------------------------------------------------------------------------
    def on_tick(self, skipped: int = 0) -> None:
        """One period has passed (plus `skipped` the device itself missed): sample and send."""
        if not self.started:
            return
        self.tick += 1 + skipped
        self.stats.ticks += 1 + skipped
        self._overrun = skipped > 0
        if skipped:
            self.stats.overruns += skipped
        self._since_command += 1 + skipped
        self._late = self.tick > 0 and self.cmd_tick != (self.tick - 1) & 0xFFFFFFFF
        if self._late and not self.watchdog_tripped:
            self.stats.late_commands += 1
        if not self.watchdog_tripped and self._since_command * self.period_us > self.watchdog_ms * 1000:
            self.watchdog_tripped = True
            self.stats.watchdog_trips += 1
            self._set_output(0.0)
            self._send(Fault(FaultCode.WATCHDOG, self.tick))
        ain = self.last_ain = float(self.front_end.sample())
        self._rail_run = self._rail_run + 1 if self.at_rail(ain) else 0
        if not self.sensor_fault and self._rail_run >= self.sensor_fault_samples:
            self.sensor_fault = True
            self.stats.sensor_faults += 1
            self._set_output(0.0)
            self._send(Fault(FaultCode.SENSOR, self.tick))
        self._send(Sample(self.tick, ain, self.output, self.cmd_tick, self._flags(),
                          min(self.stats.rx_bad + self.stats.rx_lost, 0xFFFF)))
        self.stats.samples_sent += 1
        self._rx_error = False
