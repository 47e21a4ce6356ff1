"""An MCAP file written a chunk at a time, each chunk's messages encoded in one batch.

  writer = McapChunkWriter("run.mcap")
  writer.add_schema(1, "srarm.Volts", "jsonschema", b"{...}")
  writer.add_channel(1, "/srarm/command", 1, "json")
  writer.write_batch({"log_times": t, "sequence": k, "blocks": [(1, b'{"volts":%-24.17g}', u)]})
  writer.write_batch(assemble_batch(layout, buffers, n, loose))   # what a RunLogger chunk becomes
  writer.finish()                # data end, summary, summary offsets, footer

Why our own chunk encoder, and the crash guarantees: docs/ARCHITECTURE.md, "Logs".
`child_main` is the writer process of srarm_twin.logs.logsink; `write_frame` / `read_frame` carry
its operations. Imports nothing from the project, so the child loads it from its file alone.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import pickle
import re
import signal
import struct
import sys
import zlib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import orjson
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

MAGIC = b"\x89MCAP0\r\n"

# A message record's fixed part: opcode, record length, channel id, sequence, log and publish time.
_MESSAGE_HEAD = np.dtype([("op", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
                          ("log_time", "<u8"), ("publish_time", "<u8")])
assert _MESSAGE_HEAD.itemsize == 31


class LogWriteError(OSError):
    """The log could not be written (disk full, the writer process died, a bad value)."""


# --------------------------------------------------------------------------- batch encoding
FLOAT = b"%-24.17g"  #: a float64 field of a template: 24 characters hold any shortest round-trip repr
_FIELD = re.compile(rb"%%|%-(\d+)(?:\.\d+)?([dg])")


@functools.lru_cache(maxsize=256)
def _parse_template(template: bytes) -> tuple[tuple[bytes, ...], tuple[tuple[int, bool], ...]]:
    """Literal segments (m + 1, with %% unescaped) and the m fields between them as
    (width, is_integer): %-Nd fields are integers, %-N.Mg fields floats."""
    literals, fields, pos, current = [], [], 0, b""
    for match in _FIELD.finditer(template):
        current += template[pos:match.start()]
        pos = match.end()
        if match.group(0) == b"%%":
            current += b"%"
            continue
        literals.append(current)
        fields.append((int(match.group(1)), match.group(2) == b"d"))
        current = b""
    literals.append(current + template[pos:])
    return tuple(literals), tuple(fields)


def _texts(values: np.ndarray, integer: Sequence[bool]) -> list[bytes]:
    """The n * m numbers of values (n, m), row by row, each as its shortest round-trip JSON text
    (orjson; NaN and ±inf become null), or, in the columns marked integer, as an integer
    (truncated, as %d does). One orjson call per kind of column, not one per column."""
    n, m = values.shape
    texts: list[bytes] = []
    for kind in (False, True):
        columns = [j for j in range(m) if integer[j] == kind]
        if not columns:
            continue
        picked = values[:, columns] if len(columns) < m else values  # a list index copies: only when needed
        part = picked.astype(np.int64) if kind else np.asarray(picked, dtype=np.float64)
        got = orjson.dumps(part.ravel(), option=orjson.OPT_SERIALIZE_NUMPY)[1:-1].split(b",")
        if len(columns) == m:
            return got
        texts = texts or [b""] * (n * m)
        for i, j in enumerate(columns):  # C-speed slice assignments, column by column
            texts[j::m] = got[i::len(columns)]
    return texts


def _payload_size(template: bytes) -> int:
    """L, the length of each payload of the template while its numbers fit their fields (bytes)."""
    literals, fields = _parse_template(template)
    return sum(map(len, literals)) + sum(width for width, _ in fields)


def format_block(template: bytes, values: np.ndarray) -> tuple[bytes, int] | list[bytes]:
    """The n payloads of one channel: the template filled with each row of values (n, m).

    Returns (data, L) when every payload has the same length L (data is the n payloads back
    to back), else the list of payloads (a number outgrew its blank-padded field). Floats are
    their shortest round-trip text, %-Nd fields truncated as %d does, non-finite numbers null.
    """
    n, m = values.shape
    literals, fields = _parse_template(template)
    if len(fields) != m:
        raise ValueError(f"template has {len(fields)} fields, values have {m} columns")
    text_template = literals[0].replace(b"%", b"%%")
    for (width, _), literal in zip(fields, literals[1:]):
        text_template += b"%%-%ds" % width + literal.replace(b"%", b"%%")
    if m == 0:
        return text_template.replace(b"%%", b"%") * n, len(literals[0])
    args = _texts(values, [integer for _, integer in fields])
    data = (text_template * n) % tuple(args)
    size = _payload_size(template)
    if len(data) == n * size:
        return data, size
    return [text_template % tuple(args[k * m:(k + 1) * m]) for k in range(n)]


def _table(values: Any, n: int) -> np.ndarray:
    """values as an (n, m) float array (m = 0 for a template without placeholders)."""
    arr = np.asarray(values, dtype=float)
    return arr.reshape(n, -1) if arr.size else np.zeros((n, 0))


def encode_chunk(batch: Mapping[str, Any]) -> tuple[bytes, dict[int, tuple[np.ndarray, np.ndarray]], int, int]:
    """The uncompressed records of one chunk and where each channel's messages sit in it.

    batch: {"log_times": (n,) int64 ns, "sequence": (n,) ticks,
            "blocks": [(channel_id, template bytes, values (n, m) float64), ...] one message per
                      tick each, laid out tick by tick in block order (template None: values
                      is the list of the n payloads themselves),
            "first": [(channel_id, log_time, payload), ...] messages before the ticks,
            "last":  [(channel_id, log_time, payload), ...] messages after them}
    Returns (records, {channel: (log_times, offsets)}, start_time, end_time).
    """
    times = np.asarray(batch.get("log_times", ()), dtype=np.int64)
    seq = np.asarray(batch.get("sequence", np.zeros(len(times))), dtype=np.int64) & 0xFFFFFFFF
    blocks = batch.get("blocks", ())
    index: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}
    parts: list[bytes] = []
    offset = 0

    def add(channel: int, sequence: int, log_time: int, payload: bytes) -> None:
        nonlocal offset
        rec = struct.pack("<BQHIQQ", Opcode.MESSAGE, 22 + len(payload), channel, sequence & 0xFFFFFFFF,
                          log_time, log_time) + payload
        index.setdefault(channel, []).append((np.array([log_time]), np.array([offset])))
        parts.append(rec)
        offset += len(rec)

    for channel, log_time, payload in batch.get("first", ()):
        add(channel, 0, log_time, payload)
    n = len(times)
    body = _fixed_body(blocks, n, seq, times) if n and blocks else None
    if body is not None:  # every payload of a channel the same length: one (n, row) array
        array, starts = body
        rows = np.arange(n, dtype=np.int64)
        for (channel, _, _), start in zip(blocks, starts):
            index.setdefault(channel, []).append((times, offset + start + rows * array.shape[1]))
        parts.append(array.data)  # joined below: one copy, not two
        offset += array.size
    elif n and blocks:  # some payloads differ in length (or were given): message by message
        formatted = [list(vals) if tpl is None else format_block(tpl, _table(vals, n)) for _, tpl, vals in blocks]
        payloads = [f if isinstance(f, list) else [f[0][k * f[1]:(k + 1) * f[1]] for k in range(n)]
                    for f in formatted]
        for k in range(n):
            for (channel, _, _), msgs in zip(blocks, payloads):
                add(channel, int(seq[k]), int(times[k]), msgs[k])
    for channel, log_time, payload in batch.get("last", ()):
        add(channel, 0, log_time, payload)
    merged = {}
    for channel, pieces in index.items():
        t = np.concatenate([p[0] for p in pieces]).astype(np.uint64)
        o = np.concatenate([p[1] for p in pieces]).astype(np.uint64)
        order = np.lexsort((o, t))
        merged[channel] = (t[order], o[order])
    if not merged:
        return b"".join(parts), merged, 0, 0
    start, end = min(int(t[0]) for t, _ in merged.values()), max(int(t[-1]) for t, _ in merged.values())
    return b"".join(parts), merged, start, end


def _fixed_body(blocks: Sequence[tuple[int, bytes | None, Any]], n: int, seq: np.ndarray,
                times: np.ndarray) -> tuple[np.ndarray, list[int]] | None:
    """The chunk's n ticks of message records as one (n, row) uint8 array (each tick's messages
    in block order) and each block's offset in a row; None for a block of ready payloads
    (template None) or when a number outgrows its field."""
    if any(tpl is None for _, tpl, _ in blocks):
        return None
    sizes = [_payload_size(tpl) for _, tpl, _ in blocks]
    starts = np.concatenate([[0], np.cumsum([31 + size for size in sizes])]).tolist()
    body = np.empty((n, starts[-1]), np.uint8)
    head = np.empty(n, _MESSAGE_HEAD)
    head["op"] = Opcode.MESSAGE
    head["sequence"] = seq
    head["log_time"] = head["publish_time"] = times
    for (channel, tpl, vals), size, start in zip(blocks, sizes, starts):
        head["length"] = 22 + size
        head["channel"] = channel
        body[:, start:start + 31] = head.view(np.uint8).reshape(n, 31)
        data = format_block(tpl, _table(vals, n))
        if not isinstance(data, tuple):
            return None
        body[:, start + 31:start + 31 + size] = np.frombuffer(data[0], np.uint8).reshape(n, size)
    return body, starts[:-1]


# --------------------------------------------------------------------------- a logger's chunk
def _stamp_json(t_ns: int) -> bytes:
    """A Foxglove time {"sec", "nsec"} as json.dumps writes it."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return b'{"sec": %d, "nsec": %d}' % (sec, nsec)


def _payload(value: bytes | Mapping[str, Any]) -> bytes:
    return value if isinstance(value, (bytes, bytearray)) else json.dumps(value, default=str).encode()


def assemble_batch(layout: Mapping[str, Any], buffers: Mapping[str, Any] | None, n: int,
                   loose: Sequence[tuple[int, int, bytes | Mapping[str, Any]]] = ()) -> dict[str, Any]:
    """The encode_chunk batch of n logged ticks: the work a RunLogger keeps off its loop thread.

    layout (built once by the logger, picklable):
      {"period_ns": int,
       "blocks": [(channel, template, (buffer names...)), ...]   one channel each: the named
                 buffers' first n rows, flattened and side by side, fill the template's fields;
                 template None: the one named buffer is a list of dicts, JSON-encoded one by one,
       "transforms": [(channel, template, buffer, offset, volts_per_rad), ...]  a FrameTransform
                 per tick about +y by q = (buffer - offset) / volts_per_rad (both None: q = buffer),
       "scene": (channel, [literal pieces]) or None   sent at the chunk's first tick; its time
                 stamps go between the pieces}
    buffers: name -> array (capacity, ...) ("tick": int64 ticks), or None when n == 0.
    loose: (channel, log_time, payload) messages after the ticks; a payload that is not bytes
    (a dict) is JSON-encoded here.
    """
    batch: dict[str, Any] = {"blocks": [], "first": [], "last": [(c, t, _payload(p)) for c, t, p in loose]}
    if not n:
        return batch
    ticks = np.asarray(buffers["tick"][:n], dtype=np.int64)
    times = ticks * int(layout["period_ns"])
    batch["log_times"], batch["sequence"] = times, ticks
    blocks = batch["blocks"]
    for channel, template, names in layout["blocks"]:
        if template is None:
            blocks.append((channel, None, [_payload(d) for d in buffers[names[0]][:n]]))
        else:
            blocks.append((channel, template, np.column_stack([np.asarray(buffers[k][:n]).reshape(n, -1)
                                                               for k in names])))
    if layout.get("transforms"):
        sec, nsec = np.divmod(times, 1_000_000_000)
        for channel, template, name, offset, scale in layout["transforms"]:
            q = np.asarray(buffers[name][:n])
            if scale is not None:
                q = (q - offset) / scale
            blocks.append((channel, template, np.column_stack([sec, nsec, np.sin(q / 2), np.cos(q / 2)])))
    if layout.get("scene"):
        channel, pieces = layout["scene"]
        t0 = int(times[0])
        batch["first"].append((channel, t0, _stamp_json(t0).join(pieces)))
    return batch


# --------------------------------------------------------------------------- the file
def _compressor() -> Any:
    """zstd's "fast" strategy with a 512-entry hash table (fits in L1) and 7-byte matches: a
    chunk's ticks repeat row after row, and a table that small finds those repeats with few
    cache misses. On twin chunks it is faster than level 1 and smaller too (`python -m
    benchmarks.logs --zstd` measures it against levels -1, 1 and 3); on a batch run's wide rows
    (B = 64) still faster, but about a tenth larger. Any zstd decoder reads it (window 256 KiB)."""
    return zstandard.ZstdCompressor(compression_params=zstandard.ZstdCompressionParameters(
        window_log=18, hash_log=9, chain_log=9, search_log=1, min_match=7, target_length=0,
        strategy=zstandard.STRATEGY_FAST)).compress


class McapChunkWriter:
    """Writes one MCAP file: header, schemas, channels, metadata, attachments, chunks, summary.

    Schema and channel ids are chosen by the caller (so a caller in another process knows them).
    Chunks are zstd, with `_compressor`'s parameters.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._compress = _compressor()
        self._file: BinaryIO = open(self.path, "wb")
        self._crc = self._offset = 0
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._counts: dict[int, int] = {}  # messages per channel id
        self._chunk_indexes: list[ChunkIndex] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._finished = False
        self._write(MAGIC)
        self._record(Header(profile="", library="srarm-twin"))

    # -- handing the file to another process
    _STATE = ("path", "_crc", "_offset", "_schemas", "_channels", "_chunk_indexes",
              "_attachment_indexes", "_metadata_indexes", "_counts", "_finished")

    def export_state(self) -> dict[str, Any]:
        """Everything needed to go on writing this file elsewhere (picklable); closes it here."""
        self._file.flush()
        state = {name: getattr(self, name) for name in self._STATE}
        self._file.close()
        return state

    @classmethod
    def resume(cls, state: Mapping[str, Any]) -> McapChunkWriter:
        """Go on writing a file another McapChunkWriter exported with `export_state`."""
        self = cls.__new__(cls)
        for name in cls._STATE:
            setattr(self, name, state[name])
        self._compress = _compressor()
        self._file = open(self.path, "r+b")
        self._file.seek(self._offset)
        self._file.truncate()
        return self

    # -- low level
    def _write(self, data: bytes) -> None:
        self._file.write(data)
        self._crc = zlib.crc32(data, self._crc)
        self._offset += len(data)

    def _record(self, record: Any) -> int:
        builder = RecordBuilder()
        record.write(builder)
        start = self._offset
        self._write(builder.end())
        return start

    # -- what the caller registers
    def add_schema(self, schema_id: int, name: str, encoding: str, data: bytes) -> None:
        self._schemas[schema_id] = schema = Schema(id=schema_id, name=name, encoding=encoding, data=data)
        self._record(schema)

    def add_channel(self, channel_id: int, topic: str, schema_id: int, message_encoding: str = "json",
                    metadata: Mapping[str, str] | None = None) -> None:
        self._channels[channel_id] = channel = Channel(id=channel_id, topic=topic, message_encoding=message_encoding,
                                                       schema_id=schema_id, metadata=dict(metadata or {}))
        self._counts.setdefault(channel_id, 0)
        self._record(channel)

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        start = self._record(Metadata(name=name, metadata={str(k): str(v) for k, v in data.items()}))
        self._metadata_indexes.append(MetadataIndex(offset=start, length=self._offset - start, name=name))

    def add_attachment(self, name: str, media_type: str, data: bytes) -> None:
        start = self._record(Attachment(create_time=0, log_time=0, name=name, media_type=media_type, data=data))
        self._attachment_indexes.append(AttachmentIndex(offset=start, length=self._offset - start, log_time=0,
                                                        create_time=0, data_size=len(data), name=name,
                                                        media_type=media_type))

    def write_batch(self, batch: Mapping[str, Any]) -> None:
        """Encode one batch (see `encode_chunk`) as a chunk and its message indexes, and flush."""
        records, index, start, end = encode_chunk(batch)
        if not records:
            return
        for channel, (t, _) in index.items():
            if channel not in self._channels:
                raise LogWriteError(f"message on channel {channel}, which was never registered")
            self._counts[channel] += len(t)
        compressed = self._compress(records)
        # times, size, CRC, the codec "zstd" (length-prefixed), the data's length: 44 bytes before the data
        chunk = struct.pack("<BQQQQII4sQ", Opcode.CHUNK, 44 + len(compressed), start, end, len(records),
                            zlib.crc32(records), 4, b"zstd", len(compressed))
        chunk_start = self._offset
        pieces = [chunk, compressed]
        chunk_end = at = chunk_start + len(chunk) + len(compressed)
        index_offsets = {}
        for channel in sorted(index):
            raw = np.column_stack(index[channel]).astype("<u8").tobytes()  # (k, 2) log time, offset
            rec = struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 6 + len(raw), channel, len(raw)) + raw
            index_offsets[channel] = at
            at += len(rec)
            pieces.append(rec)
        self._write(b"".join(pieces))  # one write: the chunk and its indexes land together
        self._file.flush()
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=start, message_end_time=end, chunk_start_offset=chunk_start,
            chunk_length=chunk_end - chunk_start, message_index_offsets=index_offsets,
            message_index_length=at - chunk_end,
            compression="zstd", compressed_size=len(compressed), uncompressed_size=len(records)))

    def finish(self) -> None:
        """Data end, the summary (schemas, channels, statistics, indexes), its offsets, the footer."""
        if self._finished:
            return
        self._finished = True
        self._record(DataEnd(data_section_crc=self._crc))
        summary_start = self._offset
        builder = RecordBuilder()
        offsets: list[SummaryOffset] = []

        def group(opcode: int, records: Sequence[Any]) -> None:
            if not records:
                return
            begin = builder.count
            for rec in records:
                rec.write(builder)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + begin,
                                         group_length=builder.count - begin))

        group(Opcode.SCHEMA, list(self._schemas.values()))
        group(Opcode.CHANNEL, list(self._channels.values()))
        group(Opcode.STATISTICS, [Statistics(
            message_count=sum(self._counts.values()), schema_count=len(self._schemas),
            channel_count=len(self._channels), attachment_count=len(self._attachment_indexes),
            metadata_count=len(self._metadata_indexes), chunk_count=len(self._chunk_indexes),
            message_start_time=min((c.message_start_time for c in self._chunk_indexes), default=0),
            message_end_time=max((c.message_end_time for c in self._chunk_indexes), default=0),
            channel_message_counts=dict(self._counts))])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, self._attachment_indexes)
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        offset_start = summary_start + builder.count
        for off in offsets:
            off.write(builder)
        summary = builder.end()  # (the builder starts afresh: the footer next)
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, offset_start), zlib.crc32(summary))
        Footer(summary_start=summary_start, summary_offset_start=offset_start, summary_crc=crc).write(builder)
        self._file.write(summary + builder.end() + MAGIC)
        self._file.flush()

    def close(self) -> None:
        self._file.close()  # a no-op once closed


# --------------------------------------------------------------------------- the writer process
def _dispatch(writer: McapChunkWriter, op: str, args: Sequence[Any]) -> None:
    ops = {"schema": writer.add_schema, "channel": writer.add_channel, "metadata": writer.add_metadata,
           "attachment": writer.add_attachment, "batch": writer.write_batch, "finish": writer.finish,
           "chunk": lambda *chunk: writer.write_batch(assemble_batch(*chunk))}
    if op not in ops:
        raise ValueError(f"unknown log writer operation {op!r}")
    ops[op](*args)


def leave_realtime() -> None:
    """Drop a hardware run's tuning handed down to this process: SCHED_FIFO (to SCHED_OTHER), a CPU
    pin (to all CPUs); add nice +5 once per process. Each step is skipped where the OS refuses it."""
    with contextlib.suppress(AttributeError, OSError):
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    with contextlib.suppress(AttributeError, OSError, ValueError):
        os.sched_setaffinity(0, range(os.cpu_count() or 1))
    if os.environ.get("_SRARM_LOGWRITER_NICED") != "1":
        os.environ["_SRARM_LOGWRITER_NICED"] = "1"
        with contextlib.suppress(AttributeError, OSError):
            os.nice(5)


def write_frame(stream: BinaryIO, item: Any) -> None:
    """One operation to the writer process: pickle protocol 5 with numpy buffers out of band
    (written straight from the arrays, no copy into the pickle). Frame: <QI> pickle size and
    buffer count, <Q> per buffer size, the pickle, the buffers."""
    buffers: list[pickle.PickleBuffer] = []
    data = pickle.dumps(item, protocol=5, buffer_callback=buffers.append)
    raws = [b.raw() for b in buffers]
    stream.write(struct.pack("<QI", len(data), len(raws)) + b"".join(struct.pack("<Q", r.nbytes) for r in raws))
    stream.writelines([data, *raws])
    stream.flush()


def _read_exact(stream: BinaryIO, size: int) -> bytearray | None:
    buf = bytearray(size)
    view, got = memoryview(buf), 0
    while got < size:
        k = stream.readinto(view[got:])
        if not k:
            return None
        got += k
    return buf


def read_frame(stream: BinaryIO) -> Any:
    """The operation write_frame wrote; None at end of file (or a frame cut short)."""
    head = _read_exact(stream, 12)
    if head is None:
        return None
    size, count = struct.unpack("<QI", head)
    sizes = _read_exact(stream, 8 * count)
    data = None if sizes is None else _read_exact(stream, size)
    if data is None:
        return None
    buffers = [_read_exact(stream, length) for (length,) in struct.iter_unpack("<Q", sizes)]
    return None if None in buffers else pickle.loads(data, buffers=buffers)


def _warm_up() -> None:
    """Before the run: a chunk the size of a twin run's encoded and compressed (each path's first
    call is slow, and its numbers' small objects claim Python's arenas), and 8 MiB of heap touched
    and freed, which malloc keeps (logsink._child_environment): the run's first chunk then costs
    what the others do. Takes about two chunks' time, before the child says it is ready."""
    n, m = 1000, 24
    template = b'{"sec":%-10d,"x":[' + b",".join([FLOAT] * m) + b"]}"
    values = np.column_stack([np.arange(n), np.sin(np.arange(n * m)).reshape(n, m)])
    records = encode_chunk({"log_times": np.arange(n) * 1_000_000, "sequence": np.arange(n),
                            "blocks": [(1, template, values)], "first": [(2, 0, b"{}")]})[0]
    zlib.crc32(_compressor()(records))
    np.ones(1 << 20).sum()


def child_main() -> None:
    """The writer process: says "R" on stdout, then runs the operations of `write_frame` from
    stdin ("adopt" the open file first) until "finish", or until EOF (the run's process is gone:
    the file is finished here). It says "W" after each chunk ("batch" or "chunk") is in the file."""
    leave_realtime()
    # the run's process decides when the log ends, not a terminal's signals to the group
    for name in ("SIGINT", "SIGQUIT", "SIGHUP", "SIGTERM"):
        if hasattr(signal, name):
            signal.signal(getattr(signal, name), signal.SIG_IGN)
    stdin, stdout = sys.stdin.buffer, sys.stdout.buffer
    writer: McapChunkWriter | None = None
    finished = False
    acks = True

    def say(what: bytes) -> None:
        nonlocal acks
        if acks:
            try:
                stdout.write(what)
                stdout.flush()
            except OSError:  # the run's process is gone: go on writing the file
                acks = False

    _warm_up()
    say(b"R")  # imports done: ready to take the file over
    try:
        while True:
            item = read_frame(stdin)
            if item is None:
                break
            op, args = item
            if op == "adopt":
                writer = McapChunkWriter.resume(args[0])
                continue
            if writer is None:
                raise LogWriteError(f"log writer got {op!r} before the file was handed over")
            _dispatch(writer, op, args)
            if op in ("batch", "chunk"):
                say(b"W")
            if op == "finish":
                finished = True
                break
        if writer is not None and not finished:  # the run's process went away: close the file properly
            writer.add_metadata("srarm.writer", {
                "note": "the run's process ended without closing the log; the writer process wrote the "
                        "summary itself, so the ticks that process had not yet handed over are missing"})
            writer.finish()
    except BaseException as exc:
        print(f"{type(exc).__name__}: {exc}", file=sys.stderr)
        if writer is not None:
            with contextlib.suppress(BaseException):
                writer.finish()
        os._exit(1)
    finally:
        if writer is not None:
            writer.close()
