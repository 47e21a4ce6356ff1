"""Where an MCAP file's records are, read with the `mcap` library, and what survives damage.

  log = LogIndex.open("run.mcap")        # schemas, channels, metadata, attachments, chunks
  for chunk in log.chunks:
      records = log.chunk_records(chunk)   # decompressed and CRC-checked, or ChunkLost
      found = log.messages(chunk, records, {channel_id, ...})   # {channel: (log times ns, payloads)}

A finished file is read through its summary (the library's `SeekingReader`); one without a
usable summary is walked up to the first record that does not fit (`truncated`,
`discarded_bytes`); a chunk that cannot be read becomes a `LostChunk` (docs/ARCHITECTURE.md, "Logs")."""

from __future__ import annotations

import contextlib
import io
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    DataEnd,
    Footer,
    Header,
    Message,
    MessageIndex,
    Metadata,
    Schema,
)
from mcap.stream_reader import StreamReader, breakup_chunk, get_chunk_data_stream

MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEAD = 9        # opcode u8, length u64
_MESSAGE_HEAD = 31      # record head + channel u16, sequence u32, log time u64, publish time u64
_INDEX_HEAD = _RECORD_HEAD + 6  # + channel u16, entries length u32


class LogError(ValueError):
    """A log file is missing, unreadable, or lacks what was asked of it."""


@dataclass
class ChunkRef:
    """One chunk: record offset and bytes, log-time range (ns), message index offset per channel id."""

    number: int
    offset: int
    start_ns: int
    end_ns: int
    index_offsets: dict[int, int] = field(default_factory=dict)


@dataclass(frozen=True)
class LostChunk:
    """A chunk that could not be read. number: 0-based; start, end: log times, s; messages: count by
    its indexes (None if damaged too); reason."""

    number: int
    start: float
    end: float
    messages: int | None
    reason: str

    @property
    def note(self) -> str:
        count = "an unknown number of messages" if self.messages is None else f"{self.messages} messages"
        return f"chunk {self.number} lost (t = {self.start:.3f}–{self.end:.3f} s, {count}): {self.reason}"


class ChunkLost(Exception):
    """Raised by LogIndex.chunk_records for a chunk that cannot be read (args[0]: the reason)."""


@dataclass
class LogIndex(contextlib.AbstractContextManager):
    """What an MCAP file holds, and where. loose: messages outside any chunk, (channel,
    log time ns, payload), in file order."""

    path: Path
    library: str = ""
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)
    chunks: list[ChunkRef] = field(default_factory=list)
    loose: list[tuple[int, int, bytes]] = field(default_factory=list)
    truncated: bool = False
    discarded_bytes: int = 0
    stop_reason: str = ""
    last_log_time: int | None = None
    _file: BinaryIO | None = None

    # -- opening
    @classmethod
    def open(cls, path: str | Path) -> LogIndex:
        """Index the file at path (see the module docstring); LogError if it is not an MCAP file."""
        path = Path(path)
        if not path.is_file():
            raise LogError(f"log file {str(path)!r} does not exist" if not path.exists()
                           else f"log path {str(path)!r} is not a file")
        try:
            f = open(path, "rb")
        except OSError as exc:
            raise LogError(f"cannot read log file {str(path)!r}: {exc.strerror or exc}") from None
        head = f.read(len(MAGIC))
        if head != MAGIC:
            f.close()
            if not head:
                raise LogError(f"{path}: the file is empty (0 bytes), not an MCAP log")
            if MAGIC.startswith(head):
                raise LogError(f"{path}: truncated before its first record ({len(head)} bytes)")
            raise LogError(f"{path}: not an MCAP file (starts with {head!r}, expected {MAGIC!r})")
        first = f.read(1)
        if first and first[0] != Opcode.HEADER:
            f.close()
            raise LogError(f"{path}: corrupt at byte {len(MAGIC)}: record opcode {first[0]:#04x} where the "
                           f"Header ({Opcode.HEADER:#04x}) must be")
        index = cls(path, _file=f)
        if not index._from_summary():
            index._walk()
        return index

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _from_summary(self) -> bool:
        """Read everything through the summary; False when it does not read or has no chunk index."""
        f = self._file
        f.seek(0)
        reader = SeekingReader(f)
        try:
            summary = reader.get_summary()
            if summary is None or not summary.chunk_indexes:
                return False
            self.library = reader.get_header().library
            for meta in reader.iter_metadata():
                self.metadata.setdefault(meta.name, {}).update(meta.metadata)
            self.attachments = {att.name: att.data for att in reader.iter_attachments()}
        except (McapError, struct.error, ValueError, UnicodeDecodeError, OSError):
            return False
        self.schemas, self.channels = dict(summary.schemas), dict(summary.channels)
        ordered = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
        self.chunks = [ChunkRef(k, c.chunk_start_offset, c.message_start_time, c.message_end_time,
                                dict(c.message_index_offsets)) for k, c in enumerate(ordered)]
        if summary.statistics is not None and summary.statistics.message_count:
            self.last_log_time = summary.statistics.message_end_time
        return True

    def _walk(self) -> None:
        """Every record from the start, up to the first one that does not fit in the file."""
        f = self._file
        size = f.seek(0, io.SEEK_END)
        f.seek(0)
        done = len(MAGIC)  # where the last complete record ended
        group_end = -1  # where a chunk's message indexes may start: right after it or another of them
        footer = False
        try:
            for record in StreamReader(f, emit_chunks=True).records:
                start, done = done, f.tell()
                if isinstance(record, Header):
                    self.library = record.library
                elif isinstance(record, Schema):
                    self.schemas.setdefault(record.id, record)
                elif isinstance(record, Channel):
                    self.channels.setdefault(record.id, record)
                elif isinstance(record, Chunk):
                    self.chunks.append(ChunkRef(len(self.chunks), start, record.message_start_time,
                                                record.message_end_time))
                    group_end = done
                elif isinstance(record, MessageIndex):
                    if self.chunks and start == group_end:  # not after a record the library skipped
                        self.chunks[-1].index_offsets[record.channel_id] = start
                        group_end = done
                elif isinstance(record, Message):
                    self.loose.append((record.channel_id, record.log_time, record.data))
                elif isinstance(record, Metadata):
                    self.metadata.setdefault(record.name, {}).update(record.metadata)
                elif isinstance(record, Attachment):
                    self.attachments[record.name] = record.data
                elif isinstance(record, (DataEnd, Footer)):  # DataEnd: a summary without chunk indexes follows
                    footer = True
                    break
        except (McapError, struct.error, ValueError, UnicodeDecodeError, MemoryError) as exc:
            self.stop_reason = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
            if done >= size or not any(self._read_at(done, min(size - done, 1 << 20))):
                self.stop_reason = ""  # cut short (or a zero-filled tail): a plain truncation
        self.last_log_time = max([c.end_ns for c in self.chunks] + [t for _, t, _ in self.loose], default=None)
        if not footer:
            self.truncated = True
            self.discarded_bytes = size - done
            if self.chunks and group_end == done:  # cut within (or right after) its message indexes:
                self.chunks[-1].index_offsets = {}  # they may be incomplete; the chunk is split instead

    def _read_at(self, offset: int, n: int) -> bytes:
        self._file.seek(offset)
        return self._file.read(n)

    # -- reading chunks
    def chunk_records(self, chunk: ChunkRef, *, check: bool = True) -> bytes:
        """The chunk's records, decompressed and (check) CRC-checked; ChunkLost when that fails."""
        head = self._read_at(chunk.offset, _RECORD_HEAD)
        if len(head) < _RECORD_HEAD or head[0] != Opcode.CHUNK:
            raise ChunkLost(f"no chunk record at byte {chunk.offset} (found opcode "
                            f"{head[0] if head else None!r})")
        try:
            record = Chunk.read(ReadDataStream(self._file))
            stream, n = get_chunk_data_stream(record, validate_crc=check)
            records = stream.read(n) if n else b""
        except Exception as exc:  # the codecs and the CRC check raise their own error types
            raise ChunkLost(f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__) from None
        if len(records) != record.uncompressed_size:
            raise ChunkLost(f"decompressed to {len(records)} bytes, its header says {record.uncompressed_size}")
        self._chunk = record  # for breakup_chunk, should the indexes not serve
        return records

    def message_counts(self, chunk: ChunkRef) -> int | None:
        """Messages in the chunk by its message indexes (None when they are missing or damaged)."""
        entries = [self._index_entries(chunk, channel) for channel in chunk.index_offsets]
        return None if not entries or any(e is None for e in entries) else sum(map(len, entries))

    def _index_entries(self, chunk: ChunkRef, channel: int) -> np.ndarray | None:
        """(k, 2) uint64 [log time, offset] of the channel's messages in the chunk; None when missing."""
        offset = chunk.index_offsets.get(channel)
        if offset is None:
            return np.empty((0, 2), np.uint64)
        head = self._read_at(offset, _INDEX_HEAD)
        if len(head) < _INDEX_HEAD or head[0] != Opcode.MESSAGE_INDEX or \
                struct.unpack_from("<H", head, 9)[0] != channel:
            return None
        length = struct.unpack_from("<I", head, 11)[0]
        raw = self._file.read(length)
        if len(raw) != length or length % 16:
            return None
        return np.frombuffer(raw, "<u8").reshape(-1, 2)

    def messages(self, chunk: ChunkRef, records: bytes, channels: set[int], *,
                 payloads: bool = True) -> dict[int, tuple[np.ndarray, list[bytes] | None]]:
        """channel -> (log times (k,) int64 ns, payloads) in the chunk's record order (payloads=False: None)."""
        out: dict[int, tuple[np.ndarray, list[bytes] | None]] = {}
        data = np.frombuffer(records, np.uint8)
        for channel in channels:
            entries = self._index_entries(chunk, channel) if chunk.index_offsets else None
            spans = None if entries is None else _spans(data, entries, channel)
            if spans is None:
                return self._split(channels)
            starts, ends, times = spans
            order = np.argsort(starts, kind="stable")
            cut = [records[s:e] for s, e in zip(starts[order].tolist(), ends[order].tolist())] if payloads else None
            out[channel] = (times[order], cut)
        return out

    def _split(self, channels: set[int]) -> dict[int, tuple[np.ndarray, list[bytes] | None]]:
        """The library's split of the last chunk read into its records (no usable indexes)."""
        found: dict[int, tuple[list[int], list[bytes]]] = {c: ([], []) for c in channels}
        for record in breakup_chunk(self._chunk):
            if isinstance(record, Message) and record.channel_id in found:
                times, payloads = found[record.channel_id]
                times.append(record.log_time)
                payloads.append(record.data)
        return {c: (np.array(t, np.int64), p) for c, (t, p) in found.items()}


def _spans(data: np.ndarray, entries: np.ndarray, channel: int) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Payload starts, ends and log times of the indexed messages; None when an index entry does
    not point at a message record of that channel inside the chunk."""
    times = entries[:, 0].astype(np.int64)
    offsets = entries[:, 1].astype(np.int64)
    if not len(offsets):
        return offsets, offsets, times
    if offsets.max() + _MESSAGE_HEAD > len(data) or offsets.min() < 0:
        return None
    head = data[offsets[:, None] + np.arange(_MESSAGE_HEAD)]
    lengths = head[:, 1:9].copy().view("<u8").ravel().astype(np.int64)
    ends = offsets + _RECORD_HEAD + lengths
    ok = ((head[:, 0] == Opcode.MESSAGE) & (lengths >= 22) & (ends <= len(data))
          & (head[:, 9:11].copy().view("<u2").ravel() == channel)
          & (head[:, 15:23].copy().view("<u8").ravel().astype(np.int64) == times))
    if not ok.all():
        return None
    return offsets + _MESSAGE_HEAD, ends, times
