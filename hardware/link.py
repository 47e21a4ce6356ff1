"""The message link over a byte transport (a pyserial port, or anything with read/write).

  port = serial.serial_for_url("loop://", timeout=0.01)   # or /dev/ttyACM0, or a pty
  link = Link(port)
  link.send(Command(for_tick=3, volts=1.0))
  msg = link.receive(timeout=0.01)                         # next valid message or None

Transport apart from protocol: the link numbers outgoing frames, splits and checks incoming
ones, and counts what it rejected (`bad_frames`) and what never arrived (`lost`, from
sequence gaps). A transport error (the device unplugged, EOF on a pty) is `LinkLost`.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass
from typing import Any

from .daq import DAQError
from .framing import FrameError, FrameSplitter, unframe
from .protocol import Message, ProtocolError, decode, encode, seq_gap


class LinkLost(DAQError):
    """The transport failed: the device was unplugged or closed its end."""


@dataclass
class LinkStats:
    """Counts of one link. frames: valid frames received. bad_frames: chunks rejected (COBS,
    CRC, version, type, length). lost: frames that never arrived (sequence gaps). sent:
    frames sent. max_gap: most frames lost in one gap. bytes_in / bytes_out."""

    frames: int = 0
    bad_frames: int = 0
    lost: int = 0
    sent: int = 0
    max_gap: int = 0
    bytes_in: int = 0
    bytes_out: int = 0
    last_error: str = ""

    def to_dict(self) -> dict[str, Any]:
        return dict(vars(self))


class Link:
    """Framed, numbered, checked messages over a byte port (pyserial's Serial API subset:
    read(n), write(b), in_waiting, timeout, close())."""

    def __init__(self, port: Any, *, name: str = "") -> None:
        # port.timeout is the slice a blocking read waits before the deadline is rechecked;
        # it is not changed per call (pyserial reconfigures the tty on every change)
        self.port = port
        self.name = name or getattr(port, "name", None) or getattr(port, "port", None) or "link"
        self.stats = LinkStats()
        self._splitter = FrameSplitter()
        self._inbox: deque[tuple[Message, int, int]] = deque()  # (message, seq, frames lost before it)
        self._tx_seq = 0
        self._rx_seq: int | None = None
        self._lost = False
        #: set to a list to keep the payload of every frame accepted (tests, diagnostics)
        self.accepted: list[bytes] | None = None

    # -- sending --------------------------------------------------------------------------------
    def send(self, msg: Message) -> None:
        wire = encode(msg, self._tx_seq)
        self._tx_seq = (self._tx_seq + 1) & 0xFFFF
        try:
            self.port.write(wire)
        except Exception as exc:  # noqa: BLE001 - pyserial raises SerialException (an OSError) or OSError
            raise self._lost_error("write", exc) from exc
        self.stats.sent += 1
        self.stats.bytes_out += len(wire)

    # -- receiving ------------------------------------------------------------------------------
    def poll(self) -> None:
        """Read whatever has arrived, without blocking."""
        self._read_into_inbox(block=False)

    def receive(self, timeout: float | None) -> tuple[Message, int] | None:
        """The next valid message and the number of frames lost just before it, or None after
        timeout seconds (None: wait forever). Rejected chunks are counted and skipped."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self._inbox:
            remaining = None if deadline is None else deadline - time.monotonic()
            if remaining is not None and remaining <= 0:
                return None
            self._read_into_inbox(block=True)
        msg, _seq, gap = self._inbox.popleft()
        return msg, gap

    def pending(self) -> int:
        """Valid messages received and not yet taken."""
        return len(self._inbox)

    def discard_input(self) -> None:
        """Drop everything received so far (stale samples before a start)."""
        self.poll()
        self._inbox.clear()

    def _read_into_inbox(self, *, block: bool) -> None:
        port = self.port
        try:
            waiting = port.in_waiting
            if waiting:
                data = port.read(waiting)
            elif block:
                data = port.read(1)  # waits at most port.timeout (the link's slice)
                if data:
                    more = port.in_waiting
                    if more:
                        data += port.read(more)
            else:
                return
        except Exception as exc:  # noqa: BLE001 - SerialException, OSError, termios.error
            raise self._lost_error("read", exc) from exc
        if not data:
            return
        self.stats.bytes_in += len(data)
        for chunk in self._splitter.feed(data):
            try:
                raw = unframe(chunk)
                msg, seq = decode(raw)
            except (FrameError, ProtocolError) as exc:
                self.stats.bad_frames += 1
                self.stats.last_error = str(exc)
                continue
            gap = seq_gap(self._rx_seq, seq)
            if gap >= 0x8000:  # a duplicate or a restarted sender: resynchronise, lose nothing
                gap = 0
            self._rx_seq = seq
            if self.accepted is not None:
                self.accepted.append(raw)
            self.stats.frames += 1
            self.stats.lost += gap
            self.stats.max_gap = max(self.stats.max_gap, gap)
            self._inbox.append((msg, seq, gap))

    def _lost_error(self, what: str, exc: BaseException) -> LinkLost:
        self._lost = True
        return LinkLost(f"{self.name}: link lost on {what} (device unplugged or closed its end?): {exc}")

    @property
    def is_lost(self) -> bool:
        return self._lost

    def close(self) -> None:
        try:
            self.port.close()
        except Exception:  # noqa: BLE001 - closing a dead port
            pass
