"""Load a run's MCAP log into numpy arrays by topic — complete, or cut short by a crash.

  run = load_run("runs/demo/run.mcap")
  t, y = run.time("/srarm/measurement"), run["/srarm/measurement"]["volts"]
  theta = run["/srarm/controller"]["weights"]        # (n, N)
  run["/srarm/transform"]["rotation.y"]               # nested fields by dotted path
  run.metadata["srarm"]["params"]                     # the parameter set, TOML text
  run.recovery                                        # None, or what a truncated file lost

The same reader loads twin runs and hardware runs (hardware runs have no /srarm/twin), and
any MCAP file with JSON messages. It walks the file from the start (srarm_twin.mcapscan)
rather than trusting the summary at its end, so a file whose writer was killed — no
summary, no footer, maybe half a chunk at the end — still yields every complete chunk;
`Run.recovery` then says where the data stop and how much is missing, and a
`TruncatedLogWarning` is issued. A file that is not MCAP, or whose content is damaged
(a chunk whose CRC does not match, undecodable JSON) raises one `LogError`.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Callable, Iterable, Iterator, MutableMapping, Sequence
from dataclasses import dataclass, field
from operator import itemgetter
from pathlib import Path
from typing import Any

import numpy as np

from .mcapscan import LogError, scan
from .userinput import did_you_mean


class TruncatedLogWarning(UserWarning):
    """A log was cut short (its writer never finished); what could be read was recovered."""


@dataclass(frozen=True)
class Recovery:
    """What a log that did not end properly lost.

    truncated: the file has no footer (the writer never finished it). discarded_bytes:
    bytes after the last complete record (a chunk cut in half). chunks: complete chunks
    read. last_time: log time of the last message read, s. planned_duration: what the run
    meant to cover (metadata ticks × period), s, or None. chunk_duration: ticks per chunk
    × period, s (the most a crash loses of what had run). stopped: whether the run logged
    its stop (0 V). note: one line for people.
    """

    truncated: bool
    discarded_bytes: int
    chunks: int
    last_time: float | None
    planned_duration: float | None
    chunk_duration: float | None
    stopped: bool
    note: str


class Topics(MutableMapping):
    """topic -> {field: array}, each topic's JSON decoded the first time it is asked for."""

    def __init__(self, path: Path) -> None:
        self._path = path
        self._raw: dict[str, Callable[[], list[bytes]]] = {}
        self._decoded: dict[str, dict[str, np.ndarray]] = {}
        self._schema: dict[str, tuple[str, bytes] | None] = {}

    def add_raw(self, topic: str, payloads: Callable[[], list[bytes]],
                schema: tuple[str, bytes] | None = None) -> None:
        """A topic's payloads (a function that cuts them out, in log-time order), decoded when asked
        for, and its schema (for integer and empty fields)."""
        self._raw[topic] = payloads
        self._schema[topic] = schema
        self._decoded.pop(topic, None)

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

    def __setitem__(self, topic: str, value: dict[str, np.ndarray]) -> None:
        self._raw.pop(topic, None)
        self._decoded[topic] = value

    def __delitem__(self, topic: str) -> None:
        if topic not in self:
            raise KeyError(topic)
        self._raw.pop(topic, None)
        self._decoded.pop(topic, None)

    def __contains__(self, topic: object) -> bool:
        return topic in self._decoded or topic in self._raw

    def __iter__(self) -> Iterator[str]:
        return iter([*self._decoded, *(t for t in self._raw if t not in self._decoded)])

    def __len__(self) -> int:
        return len(set(self._decoded) | set(self._raw))

    def __repr__(self) -> str:
        return f"Topics({sorted(self)})"


@dataclass
class Run:
    """A loaded run: per topic, log times (s) and fields as arrays.

    topics[topic][field]: (n,) numbers, (n, k) for fixed-length lists, object arrays for
    strings and irregular values; nested objects flattened to dotted names ("rotation.y").
    times[topic]: (n,) log times, s; log_times_ns[topic]: the same in integer ns.
    schemas[topic]: the channel's schema name. metadata[name]: metadata records.
    attachments[name]: bytes. recovery: None for a complete log that recorded its stop.
    """

    path: Path
    topics: MutableMapping[str, dict[str, np.ndarray]] = field(default_factory=dict)
    times: dict[str, np.ndarray] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)
    log_times_ns: dict[str, np.ndarray] = field(default_factory=dict)
    schemas: dict[str, str] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)
    recovery: Recovery | None = None
    library: str = ""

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

    def count(self, topic: str) -> int:
        """Messages on topic."""
        return len(self.time(topic))

    @property
    def complete(self) -> bool:
        """The file was finished properly and the run logged its stop."""
        return self.recovery is None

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
        from .params import TwinParams
        return TwinParams.from_toml(meta["params"], origin=f"{self.path} metadata")

    def stop_event(self) -> dict[str, Any] | None:
        """The run's stop event ({"tick", "kind", "reason", "detail"}) or None."""
        ev = self.topics.get("/srarm/event")
        if not ev or "kind" not in ev:
            return None
        kinds = ev["kind"]
        hits = np.flatnonzero(kinds == "stop")
        if not len(hits):
            return None
        i = int(hits[-1])
        out = {k: (v[i].item() if hasattr(v[i], "item") else v[i]) for k, v in ev.items()}
        if isinstance(out.get("tick"), float) and out["tick"].is_integer():
            out["tick"] = int(out["tick"])
        return out


def _unknown(path: Path, what: str, name: str, known: Sequence[str]) -> str:
    hint = did_you_mean(name, known)
    return f"{path}: no {what} {name!r}{hint} ({what}s: {', '.join(sorted(known)) or 'none'})"


def load_run(path: str | Path, *, topics: Iterable[str] | None = None) -> Run:
    """Read an MCAP run log into arrays (only `topics` if given; LogError names unknown ones)."""
    path = Path(path)
    result = scan(path)
    run = Run(path, topics=Topics(path), metadata=result.metadata, attachments=result.attachments,
              library=result.library)
    wanted = None if topics is None else list(topics)
    present = {ch.topic for ch in result.channels.values()}
    for topic in wanted or ():
        if topic not in present:
            raise LogError(_unknown(path, "topic", topic, sorted(present)))
    for cid, ch in sorted(result.channels.items()):
        if wanted is not None and ch.topic not in wanted:
            continue
        messages = result.messages.get(cid)
        run.schemas[ch.topic] = result.schemas.get(ch.schema_id, "")
        if ch.encoding != "json":
            run.skipped[ch.topic] = ch.encoding
            continue
        stamps = np.frombuffer(messages.times, dtype=np.int64).copy() if messages else np.empty(0, np.int64)
        order = None
        if len(stamps) > 1 and np.any(np.diff(stamps) < 0):
            order = np.argsort(stamps, kind="stable")
            stamps = stamps[order]
        run.log_times_ns[ch.topic] = stamps
        run.times[ch.topic] = stamps / 1e9
        run.topics.add_raw(ch.topic, _cutter(result, cid, order), result.schema_data.get(ch.schema_id))
    run.recovery = _recovery(run, result)
    if run.recovery is not None and run.recovery.truncated:
        warnings.warn(run.recovery.note, TruncatedLogWarning, stacklevel=2)
    return run


def _cutter(result: Any, cid: int, order: np.ndarray | None) -> Callable[[], list[bytes]]:
    def cut() -> list[bytes]:
        payloads = result.payloads(cid)
        return payloads if order is None else [payloads[i] for i in order.tolist()]
    return cut


def _schema_fields(schema: tuple[str, bytes] | None) -> tuple[frozenset[str], list[str]]:
    """From a JSON schema: the dotted names of the fields typed integer (tick, timestamp.sec, ...)
    and of all its leaf fields."""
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
    try:
        items = json.loads(b"[" + b",".join(payloads) + b"]")
        if len(items) == len(payloads):
            return items
    except (ValueError, UnicodeDecodeError):
        pass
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
    if not all(isinstance(item, dict) for item in items):
        return {prefix or "value": _array(items)}
    first = items[0].keys()
    same = all(item.keys() == first for item in items)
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


def _recovery(run: Run, result: Any) -> Recovery | None:
    stop = run.stop_event()
    writer_note = run.metadata.get("srarm.writer", {}).get("note")
    if not result.truncated and stop is not None and writer_note is None:
        return None
    last = max((float(t[-1]) for t in run.times.values() if len(t)), default=None)
    if last is None and result.last_log_time is not None:
        last = result.last_log_time / 1e9
    meta, period = run.metadata.get("srarm", {}), run.period
    planned = int(meta["ticks"]) * period if "ticks" in meta and period else None
    log = run.metadata.get("srarm.log", {})
    chunk = int(log["ticks_per_chunk"]) * period if "ticks_per_chunk" in log and period else None
    upto = "no messages" if last is None else f"data up to t = {last:.3f} s"
    if planned is not None and last is not None:
        upto += f" of a planned {planned:.3f} s"
    if result.truncated:
        note = (f"{run.path}: truncated log (no summary or footer: the writer did not finish, e.g. the process "
                f"was killed): recovered {result.chunks} complete chunk{'s' if result.chunks != 1 else ''}, {upto}")
        if result.discarded_bytes:
            note += f"; discarded {result.discarded_bytes} bytes of an incomplete record at the end"
        if chunk:
            note += f"; at most one chunk ({chunk:g} s) of what had run is lost"
    elif writer_note is not None:
        note = f"{run.path}: {writer_note}; {upto}"
    else:
        note = f"{run.path}: the run logged no stop event (it did not end through the loop); {upto}"
    return Recovery(result.truncated, result.discarded_bytes, result.chunks, last, planned, chunk,
                    stop is not None, note)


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
        try:
            scenario = json.loads(scenario).get("name", scenario)
        except (ValueError, AttributeError):
            pass
        facts = [("scenario", scenario), ("preset", meta.get("preset")), ("controller", meta.get("controller")),
                 ("rate", f"{float(meta['rate']):g} Hz" if "rate" in meta else None), ("ticks", meta.get("ticks")),
                 ("daq", meta.get("daq")), ("started", meta.get("start_time")), ("host", meta.get("host")),
                 ("version", meta.get("version")), ("mujoco", meta.get("mujoco")),
                 ("command", meta.get("command_line"))]
        lines.append("  metadata 'srarm': " + ", ".join(f"{k} {v}" for k, v in facts[:5] if v))
        lines.append("    " + ", ".join(f"{k} {v}" for k, v in facts[5:10] if v))
        if facts[10][1]:
            lines.append(f"    command line: {facts[10][1]}")
    others = [name for name in run.metadata if name != "srarm"]
    if others:
        lines.append(f"  other metadata: {', '.join(others)}")
    for name, data in run.attachments.items():
        lines.append(f"  attachment {name} ({len(data)} bytes)")
    stop = run.stop_event()
    if stop is not None:
        lines.append(f"  stopped at tick {stop.get('tick')}: {stop.get('reason')}"
                     + (f" ({stop.get('detail')})" if stop.get("detail") else ""))
    if run.recovery is not None:
        lines.append(f"  RECOVERY: {run.recovery.note}")
    return lines
