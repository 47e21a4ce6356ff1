"""Rows of other features' benchmarks (render, validate, clock, calibrate, live): a static list.

  rows = plugin_rows(PLUGINS[0], quick=True)     # the feature's rows, or one "error" row

Each entry names the one function ("module:function") that measures its feature; the
contract that function fulfils is in `benchmarks.suite`'s docstring. A function that is
missing or raises is an "error" row naming it, never a crash of the table.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from benchmarks.report import Row

__all__ = ["PLUGINS", "Plugin", "find_plugin", "plugin_rows"]


@dataclass(frozen=True)
class Plugin:
    """A feature's benchmark: its group, how its row reads, and the function that measures it
    ("module:function")."""

    group: str
    label: str
    function: str
    unit: str = ""
    target: tuple[str, float] | None = None


PLUGINS: tuple[Plugin, ...] = (
    Plugin("render", "rendering at 640×480", "benchmarks.render:benchmark_render", "fps", (">=", 30.0)),
    Plugin("validate", "validation, 256 variants × 60 s", "benchmarks.validate:benchmark_validation", "s"),
    Plugin("clock", "real-time clock at 1 kHz", "benchmarks.clock:benchmark_clock", "µs"),
    Plugin("calibrate", "calibration, two 10 s recordings", "benchmarks.calibrate:benchmark_calibration", "s"),
    Plugin("live", "closed loop with a live viewer", "benchmarks.live:benchmark_live", "µs/tick"),
    Plugin("logs", "MCAP writer: the mcap library's Writer time / ours", "benchmarks.logs:benchmark_writers", "×"),
    Plugin("memory", "peak memory against the run's length", "benchmarks.memory:benchmark_memory", "×"),
)


def find_plugin(plugin: Plugin) -> tuple[Callable[..., Any] | None, str]:
    """(the function, "module.function"), or (None, why it is not there)."""
    module_name, _, fn_name = plugin.function.partition(":")
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:  # noqa: BLE001 - a broken or missing module is reported, not fatal
        return None, f"importing {module_name} failed: {type(exc).__name__}: {exc}"
    fn = getattr(module, fn_name, None)
    if not callable(fn):
        return None, f"{module_name} has no function {fn_name}"
    return fn, f"{module_name}.{fn_name}"


_CONTEXT_KEYS = ("rate", "seconds", "ticks", "repeats", "variants", "duration")
_SUFFIX_UNITS = (("_us", "µs"), ("_ms", "ms"), ("_ns", "ns"), ("_fps", "fps"), ("_hz", "Hz"), ("_s", "s"))


def _numbers(value: Any) -> tuple[float, ...] | None:
    if isinstance(value, bool):
        return None
    if isinstance(value, (int, float, np.integer, np.floating)):
        return (float(value),)
    if isinstance(value, (list, tuple, np.ndarray)) and len(value) and all(
            isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) for v in value):
        return tuple(float(v) for v in value)
    return None


def _to_rows(plugin: Plugin, where: str, result: Any) -> list[Row]:
    """A plug-in's result as rows (see the module docstring for the shapes accepted)."""
    key = plugin.group
    if isinstance(result, Row):
        return [result]
    if isinstance(result, Sequence) and result and all(isinstance(r, (Row, Mapping)) for r in result):
        rows: list[Row] = []
        for i, r in enumerate(result):
            rows += _to_rows(dataclasses.replace(plugin, group=f"{key}.{i}"), where, r)
        return rows
    values = _numbers(result)
    if values is not None:
        return [Row(key, plugin.label, plugin.unit, values, f"from {where}", target=plugin.target)]
    if isinstance(result, Mapping):
        if "rows" in result:
            return _to_rows(plugin, where, list(result["rows"]))
        single = next((k for k in ("values", "value", "median") if k in result), None)
        if single is not None:
            vals = _numbers(result[single])
            if vals is None:
                raise TypeError(f"{where} returned {single}={result[single]!r}; expected a number or a list of numbers")
            target = result.get("target", plugin.target)
            return [Row(str(result.get("key", key)), str(result.get("label", plugin.label)),
                        str(result.get("unit", plugin.unit)), vals,
                        str(result.get("what", f"from {where}")), target=tuple(target) if target else None)]
        context = [f"{k} {result[k]:g}" for k in _CONTEXT_KEYS if _numbers(result.get(k)) is not None
                   and len(_numbers(result[k])) == 1]
        what = str(result.get("what", f"from {where}" + (f" ({', '.join(context)})" if context else "")))
        rows = []
        for name, value in result.items():
            if name == "what" or name in _CONTEXT_KEYS:
                continue
            vals = _numbers(value)
            if vals is None:
                continue
            unit = next((u for suffix, u in _SUFFIX_UNITS if name.endswith(suffix)), "")
            label = name[: -len(next(s for s, u in _SUFFIX_UNITS if u == unit))] if unit else name
            rows.append(Row(f"{key}.{name}", f"{plugin.label}: {label.replace('_', ' ')}", unit, vals, what))
        if rows:
            return rows
    raise TypeError(f"{where} returned {type(result).__name__} {result!r:.80}; see benchmarks.suite's docstring "
                    "for the shapes a benchmark function may return")


def plugin_rows(plugin: Plugin, *, quick: bool) -> list[Row]:
    """The plug-in's rows, or one "error" row."""
    fn, where = find_plugin(plugin)
    if fn is None:
        return [Row(plugin.group, plugin.label, status="error", what=where)]
    try:
        params = inspect.signature(fn).parameters
        if "quick" in params or any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
            result = fn(quick=quick)
        elif quick and "seconds" in params:  # a measuring function of the old shape: keep quick short
            result = fn(seconds=1.0)
        else:
            result = fn()
        return _to_rows(plugin, where, result)
    except Exception as exc:  # noqa: BLE001 - one feature's failure must not sink the table
        return [Row(plugin.group, plugin.label, status="error", what=f"{where}: {type(exc).__name__}: {exc}")]
