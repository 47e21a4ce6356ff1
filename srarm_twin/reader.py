"""Load a run's MCAP log into numpy arrays by topic.

  run = load_run("runs/demo/run.mcap")
  t, y = run.time("/srarm/measurement"), run["/srarm/measurement"]["volts"]
  theta = run["/srarm/controller"]["weights"]        # (n, N)
  run.metadata["srarm"]["params"]                     # the parameter set, TOML text

The same reader loads twin runs and hardware runs (hardware runs have no /srarm/twin).
"""

from __future__ import annotations

import difflib
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.reader import make_reader


class LogError(ValueError):
    """A log file is missing, unreadable, or lacks what was asked of it."""


@dataclass
class Run:
    """A loaded run: per topic, log times (s) and fields as arrays."""

    path: Path
    topics: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    times: dict[str, np.ndarray] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)

    def __getitem__(self, topic: str) -> dict[str, np.ndarray]:
        if topic not in self.topics:
            near = difflib.get_close_matches(topic, list(self.topics), n=1)
            hint = f"; did you mean {near[0]!r}?" if near else ""
            raise LogError(f"{self.path}: no topic {topic!r}{hint} (topics: {', '.join(sorted(self.topics))})")
        return self.topics[topic]

    def time(self, topic: str) -> np.ndarray:
        """Log times of topic's messages, s."""
        self[topic]
        return self.times[topic]

    def field(self, topic: str, name: str) -> np.ndarray:
        fields = self[topic]
        if name not in fields:
            raise LogError(f"{self.path}: topic {topic!r} has no field {name!r} (fields: {', '.join(fields)})")
        return fields[name]


def load_run(path: str | Path) -> Run:
    """Read every message of an MCAP run log into arrays."""
    path = Path(path)
    if not path.is_file():
        raise LogError(f"log file {str(path)!r} does not exist")
    run = Run(path)
    rows: dict[str, list[dict]] = {}
    stamps: dict[str, list[int]] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for _schema, channel, message in reader.iter_messages(log_time_order=True):
            rows.setdefault(channel.topic, []).append(json.loads(message.data))
            stamps.setdefault(channel.topic, []).append(message.log_time)
        for meta in reader.iter_metadata():
            run.metadata[meta.name] = dict(meta.metadata)
        for att in reader.iter_attachments():
            run.attachments[att.name] = bytes(att.data)
    for topic, items in rows.items():
        run.times[topic] = np.asarray(stamps[topic], dtype=np.int64) / 1e9
        run.topics[topic] = _columns(items)
    return run


def _columns(items: list[Mapping]) -> dict[str, np.ndarray]:
    """A list of JSON objects as one array per key (lists become 2-D rows)."""
    keys: dict[str, None] = {}
    for item in items:
        keys.update(dict.fromkeys(item))
    out = {}
    for key in keys:
        values = [item.get(key) for item in items]
        try:
            out[key] = np.asarray(values, dtype=float)
        except (TypeError, ValueError):
            out[key] = np.asarray(values, dtype=object)
    return out
