"""Walk an MCAP file record by record from its start, tolerating a missing end.

  result = scan("run.mcap")       # ScanResult: channels, schemas, messages, metadata, attachments
  result.truncated, result.discarded_bytes, result.chunks

The mcap library's indexed reader starts from the summary at the end of the file, which a
killed writer never wrote; its stream reader stops with an exception at a half-written
record. Here every record is checked against the bytes actually present (MCAP spec,
https://mcap.dev/spec): a record that runs past the end of the file is the mark of a crash
(`truncated`, with the bytes dropped counted), everything before it is kept; a chunk is
kept only whole, decompressed and CRC-checked. A file that does not start with the MCAP
magic, a bad CRC, an unknown compression or a record that makes no sense raise `LogError`.
"""

from __future__ import annotations

import struct
import zlib
from array import array
from dataclasses import dataclass, field
from pathlib import Path

MAGIC = b"\x89MCAP0\r\n"
(HEADER, FOOTER, SCHEMA, CHANNEL, MESSAGE, CHUNK, MESSAGE_INDEX, CHUNK_INDEX, ATTACHMENT,
 ATTACHMENT_INDEX, STATISTICS, METADATA, METADATA_INDEX, SUMMARY_OFFSET, DATA_END) = range(1, 16)
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_RECORD = struct.Struct("<BQ")
_MESSAGE = struct.Struct("<BQHIQQ")


class LogError(ValueError):
    """A log file is missing, unreadable, or lacks what was asked of it."""


@dataclass(frozen=True)
class ChannelInfo:
    topic: str
    encoding: str
    schema_id: int


class ChannelMessages:
    """Where one channel's messages are: log times (ns) and, per message, its chunk (-1: outside
    any chunk) and byte span there. Numbers only, so a long log does not cost a Python object
    per message; `ScanResult.payloads` cuts the bytes out when they are wanted."""

    __slots__ = ("times", "chunk", "start", "end")

    def __init__(self) -> None:
        self.times, self.chunk, self.start, self.end = array("q"), array("q"), array("q"), array("q")

    def __len__(self) -> int:
        return len(self.times)


@dataclass
class ScanResult:
    """Everything found. messages[channel_id]: where its messages are, in file order."""

    path: Path
    library: str = ""
    schemas: dict[int, str] = field(default_factory=dict)
    schema_data: dict[int, tuple[str, bytes]] = field(default_factory=dict)
    channels: dict[int, ChannelInfo] = field(default_factory=dict)
    messages: dict[int, ChannelMessages] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)
    chunks: int = 0
    truncated: bool = False
    discarded_bytes: int = 0
    last_log_time: int | None = None
    summary: bool = False
    data: bytes = b""
    chunk_spans: list[tuple[int, int, str, int]] = field(default_factory=list)
    loose: list[bytes] = field(default_factory=list)

    def payloads(self, channel_id: int) -> list[bytes]:
        """The channel's message payloads, in file order (chunks decompressed again as needed)."""
        m = self.messages.get(channel_id)
        if m is None:
            return []
        out: list[bytes] = []
        current, records = -2, b""
        for ci, start, end in zip(m.chunk, m.start, m.end):
            if ci < 0:
                out.append(self.loose[start])
                continue
            if ci != current:
                begin, length, compression, size = self.chunk_spans[ci]
                records = _decompress(compression, self.data[begin:begin + length], size, f"{self.path} (chunk)")
                current = ci
            out.append(records[start:end])
        return out


class _Cursor:
    """Reads fields of one record body (a memoryview), failing with a LogError when short."""

    def __init__(self, data: memoryview, where: str) -> None:
        self.data, self.pos, self.where = data, 0, where

    def take(self, n: int) -> memoryview:
        if self.pos + n > len(self.data):
            raise LogError(f"{self.where}: a field runs past the end of its record")
        out = self.data[self.pos:self.pos + n]
        self.pos += n
        return out

    def u16(self) -> int:
        return _U16.unpack(self.take(2))[0]

    def u32(self) -> int:
        return _U32.unpack(self.take(4))[0]

    def u64(self) -> int:
        return _U64.unpack(self.take(8))[0]

    def string(self) -> str:
        try:
            return str(self.take(self.u32()), "utf-8")
        except UnicodeDecodeError as exc:
            raise LogError(f"{self.where}: a string is not UTF-8 ({exc})") from None

    def blob(self, width: int = 4) -> bytes:
        return bytes(self.take(self.u32() if width == 4 else self.u64()))

    def string_map(self) -> dict[str, str]:
        end = self.u32() + self.pos
        out = {}
        while self.pos < end:
            key = self.string()
            out[key] = self.string()
        return out


def _decompress(compression: str, data: bytes, size: int, where: str) -> bytes:
    try:
        if compression == "":
            return data
        if compression == "zstd":
            import zstandard
            return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
        if compression == "lz4":
            import lz4.frame
            return lz4.frame.decompress(data)
    except Exception as exc:  # the codecs raise their own error types
        raise LogError(f"{where}: cannot decompress ({compression}): {exc}") from None
    raise LogError(f"{where}: unknown compression {compression!r}")


def scan(path: str | Path) -> ScanResult:
    """Read every complete record of an MCAP file (see the module docstring)."""
    path = Path(path)
    if not path.is_file():
        raise LogError(f"log file {str(path)!r} does not exist" if not path.exists()
                       else f"log path {str(path)!r} is not a file")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise LogError(f"cannot read log file {str(path)!r}: {exc.strerror or exc}") from None
    if not data:
        raise LogError(f"{path}: the file is empty (0 bytes), not an MCAP log")
    if not data.startswith(MAGIC):
        if MAGIC.startswith(data):
            raise LogError(f"{path}: truncated before its first record ({len(data)} bytes)")
        raise LogError(f"{path}: not an MCAP file (starts with {data[:8]!r}, expected {MAGIC!r})")
    result = ScanResult(path, data=data)
    view = memoryview(data)
    pos, end = len(MAGIC), len(data)
    footer = False
    while pos < end:
        if pos + 9 > end:
            result.truncated, result.discarded_bytes = True, end - pos
            break
        op, length = _RECORD.unpack_from(view, pos)
        body_end = pos + 9 + length
        if op == 0 or DATA_END < op < 0x80:
            if not any(view[pos:end]):  # a zero-filled tail: a crash before the file system wrote the data
                result.truncated, result.discarded_bytes = True, end - pos
                break
            raise LogError(f"{path}: corrupt at byte {pos}: unknown record opcode {op:#04x}")
        if body_end > end:  # the record the writer was writing when it died
            result.truncated, result.discarded_bytes = True, end - pos
            break
        where = f"{path}: record at byte {pos}"
        body = view[pos + 9:body_end]
        if op == FOOTER:
            footer = True
            if bytes(view[body_end:body_end + 8]) != MAGIC:
                raise LogError(f"{where}: the footer is not followed by the closing magic")
            pos = body_end
            break
        _record(result, op, body, where, pos + 9)
        pos = body_end
    if not footer:
        result.truncated = True
    return result


def _record(result: ScanResult, op: int, body: memoryview, where: str, body_offset: int = -1) -> None:
    """One record; body_offset: where its body starts in the file (chunks only)."""
    c = _Cursor(body, where)
    if op == HEADER:
        c.string()
        result.library = c.string()
    elif op == SCHEMA:
        sid = c.u16()
        name, encoding = c.string(), c.string()
        result.schemas.setdefault(sid, name)
        result.schema_data.setdefault(sid, (encoding, c.blob()))
    elif op == CHANNEL:
        cid, sid = c.u16(), c.u16()
        topic, encoding = c.string(), c.string()
        result.channels.setdefault(cid, ChannelInfo(topic, encoding, sid))
    elif op == MESSAGE:
        if len(body) < 22:
            raise LogError(f"{where}: message record too short (corrupt)")
        cid, _seq, log_time, _pub = struct.unpack_from("<HIQQ", body, 0)
        m = result.messages.setdefault(cid, ChannelMessages())
        m.times.append(log_time)
        m.chunk.append(-1)
        m.start.append(len(result.loose))
        m.end.append(0)
        result.loose.append(bytes(body[22:]))
        result.last_log_time = max(log_time, result.last_log_time or 0)
    elif op == CHUNK:
        _start, _end, size, crc = struct.unpack_from("<QQQI", body, 0)
        c.pos = 28
        compression = c.string()
        length = c.u64()
        span = (body_offset + c.pos, length, compression, size)
        records = _decompress(compression, bytes(c.take(length)), size, where + " (chunk)")
        if len(records) != size:
            raise LogError(f"{where}: chunk holds {len(records)} bytes, its header says {size} (corrupt)")
        if crc and zlib.crc32(records) != crc:
            raise LogError(f"{where}: chunk CRC mismatch (the file is corrupt)")
        result.chunk_spans.append(span)
        _chunk_records(result, bytes(records), where, len(result.chunk_spans) - 1)
        result.chunks += 1
    elif op == ATTACHMENT:
        c.u64(), c.u64()
        name = c.string()
        c.string()  # media type
        result.attachments[name] = c.blob(8)
    elif op == METADATA:
        name = c.string()
        result.metadata.setdefault(name, {}).update(c.string_map())
    elif op == DATA_END:
        result.summary = True


def _chunk_records(result: ScanResult, records: bytes, where: str, chunk_id: int) -> None:
    """The records inside a chunk: messages (the hot loop), schemas and channels."""
    pos, end = 0, len(records)
    messages = result.messages
    unpack, header = _MESSAGE.unpack_from, _RECORD.unpack_from
    last = -1 if result.last_log_time is None else result.last_log_time
    current, m = -1, None
    while pos < end:
        if pos + 9 > end:
            raise LogError(f"{where}: chunk ends inside a record header (corrupt)")
        op, length = header(records, pos)
        stop = pos + 9 + length
        if stop > end:
            raise LogError(f"{where}: a record in the chunk runs past its end (corrupt)")
        if op == MESSAGE:
            if length < 22:
                raise LogError(f"{where}: a message record in the chunk is too short (corrupt)")
            _op, _len, cid, _seq, log_time, _pub = unpack(records, pos)
            if cid != current:
                m = messages.get(cid) or messages.setdefault(cid, ChannelMessages())
                times, chunk, starts, ends = m.times, m.chunk, m.start, m.end
                current = cid
            times.append(log_time)
            chunk.append(chunk_id)
            starts.append(pos + 31)
            ends.append(stop)
            if log_time > last:
                last = log_time
        elif op in (SCHEMA, CHANNEL):
            _record(result, op, memoryview(records)[pos + 9:stop], where)
        pos = stop
    if last >= 0:
        result.last_log_time = last
