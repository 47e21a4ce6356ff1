"""A run's topics as CSV files, one per topic, for spreadsheets and other tools.

  paths = export_csv("runs/sq/run.mcap", "runs/sq/csv")      # srarm_reference.csv, ...

Header: "time" (log time, s) and one column per field; lists become "weights[0]", ...,
nested fields keep dotted names, text and irregular values are JSON; floats round-trip."""

from __future__ import annotations

import csv
import itertools
import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from srarm_twin.logs.reader import LogError, Run, read_parts


def topic_filename(topic: str) -> str:
    """"/srarm/reference" -> "srarm_reference.csv"."""
    name = "".join(c if c.isalnum() or c in "-_." else "_" for c in topic.strip("/")) or "topic"
    return f"{name}.csv"


def _columns(run: Run, topic: str) -> tuple[list[str], list[np.ndarray]]:
    names, cols = ["time"], [run.time(topic)]
    for field, values in run[topic].items():
        if values.dtype != object and values.ndim == 2:
            names += [f"{field}[{i}]" for i in range(values.shape[1])]
            cols += list(values.T)
            continue
        names.append(field)
        if values.dtype != object and values.ndim == 1:
            cols.append(values)
        else:
            rows = values.reshape(len(values), -1).tolist() if values.ndim > 1 else values.tolist()
            cols.append(np.array([v if isinstance(v, str) else json.dumps(v) for v in rows], dtype=object))
    return names, cols


def export_csv(path: str | Path, out_dir: str | Path, topics: Iterable[str] | None = None) -> list[Path]:
    """Write one CSV per topic (all, or `topics`) of the log at path into out_dir, a chunk at a time;
    returns the paths. Lost chunks and truncation are warned of (reader.read_parts)."""
    out = Path(out_dir)
    reading = read_parts(path, topics)
    first = next(reading, None)  # unknown topics refused here, before any folder is made
    parts = itertools.chain([first] if first is not None else [], reading)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise LogError(f"cannot create the folder {str(out)!r}: {exc.strerror or exc}") from None
    files: dict[str, tuple[Any, list[str], bool]] = {}
    empty: dict[str, list[str]] = {}
    try:
        for part in parts:
            for topic in part.topics if topics is None else topics:
                names, cols = _columns(part, topic)
                if not len(cols[0]):
                    empty.setdefault(topic, names)
                    continue
                if topic not in files:
                    files[topic] = _start(out / topic_filename(topic), names, cols)
                f, header, text = files[topic]
                if names != header:
                    raise LogError(f"{topic}: its fields change within the log ({', '.join(header)} -> "
                                   f"{', '.join(names)}); export the chunks apart with --topic, or read the log")
                _rows(f, cols, text)
        for topic, names in empty.items():
            if topic not in files:
                files[topic] = _start(out / topic_filename(topic), names, [])
    finally:
        for f, _, _ in files.values():
            f.close()
    return [out / topic_filename(topic) for topic in sorted(files)]


def _start(path: Path, names: list[str], cols: list[np.ndarray]) -> tuple[Any, list[str], bool]:
    """Open a topic's file and write its header: (file, names, whether it holds text, so the
    csv module writes its rows)."""
    f = open(path, "w", newline="")
    text = any(c.dtype == object for c in cols)
    if text:
        csv.writer(f).writerow(names)
    else:
        f.write(",".join(names) + "\n")
    return f, names, text


def _rows(f: Any, cols: list[np.ndarray], text: bool) -> None:
    """One CSV row per message: numbers as their shortest round-trip text, the rest by csv."""
    if not text and all(c.dtype != object for c in cols):
        table = np.column_stack(cols)
        line = ",".join(["%r"] * table.shape[1]) + "\n"
        f.write((line * len(table)) % tuple(table.ravel().tolist()))
    else:
        csv.writer(f, **({} if text else {"lineterminator": "\n"})).writerows(zip(*[c.tolist() for c in cols]))
