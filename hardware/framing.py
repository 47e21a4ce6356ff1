"""Byte framing of the serial bridge: COBS, CRC-16/CCITT-FALSE, and a stream splitter.

  wire = frame(payload)                 # COBS(payload + crc16 LE) + b"\\x00"
  splitter = FrameSplitter()
  for chunk in splitter.feed(data):     # whole frames between 0x00 delimiters
      payload = unframe(chunk)          # FrameError on bad COBS or CRC

COBS (Cheshire & Baker, 1999) leaves no 0x00 inside a frame, so 0x00 is the delimiter and a
receiver resynchronises at the next one after any corruption. The CRC is CRC-16/CCITT-FALSE:
polynomial 0x1021, initial value 0xFFFF, no reflection, no final XOR; check value 0x29B1 for
the ASCII bytes "123456789". It is appended little-endian to the payload before COBS.
The firmware (`hardware/firmware/srarm_bridge/protocol.cpp`) implements the same functions,
and both are checked against `hardware/firmware/protocol_vectors.txt`.
"""

from __future__ import annotations

from collections.abc import Iterator

#: The largest payload (before CRC and COBS) a frame may carry; longer chunks are rejected.
MAX_PAYLOAD = 254


class FrameError(ValueError):
    """A chunk between delimiters is not a valid frame (bad COBS, bad CRC, too short or long)."""


def _crc_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
        table.append(crc)
    return table


_TABLE = _crc_table()


def crc16(data: bytes | bytearray | memoryview, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE of data (poly 0x1021, init 0xFFFF, MSB first, no final XOR)."""
    for b in data:
        crc = ((crc << 8) & 0xFFFF) ^ _TABLE[((crc >> 8) ^ b) & 0xFF]
    return crc


def cobs_encode(data: bytes | bytearray) -> bytes:
    """Consistent Overhead Byte Stuffing: the result has no 0x00 byte (delimiter not added)."""
    out = bytearray([0])
    code_at, code = 0, 1
    for b in data:
        if code == 0xFF:  # a full block closes only when more data follows (canonical COBS)
            out[code_at] = code
            code_at, code = len(out), 1
            out.append(0)
        if b == 0:
            out[code_at] = code
            code_at, code = len(out), 1
            out.append(0)
        else:
            out.append(b)
            code += 1
    out[code_at] = code
    return bytes(out)


def cobs_decode(data: bytes | bytearray) -> bytes:
    """Undo cobs_encode; FrameError when data is not a valid COBS block."""
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        code = data[i]
        if code == 0:
            raise FrameError("COBS block contains a zero byte")
        end = i + code
        if end > n:
            raise FrameError(f"COBS code {code} at offset {i} runs past the block's end ({n} bytes)")
        block = data[i + 1:end]
        if 0 in block:
            raise FrameError("COBS block contains a zero byte")
        out += block
        i = end
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)


def frame(payload: bytes | bytearray) -> bytes:
    """The wire form of a payload: COBS(payload + CRC-16 little-endian) + 0x00."""
    if len(payload) > MAX_PAYLOAD:
        raise FrameError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    crc = crc16(payload)
    return cobs_encode(bytes(payload) + bytes((crc & 0xFF, crc >> 8))) + b"\x00"


def unframe(chunk: bytes | bytearray) -> bytes:
    """The payload of one chunk received between delimiters (delimiter not included)."""
    if len(chunk) < 3:
        raise FrameError(f"frame of {len(chunk)} bytes is too short (at least 3 with the CRC)")
    if len(chunk) > MAX_PAYLOAD + 4:
        raise FrameError(f"frame of {len(chunk)} bytes is too long (at most {MAX_PAYLOAD + 4})")
    raw = cobs_decode(chunk)
    if len(raw) < 2:
        raise FrameError("frame has no CRC")
    payload, got = raw[:-2], raw[-2] | (raw[-1] << 8)
    want = crc16(payload)
    if got != want:
        raise FrameError(f"CRC mismatch: frame says 0x{got:04X}, payload gives 0x{want:04X}")
    return payload


class FrameSplitter:
    """Cut a byte stream into chunks at 0x00; an over-long chunk is dropped whole.

    `overflows` counts chunks dropped for length (the bytes before a lost delimiter)."""

    def __init__(self, max_chunk: int = MAX_PAYLOAD + 4) -> None:
        self._buf = bytearray()
        self._skip = False
        self.max_chunk = max_chunk
        self.overflows = 0

    def feed(self, data: bytes | bytearray) -> Iterator[bytes]:
        start = 0
        while True:
            end = data.find(0, start)
            if end < 0:
                self._buf += data[start:]
                if len(self._buf) > self.max_chunk:
                    self._buf.clear()
                    if not self._skip:
                        self.overflows += 1
                    self._skip = True
                return
            self._buf += data[start:end]
            start = end + 1
            if self._skip:
                self._skip = False
                self._buf.clear()
                continue
            if len(self._buf) > self.max_chunk:
                self.overflows += 1
                self._buf.clear()
            elif self._buf:
                chunk = bytes(self._buf)
                self._buf.clear()
                yield chunk

    def reset(self) -> None:
        self._buf.clear()
        self._skip = False
