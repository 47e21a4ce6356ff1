"""The project's one JSON writer: strict JSON (no NaN or Infinity tokens), one rule for each kind.

  write_json(out / "summary.json", outcome.summary)    # a file, indented, newline at the end
  print(dumps(report))                                 # the same text, for --json on stdout

NaN → null; ±inf → "inf"/"-inf" (`json_number`); numpy scalars → numbers, arrays and tuples →
lists; a dataclass → its `to_dict()` or fields; Path, Enum, anything else → `str()`.
`JsonRecord`: a dataclass that writes as one JSON object and reads as it (`record["key"]`).
`table_cell`: text for a cell of the Markdown tables the reports write beside their JSON."""

from __future__ import annotations

import dataclasses
import enum
import json
import math
from collections.abc import Iterator, Mapping
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["JsonRecord", "dumps", "json_number", "json_ready", "write_json"]


def json_number(value: float) -> float | str | None:
    """A number as the project writes it, a float: itself when finite, None for NaN, "inf" / "-inf"."""
    value = float(value)
    if math.isfinite(value):
        return value
    return None if math.isnan(value) else ("inf" if value > 0 else "-inf")


def json_ready(value: Any, *, containers_only: bool = False) -> Any:
    """value as plain JSON types (dict with str keys, list, str, int, float, bool, None) by the
    module's rule; a mapping's keys become their str(). containers_only: dataclasses and mappings
    as dicts, lists and tuples as lists, all else (keys, numbers, inf) left as it is."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        to_dict = getattr(value, "to_dict", None)
        return json_ready(to_dict() if callable(to_dict) else dataclasses.asdict(value),
                          containers_only=containers_only)
    if isinstance(value, Mapping):
        return {(k if containers_only else str(k)): json_ready(v, containers_only=containers_only)
                for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v, containers_only=containers_only) for v in value]
    if containers_only or value is None or isinstance(value, (str, bool)):
        return value
    if isinstance(value, (int, np.integer)) and not isinstance(value, np.bool_):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return json_number(value)
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.ndarray):
        return json_ready(value.tolist())
    if isinstance(value, enum.Enum):
        return json_ready(value.value)
    return str(value)   # Path, datetime, a TOML date, ...


def dumps(value: Any, *, indent: int | None = 2) -> str:
    """value as strict JSON text (`json_ready`, then json.dumps with allow_nan=False)."""
    return json.dumps(json_ready(value), indent=indent, allow_nan=False)


def write_json(path: str | Path, value: Any) -> Path:
    """Write value to path as `dumps` text with a final newline; returns the path."""
    path = Path(path)
    path.write_text(dumps(value) + "\n")
    return path


class JsonRecord(Mapping):
    """A dataclass base: `to_dict()` (its fields, None left out) is the object it writes as;
    `record["key"]`, `in` and iteration read that object (inf still a float). Subclasses frozen."""

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)   # type: ignore[arg-type]
                if getattr(self, f.name) is not None}

    @cached_property
    def _mapping(self) -> dict[str, Any]:
        return json_ready(self.to_dict(), containers_only=True)

    def __getitem__(self, key: str) -> Any:
        return self._mapping[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._mapping)

    def __len__(self) -> int:
        return len(self._mapping)


def table_cell(text: str) -> str:
    """text for a Markdown table cell: its | (as in |e|) escaped."""
    return text.replace("|", "\\|")
