"""The serial bridge's messages, version 1: what host and microcontroller say to each other.

  wire = encode(Command(for_tick=41, volts=1.25), seq=7)      # one framed message
  msg, seq = decode(unframe(chunk))                           # ProtocolError if malformed

Every payload starts with a 4-byte header: protocol version (u8, `VERSION`), message type
(u8), the sender's sequence number (u16); then the body; all little-endian, floats IEEE-754
float32. Each side numbers its own frames 0, 1, 2, ... (mod 2**16), so a receiver counts
lost frames from the gaps. Host -> device: Hello, Start, Stop, Command. Device -> host:
Info (answers Hello), Sample (every tick while started), Status (answers Stop), Fault.

The device owns the clock: after Start it samples the ADC every period, sends a Sample
with its tick count, and applies each Command on arrival. Its watchdog sets the output to
0 V (and latches WATCHDOG until the next Start) when no valid Command came for
`watchdog_ms`, at most `WATCHDOG_MS_MAX` (a longer one in a Hello is held to it). Layouts (bytes after the header):

  Hello    0x01  period_us u32, watchdog_ms u16                          6
  Start    0x02  -                                                       0
  Stop     0x03  -                                                       0
  Command  0x10  for_tick u32, volts f32                                 8
  Info     0x81  fw_major u8, fw_minor u8, period_us u32, watchdog_ms u16,
                 adc_bits u8, dac_bits u8, full_scale_mv u16             12
  Sample   0x90  tick u32, ain f32, aout f32, cmd_tick u32, flags u8,
                 rx_errors u16                                           19
  Status   0x91  (the Sample layout)                                     19
  Fault    0xE0  code u8, tick u32                                       5
"""

from __future__ import annotations

import dataclasses
import enum
import struct
from dataclasses import dataclass
from typing import ClassVar

from .daq import MAX_SILENCE_S
from .framing import frame

VERSION = 1
HEADER = struct.Struct("<BBH")
#: The longest device watchdog, ms (`daq.MAX_SILENCE_S`; the firmware's WATCHDOG_MS_MAX): the
#: device holds a Hello's longer one to this, and reports what it took in its Info.
WATCHDOG_MS_MAX = round(MAX_SILENCE_S * 1000)
#: cmd_tick of a Sample before any Command was applied.
NO_TICK = 0xFFFFFFFF


class ProtocolError(ValueError):
    """A payload is not a valid message of this protocol version."""


class Flags(enum.IntFlag):
    """Sample.flags: the device's state during the tick that ended with this sample."""

    OUTPUT_ENABLED = 0x01   # the output follows commands (after Start, before Stop/watchdog)
    WATCHDOG = 0x02         # no command within watchdog_ms: output forced to 0 V, latched
    COMMAND_LATE = 0x04     # no command for the previous tick arrived before this tick
    SENSOR_FAULT = 0x08     # the analog front end reports the sensor open or saturated
    OVERRUN = 0x10          # the device itself missed a tick (firmware or emulator late)
    RX_ERROR = 0x20         # a malformed or out-of-sequence frame arrived since the last sample


class FaultCode(enum.IntEnum):
    WATCHDOG = 1            # commands stopped: output forced to 0 V
    BAD_VERSION = 2         # a frame of another protocol version arrived
    BAD_MESSAGE = 3         # an unknown message type or wrong length
    SENSOR = 4              # the sensor front end failed
    OVERRUN = 5             # the device missed its own deadline


@dataclass(frozen=True)
class Message:
    """Base of all messages; `TYPE` is the type byte, `BODY` the body's struct."""

    TYPE: ClassVar[int]
    BODY: ClassVar[struct.Struct]

    def body(self) -> bytes:
        try:
            return self.BODY.pack(*astuple_shallow(self))
        except struct.error as exc:  # a field beyond its wire type (u16, u32, ...)
            raise ProtocolError(f"{self!r} does not fit the {type(self).__name__} layout: {exc}") from None


@dataclass(frozen=True)
class Hello(Message):
    TYPE: ClassVar[int] = 0x01
    BODY: ClassVar[struct.Struct] = struct.Struct("<IH")
    period_us: int = 1000
    watchdog_ms: int = 50


@dataclass(frozen=True)
class Start(Message):
    TYPE: ClassVar[int] = 0x02
    BODY: ClassVar[struct.Struct] = struct.Struct("<")


@dataclass(frozen=True)
class Stop(Message):
    TYPE: ClassVar[int] = 0x03
    BODY: ClassVar[struct.Struct] = struct.Struct("<")


@dataclass(frozen=True)
class Command(Message):
    TYPE: ClassVar[int] = 0x10
    BODY: ClassVar[struct.Struct] = struct.Struct("<If")
    for_tick: int = 0
    volts: float = 0.0


@dataclass(frozen=True)
class Info(Message):
    TYPE: ClassVar[int] = 0x81
    BODY: ClassVar[struct.Struct] = struct.Struct("<BBIHBBH")
    fw_major: int = 1
    fw_minor: int = 0
    period_us: int = 1000
    watchdog_ms: int = 50
    adc_bits: int = 12
    dac_bits: int = 12
    full_scale_mv: int = 10000


@dataclass(frozen=True)
class Sample(Message):
    TYPE: ClassVar[int] = 0x90
    BODY: ClassVar[struct.Struct] = struct.Struct("<IffIBH")
    tick: int = 0
    ain: float = 0.0
    aout: float = 0.0
    cmd_tick: int = NO_TICK
    flags: int = 0
    rx_errors: int = 0


@dataclass(frozen=True)
class Status(Sample):
    TYPE: ClassVar[int] = 0x91


@dataclass(frozen=True)
class Fault(Message):
    TYPE: ClassVar[int] = 0xE0
    BODY: ClassVar[struct.Struct] = struct.Struct("<BI")
    code: int = 0
    tick: int = 0


def astuple_shallow(msg: Message) -> tuple:
    """The message's field values in declaration order (ClassVars excluded)."""
    names = _FIELDS.get(type(msg))
    if names is None:
        names = _FIELDS[type(msg)] = tuple(f.name for f in dataclasses.fields(msg))
    return tuple(getattr(msg, n) for n in names)


_FIELDS: dict[type, tuple[str, ...]] = {}

MESSAGES: dict[int, type[Message]] = {m.TYPE: m for m in (Hello, Start, Stop, Command, Info, Sample, Status, Fault)}


def payload(msg: Message, seq: int) -> bytes:
    """The unframed payload of msg: header + body."""
    return HEADER.pack(VERSION, msg.TYPE, seq & 0xFFFF) + msg.body()


def encode(msg: Message, seq: int) -> bytes:
    """msg as it goes on the wire: framed (COBS + CRC + delimiter)."""
    return frame(payload(msg, seq))


def decode(data: bytes) -> tuple[Message, int]:
    """(message, sequence number) of an unframed payload; ProtocolError when malformed."""
    if len(data) < HEADER.size:
        raise ProtocolError(f"payload of {len(data)} bytes is shorter than the {HEADER.size}-byte header")
    version, mtype, seq = HEADER.unpack_from(data)
    if version != VERSION:
        raise ProtocolError(f"protocol version {version}, expected {VERSION}")
    cls = MESSAGES.get(mtype)
    if cls is None:
        raise ProtocolError(f"unknown message type 0x{mtype:02X}")
    body = data[HEADER.size:]
    if len(body) != cls.BODY.size:
        raise ProtocolError(f"{cls.__name__} body of {len(body)} bytes, expected {cls.BODY.size}")
    return cls(*cls.BODY.unpack(body)), seq


def seq_gap(previous: int | None, seq: int) -> int:
    """Frames lost between sequence numbers previous and seq (mod 2**16); 0 when consecutive."""
    if previous is None:
        return 0
    return (seq - previous - 1) & 0xFFFF
