"""Strict JSON for reports (validation.json and its checks): one rule for what JSON cannot hold.

  json.dumps(json_ready(record), allow_nan=False, default=...)

A non-finite float becomes "inf" / "-inf", NaN null; numpy floats and integers plain numbers;
dicts, lists and tuples are walked; anything else is left for json.dumps (its `default`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def json_number(v: float) -> float | str | None:
    """A float as strict JSON: itself, "inf" / "-inf", or None for NaN."""
    f = float(v)
    if math.isnan(f):
        return None
    return f if math.isfinite(f) else ("inf" if f > 0 else "-inf")


def json_ready(v: Any) -> Any:
    """v with json_number applied to every float inside it (see the module docstring)."""
    if isinstance(v, dict):
        return {k: json_ready(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [json_ready(x) for x in v]
    if isinstance(v, (np.floating, float)):
        return json_number(v)
    if isinstance(v, np.integer):
        return int(v)
    return v
