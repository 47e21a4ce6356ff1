"""A run's topics as CSV files, one per topic, for spreadsheets and other tools.

  paths = export_csv("runs/sq/run.mcap", "runs/sq/csv")      # srarm_reference.csv, ...

Each file has a header row: "time" (log time, s) and one column per field; list fields
become one column per element ("weights[0]", "weights[1]", ...), nested fields keep their
dotted names ("rotation.y"), text and irregular values are written as JSON. Numbers are
written as the shortest text that reads back as the same float64.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from .reader import LogError, Run, load_run


def topic_filename(topic: str) -> str:
    """"/srarm/reference" -> "srarm_reference.csv"."""
    name = "".join(c if c.isalnum() or c in "-_." else "_" for c in topic.strip("/")) or "topic"
    return f"{name}.csv"


def _columns(run: Run, topic: str) -> tuple[list[str], list[np.ndarray]]:
    names, cols = ["time"], [run.time(topic)]
    for field, values in run[topic].items():
        if values.dtype != object and values.ndim == 2:
            names += [f"{field}[{i}]" for i in range(values.shape[1])]
            cols += [values[:, i] for i in range(values.shape[1])]
        elif values.dtype != object and values.ndim == 1:
            names.append(field)
            cols.append(values)
        else:
            names.append(field)
            cols.append(np.array([v if isinstance(v, str) else json.dumps(v) for v in values.reshape(len(values), -1)
                                  .tolist()] if values.ndim > 1 else
                                 [v if isinstance(v, str) else json.dumps(v) for v in values.tolist()], dtype=object))
    return names, cols


def export_csv(run: Run | str | Path, out_dir: str | Path, topics: Iterable[str] | None = None) -> list[Path]:
    """Write one CSV per topic (all, or `topics`) into out_dir; returns the paths written."""
    if not isinstance(run, Run):
        run = load_run(run, topics=topics)
    chosen = list(run.topics) if topics is None else list(topics)
    for topic in chosen:
        run[topic]  # LogError, with a suggestion, for an unknown topic
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise LogError(f"cannot create the folder {str(out)!r}: {exc.strerror or exc}") from None
    paths = []
    for topic in sorted(chosen):
        names, cols = _columns(run, topic)
        path = out / topic_filename(topic)
        with open(path, "w", newline="") as f:
            if all(c.dtype != object for c in cols):
                f.write(",".join(names) + "\n")
                if len(cols[0]):
                    table = np.column_stack(cols)
                    line = ",".join(["%r"] * len(names)) + "\n"
                    f.write((line * len(table)) % tuple(table.ravel().tolist()))
            else:
                writer = csv.writer(f)
                writer.writerow(names)
                lists = [c.tolist() for c in cols]
                writer.writerows(zip(*lists))
        paths.append(path)
    return paths
