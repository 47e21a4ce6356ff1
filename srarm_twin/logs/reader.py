"""Load a run's MCAP log into numpy arrays by topic — complete, or cut short by a crash.

  run = load_run("runs/demo/run.mcap")
  t, y = run.time("/srarm/measurement"), run["/srarm/measurement"]["volts"]
  theta = run["/srarm/controller"]["weights"]        # (n, N)
  run["/srarm/transform"]["rotation.y"]               # nested fields by dotted path
  run.metadata["srarm"]["params"]                     # the parameter set, TOML text
  run.recovery                                        # None, or what a truncated file lost

  for part in read_parts("run.mcap", ["/srarm/measurement"]):   # one Run per chunk: memory
      part["/srarm/measurement"]["volts"]                         # bounded by a chunk, not the run

Any MCAP of JSON messages. A truncated file yields every complete chunk (`Run.recovery`,
TruncatedLogWarning); a damaged chunk costs only itself (`Run.lost`, LostChunkWarning).
Not MCAP, or undecodable JSON in a chunk that reads: LogError."""

from __future__ import annotations

import contextlib
import json
import warnings
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from operator import itemgetter
from pathlib import Path
from typing import Any

import numpy as np
import orjson

from srarm_twin.logs.logindex import ChunkLost, LogError, LogIndex, LostChunk
from srarm_twin.core.userinput import did_you_mean

class TruncatedLogWarning(UserWarning):
    """A log was cut short (its writer never finished); what could be read was recovered."""


class LostChunkWarning(UserWarning):
    """A chunk of a log could not be read (damaged); every other chunk was."""


@dataclass(frozen=True)
class Recovery:
    """What a log that did not end properly lost.

    truncated: no footer. discarded_bytes: after the last complete record. chunks: complete chunks
    read. last_time: s, the last message read. planned_duration: s (metadata ticks × period) or
    None. chunk_duration: s per chunk (the most a crash loses). stopped: the stop (0 V) was logged.
    note: one line for people. lost: damaged chunks skipped."""

    truncated: bool
    discarded_bytes: int
    chunks: int
    last_time: float | None
    planned_duration: float | None
    chunk_duration: float | None
    stopped: bool
    note: str
    lost: tuple[LostChunk, ...] = ()


class Topics(Mapping):
    """topic -> {field: array}, each topic's JSON decoded the first time it is asked for."""

    def __init__(self, path: Path) -> None:
        self._path = path
        self._raw: dict[str, Callable[[], list[bytes]]] = {}
        self._decoded: dict[str, dict[str, np.ndarray]] = {}
        self._schema: dict[str, tuple[str, bytes] | None] = {}

    def add_raw(self, topic: str, payloads: Callable[[], list[bytes]], schema: tuple[str, bytes] | None) -> None:
        """A topic's payloads (a cutter, log-time order), decoded when asked for, and its schema."""
        self._raw[topic] = payloads
        self._schema[topic] = schema

    def __getitem__(self, topic: str) -> dict[str, np.ndarray]:
        if topic not in self._decoded:
            if topic not in self._raw:
                raise KeyError(topic)
            payloads = self._raw[topic]()
            del self._raw[topic]
            integers, leaves = _schema_fields(self._schema.get(topic))
            columns = _columns(_decode(self._path, topic, payloads)) if payloads else \
                {name: np.empty(0, dtype=np.int64 if name in integers else float) for name in leaves}
            for name in integers:
                values = columns.get(name)
                if values is not None and values.dtype == float and np.all(np.mod(values, 1) == 0):
                    columns[name] = values.astype(np.int64)
            self._decoded[topic] = columns
        return self._decoded[topic]

    def __contains__(self, topic: object) -> bool:
        return topic in self._decoded or topic in self._raw

    def __iter__(self) -> Iterator[str]:
        return iter([*self._decoded, *self._raw])

    def __len__(self) -> int:
        return len(self._decoded) + len(self._raw)

    def __repr__(self) -> str:
        return f"Topics({sorted(self)})"


@dataclass
class Run:
    """A loaded run: per topic, log times (s) and fields as arrays.

    topics[topic][field]: (n,) numbers, (n, k) fixed-length lists, object arrays otherwise; nested
    names dotted ("rotation.y"). times[topic]: (n,) s; log_times_ns[topic]: int ns. schemas,
    metadata, attachments (bytes) by name. recovery: None for a complete, stopped log. lost: the
    damaged chunks, in file order."""

    path: Path
    topics: Mapping[str, dict[str, np.ndarray]] = field(default_factory=dict)
    times: dict[str, np.ndarray] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)
    log_times_ns: dict[str, np.ndarray] = field(default_factory=dict)
    schemas: dict[str, str] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)
    recovery: Recovery | None = None
    library: str = ""
    lost: list[LostChunk] = field(default_factory=list)

    def __getitem__(self, topic: str) -> dict[str, np.ndarray]:
        if topic not in self.topics:
            raise LogError(_unknown(self.path, "topic", topic, list(self.topics)))
        return self.topics[topic]

    def __contains__(self, topic: object) -> bool:
        return topic in self.topics

    def time(self, topic: str) -> np.ndarray:
        """Log times of topic's messages, s."""
        self[topic]
        return self.times[topic]

    def field(self, topic: str, name: str) -> np.ndarray:
        """One field of a topic (dotted names for nested fields)."""
        fields = self[topic]
        if name not in fields:
            raise LogError(_unknown(self.path, f"field of {topic!r}", name, list(fields)))
        return fields[name]

    @property
    def duration(self) -> float:
        """Last minus first log time over all topics, s (0 for an empty log)."""
        ends = [(t[0], t[-1]) for t in self.times.values() if len(t)]
        return float(max(e for _, e in ends) - min(s for s, _ in ends)) if ends else 0.0

    @property
    def period(self) -> float | None:
        """The tick period, s, from the metadata (None if the log does not say)."""
        log = self.metadata.get("srarm.log", {})
        if "period_ns" in log:
            return int(log["period_ns"]) / 1e9
        meta = self.metadata.get("srarm", {})
        return float(meta["period"]) if "period" in meta else None

    def params(self) -> Any:
        """The run's TwinParams, from the metadata (LogError if the log has none)."""
        meta = self.metadata.get("srarm", {})
        if "params" not in meta:
            raise LogError(f"{self.path}: the log has no parameter set (metadata 'srarm' lacks 'params')")
        from srarm_twin.core.params import TwinParams
        return TwinParams.from_toml(meta["params"], origin=f"{self.path} metadata")

    def stop_event(self) -> dict[str, Any] | None:
        """The run's stop event ({"tick", "kind", "reason", "detail"}) or None."""
        ev = self.topics.get("/srarm/event")
        hits = np.flatnonzero(ev["kind"] == "stop") if ev and "kind" in ev else ()
        if not len(hits):
            return None
        i = int(hits[-1])
        out = {k: (v[i].item() if hasattr(v[i], "item") else v[i]) for k, v in ev.items()}
        if isinstance(out.get("tick"), float) and out["tick"].is_integer():
            out["tick"] = int(out["tick"])
        return out


def _unknown(path: Path, what: str, name: str, known: Sequence[str]) -> str:
    return f"{path}: no {what} {name!r}{did_you_mean(name, known)} ({what}s: {', '.join(sorted(known)) or 'none'})"


def load_run(path: str | Path, *, topics: Iterable[str] | None = None, if_present: bool = False) -> Run:
    """Read an MCAP run log into arrays (only `topics` if given; topics=() metadata and attachments).

    Unknown topics raise LogError unless if_present. Payloads are decoded when first asked for;
    topics given by name are cut out in the one pass that checks each chunk, topics=None (all)
    keeps only the times and cuts a topic's payloads out when it is first asked for."""
    eager = topics is not None
    with LogIndex.open(path) as index:
        run, channels = _new_run(index, topics, if_present)
        stamps: dict[int, list[np.ndarray]] = {cid: [] for cid in channels}
        held: dict[int, list[list[bytes]]] = {cid: [] for cid in channels}
        good: list[int] = []  # the chunks to cut payloads out of when asked for (not eager)
        for chunk, found in _read_chunks(index, channels, payloads=eager):
            if isinstance(found, LostChunk):
                run.lost.append(found)
                continue
            if chunk is not None and not eager:
                good.append(chunk.number)
            for cid, (times, payloads) in found.items():
                stamps[cid].append(times)
                if chunk is None or eager:
                    held[cid].append(payloads)
    for cid, topic in channels.items():
        times = np.concatenate([np.empty(0, np.int64), *stamps[cid]]).astype(np.int64)
        order = None
        if len(times) > 1 and np.any(np.diff(times) < 0):
            order = np.argsort(times, kind="stable")
            times = times[order]
        run.log_times_ns[topic] = times
        run.times[topic] = times / 1e9
        run.topics.add_raw(topic, _payloads(index.path, cid, good, held.pop(cid), order), _schema(index, cid))
    run.recovery = _recovery(run, index)
    for lost in run.lost:
        warnings.warn(lost.note, LostChunkWarning, stacklevel=2)
    if run.recovery is not None and run.recovery.truncated:
        warnings.warn(run.recovery.note, TruncatedLogWarning, stacklevel=2)
    return run


def read_parts(path: str | Path, topics: Iterable[str] | None, *, if_present: bool = False) -> Iterator[Run]:
    """The log one chunk at a time: a Run per readable chunk, file order, with its messages of
    `topics` (None: all; messages outside any chunk last, as one more part). Lost chunks are
    skipped with a LostChunkWarning (each part's `lost`: those so far), truncation warned at the
    end. if_present: those of topics the log has (else LogError for one it lacks)."""
    with LogIndex.open(path) as index:
        template, channels = _new_run(index, topics, if_present)
        lost: list[LostChunk] = []
        for _, found in _read_chunks(index, channels, payloads=True):
            if isinstance(found, LostChunk):
                lost.append(found)
                warnings.warn(found.note, LostChunkWarning, stacklevel=2)
                continue
            yield _part(template, index, channels, found, lost)
    if index.truncated:
        template.lost = lost
        template.recovery = _recovery(template, index)
        warnings.warn(template.recovery.note, TruncatedLogWarning, stacklevel=2)


def count_messages(path: str | Path, topics: Iterable[str]) -> dict[str, int]:
    """topic -> messages that read back (chunks lost to damage not counted), chunk by chunk."""
    counts = dict.fromkeys(topics, 0)
    with LogIndex.open(path) as index:  # (no warnings: only load_run and read_parts give them)
        _, channels = _new_run(index, counts)
        for _, found in _read_chunks(index, channels, payloads=False):
            for cid, (times, _) in ({} if isinstance(found, LostChunk) else found).items():
                counts[channels[cid]] += len(times)
    return counts


def _read_chunks(index: LogIndex, channels: dict[int, str], *, payloads: bool) -> Iterator[tuple[Any, Any]]:
    """(chunk, {channel: (log times ns, payloads or None)}) for each chunk that reads, (chunk,
    LostChunk) for each that does not, then (None, the same of the messages outside any chunk,
    with payloads) if there are any; nothing when no channel is wanted."""
    for chunk in index.chunks if channels else ():
        try:
            yield chunk, index.messages(chunk, index.chunk_records(chunk), set(channels), payloads=payloads)
        except ChunkLost as exc:
            yield chunk, LostChunk(chunk.number, chunk.start_ns / 1e9, chunk.end_ns / 1e9,
                                   index.message_counts(chunk), f"{exc} (chunk record at byte {chunk.offset})")
    if index.loose and channels:
        yield None, {cid: (np.array([t for c, t, _ in index.loose if c == cid], np.int64),
                           [p for c, _, p in index.loose if c == cid]) for cid in channels}


def _new_run(index: LogIndex, topics: Iterable[str] | None, if_present: bool = False) -> tuple[Run, dict[int, str]]:
    """An empty Run of the index's file, and the JSON channels to read (id -> topic)."""
    run = Run(index.path, topics=Topics(index.path), metadata=index.metadata, attachments=index.attachments,
              library=index.library)
    wanted = None if topics is None else list(topics)
    present = {ch.topic for ch in index.channels.values()}
    if if_present and wanted is not None:
        wanted = [t for t in wanted if t in present]
    for topic in wanted or ():
        if topic not in present:
            raise LogError(_unknown(index.path, "topic", topic, sorted(present)))
    channels: dict[int, str] = {}
    for cid, ch in sorted(index.channels.items()):
        if wanted is not None and ch.topic not in wanted:
            continue
        schema = index.schemas.get(ch.schema_id)
        run.schemas[ch.topic] = schema.name if schema is not None else ""
        if ch.message_encoding != "json":
            run.skipped[ch.topic] = ch.message_encoding
            continue
        channels[cid] = ch.topic
    return run, channels


def _schema(index: LogIndex, cid: int) -> tuple[str, bytes] | None:
    schema = index.schemas.get(index.channels[cid].schema_id)
    return None if schema is None else (schema.encoding, schema.data)


def _part(template: Run, index: LogIndex, channels: dict[int, str], found: dict[int, Any],
          lost: list[LostChunk]) -> Run:
    part = Run(index.path, topics=Topics(index.path), metadata=template.metadata,
               attachments=template.attachments, schemas=template.schemas, library=template.library,
               lost=lost)
    for cid, topic in channels.items():
        times, payloads = found.get(cid, (np.empty(0, np.int64), []))
        part.log_times_ns[topic] = times
        part.times[topic] = times / 1e9
        part.topics.add_raw(topic, lambda p=payloads: p, _schema(index, cid))
    return part


def _payloads(path: Path, cid: int, good: list[int], held: list[list[bytes]],
              order: np.ndarray | None) -> Callable[[], list[bytes]]:
    """A function that gives channel cid's payloads: cut out of the chunks numbered `good` (CRCs
    checked already), then those already cut (`held`, chunk by chunk); put in `order` if given."""
    def give() -> list[bytes]:
        payloads: list[bytes] = []
        if good:
            with LogIndex.open(path) as index:
                for chunk in (index.chunks[number] for number in good):
                    payloads += index.messages(chunk, index.chunk_records(chunk, check=False), {cid})[cid][1]
        payloads += [p for part in held for p in part]
        held.clear()
        return payloads if order is None else [payloads[i] for i in order.tolist()]
    return give


def _schema_fields(schema: tuple[str, bytes] | None) -> tuple[frozenset[str], list[str]]:
    """From a JSON schema: the dotted names of its integer fields and of all its leaf fields."""
    if schema is None or schema[0] != "jsonschema":
        return frozenset(), []
    try:
        root = json.loads(schema[1])
    except ValueError:
        return frozenset(), []
    integers: set[str] = set()
    leaves: list[str] = []

    def walk(node: Any, prefix: str) -> None:
        if not isinstance(node, dict):
            return
        for key, sub in (node.get("properties") or {}).items():
            if not isinstance(sub, dict):
                continue
            if sub.get("type") == "integer":
                integers.add(prefix + key)
            if sub.get("properties"):
                walk(sub, f"{prefix}{key}.")
            else:
                leaves.append(prefix + key)

    walk(root, "")
    return frozenset(integers), leaves


def _decode(path: Path, topic: str, payloads: list[bytes]) -> list[Any]:
    """All payloads of a channel in one json.loads; on failure, find and name the bad one."""
    if not payloads:
        return []
    text = b"[" + b",".join(payloads) + b"]"
    for loads in (orjson.loads, json.loads):  # orjson: the fast path; json: NaN, Infinity
        with contextlib.suppress(ValueError, UnicodeDecodeError):
            items = loads(text)
            if len(items) == len(payloads):
                return items
    for i, data in enumerate(payloads):
        try:
            json.loads(data)
        except (ValueError, UnicodeDecodeError) as exc:
            raise LogError(f"{path}: message {i} on {topic} is not valid JSON ({exc}): {bytes(data[:60])!r}") from None
    raise LogError(f"{path}: messages on {topic} are not one JSON value each")


def _columns(items: list[Any], prefix: str = "") -> dict[str, np.ndarray]:
    """A list of JSON objects as one array per key: lists become 2-D rows, nested objects dotted keys."""
    if not items:
        return {}
    if set(map(type, items)) != {dict}:  # (map: the per-item loops run in C)
        return {prefix or "value": _array(items)}
    first = items[0].keys()
    same = all(map(first.__eq__, map(dict.keys, items)))
    keys: dict[str, None] = dict.fromkeys(first)
    if not same:
        for item in items:
            keys.update(dict.fromkeys(item))
    out: dict[str, np.ndarray] = {}
    for key in keys:
        values = list(map(itemgetter(key), items)) if same else [item.get(key) for item in items]
        name = f"{prefix}{key}"
        head = next((v for v in values if v is not None), None)
        if isinstance(head, dict):
            out.update(_columns([v if isinstance(v, dict) else {} for v in values], prefix=name + "."))
        else:
            out[name] = _array(values)
    return out


def _array(values: list[Any]) -> np.ndarray:
    if not any(isinstance(v, (str, bool, dict)) for v in values[:1]):
        try:
            return np.asarray(values, dtype=float)
        except (TypeError, ValueError):
            try:
                return np.asarray([np.nan if v is None else v for v in values], dtype=float)
            except (TypeError, ValueError):
                pass
    arr = np.empty(len(values), dtype=object)
    arr[:] = values
    return arr


def _recovery(run: Run, index: LogIndex) -> Recovery | None:
    stop = run.stop_event() if "/srarm/event" in run.topics else None
    writer_note = run.metadata.get("srarm.writer", {}).get("note")
    if not index.truncated and not run.lost and (stop is not None or "/srarm/event" not in run.topics) \
            and writer_note is None:
        return None
    last = max((float(t[-1]) for t in run.times.values() if len(t)), default=None)
    if last is None and index.last_log_time is not None:
        last = index.last_log_time / 1e9
    meta, period = run.metadata.get("srarm", {}), run.period
    planned = int(meta["ticks"]) * period if "ticks" in meta and period else None
    log = run.metadata.get("srarm.log", {})
    chunk = int(log["ticks_per_chunk"]) * period if "ticks_per_chunk" in log and period else None
    upto = "no messages" if last is None else f"data up to t = {last:.3f} s"
    if planned is not None and last is not None:
        upto += f" of a planned {planned:.3f} s"
    read = len(index.chunks) - len(run.lost)
    if index.truncated:
        note = (f"{run.path}: truncated log (no summary or footer: the writer did not finish, e.g. the process "
                f"was killed): recovered {read} complete chunk{'s' if read != 1 else ''}, {upto}")
        if index.stop_reason:
            note += f"; the walk stopped at a damaged record ({index.stop_reason})"
        if index.discarded_bytes:
            note += f"; discarded {index.discarded_bytes} bytes of an incomplete record at the end"
        if chunk:
            note += f"; at most one chunk ({chunk:g} s) of what had run is lost"
    elif writer_note is not None:
        note = f"{run.path}: {writer_note}; {upto}"
    elif run.lost:
        note = f"{run.path}: {len(run.lost)} damaged chunk{'s' if len(run.lost) != 1 else ''} lost, {read} read; {upto}"
    else:
        note = f"{run.path}: the run logged no stop event (it did not end through the loop); {upto}"
    if run.lost:
        note += "; " + "; ".join(lost.note for lost in run.lost)
    return Recovery(index.truncated, index.discarded_bytes, read, last, planned, chunk, stop is not None, note,
                    tuple(run.lost))


def _log_writer_line(log: Mapping[str, str], end: Mapping[str, str]) -> str | None:
    """The "srarm.log" and "srarm.log.end" records as one line: the writer, the chunks, and
    whether the loop ever waited for the writer (None for a log with neither record)."""
    parts = [f"writer {log['writer']}"] if log.get("writer") else []
    if end.get("chunks"):
        per = f" of {log['ticks_per_chunk']} ticks" if log.get("ticks_per_chunk") else ""
        parts.append(f"{end['chunks']} chunks{per}")
    with contextlib.suppress(KeyError, ValueError):
        waits, wait_s = int(end["boundary_waits"]), float(end["boundary_wait_s"])
        parts.append("the loop never waited for the writer" if not waits else
                     f"the loop waited for the writer at {waits} chunk boundar{'y' if waits == 1 else 'ies'} "
                     f"({wait_s * 1e3:.1f} ms in all)")
    return "  log: " + ", ".join(parts) if parts else None


def describe(run: Run) -> list[str]:
    """Lines for `srarm-twin info`: topics and counts, duration, metadata, attachments, recovery."""
    lines = [f"{run.path}", f"  duration {run.duration:.3f} s, {len(run.topics)} topics"
             + (f", written by {run.library}" if run.library else "")]
    width = max((len(t) for t in run.topics), default=0)
    for topic in sorted(run.topics):
        t = run.times[topic]
        span = f"{t[0]:.3f}–{t[-1]:.3f} s" if len(t) else "empty"
        lines.append(f"  {topic:<{width}}  {len(t):>8} msgs  {span:<20} {run.schemas.get(topic, '')}")
    for topic, enc in sorted(run.skipped.items()):
        lines.append(f"  {topic:<{width}}  (not decoded: encoding {enc!r})")
    meta = run.metadata.get("srarm", {})
    if meta:
        scenario = meta.get("scenario", "")
        with contextlib.suppress(ValueError, AttributeError):  # a JSON scenario: its name
            scenario = json.loads(scenario).get("name", scenario)
        facts = [("scenario", scenario), ("preset", meta.get("preset")), ("controller", meta.get("controller")),
                 ("rate", f"{float(meta['rate']):g} Hz" if "rate" in meta else None), ("ticks", meta.get("ticks")),
                 ("daq", meta.get("daq")), ("started", meta.get("start_time")), ("host", meta.get("host")),
                 ("version", meta.get("version")), ("mujoco", meta.get("mujoco"))]
        lines.append("  metadata 'srarm': " + ", ".join(f"{k} {v}" for k, v in facts[:5] if v))
        lines.append("    " + ", ".join(f"{k} {v}" for k, v in facts[5:] if v))
        if meta.get("command_line"):
            lines.append(f"    command line: {meta['command_line']}")
    log_line = _log_writer_line(run.metadata.get("srarm.log", {}), run.metadata.get("srarm.log.end", {}))
    if log_line:
        lines.append(log_line)
    others = [name for name in run.metadata if name not in ("srarm", "srarm.log", "srarm.log.end")]
    if others:
        lines.append(f"  other metadata: {', '.join(others)}")
    for name, data in run.attachments.items():
        lines.append(f"  attachment {name} ({len(data)} bytes)")
    stop = run.stop_event()
    if stop is not None:
        lines.append(f"  stopped at tick {stop.get('tick')}: {stop.get('reason')}"
                     + (f" ({stop.get('detail')})" if stop.get("detail") else ""))
    for lost in run.lost:
        lines.append(f"  LOST: {lost.note}")
    if run.recovery is not None:
        lines.append(f"  RECOVERY: {run.recovery.note}")
    return lines
