"""The bench's plug-in rows from fake feature modules (no timing asserted)."""

from __future__ import annotations

import inspect
import math
import sys
import types

import pytest

from benchmarks.suite import PLUGINS, BenchSettings, Plugin, Report, Row, format_table, plugin_rows
from benchmarks.rows import find_plugin


def _plugin(function="fake_feature:benchmark_fake") -> Plugin:
    return Plugin("fake", "fake feature", function, "fps", (">=", 30.0))


def _install(monkeypatch, name: str, **attrs) -> None:
    module = types.ModuleType(name)
    for key, value in attrs.items():
        setattr(module, key, value)
    monkeypatch.setitem(sys.modules, name, module)


def test_a_missing_module_or_function_is_an_error_row_naming_it(monkeypatch):
    [row] = plugin_rows(_plugin("no_such_module_srarm:benchmark_fake"), quick=True)
    assert row.status == "error" and row.values == () and "no_such_module_srarm" in row.what
    _install(monkeypatch, "fake_feature")
    [row] = plugin_rows(_plugin(), quick=True)
    assert row.status == "error" and "fake_feature has no function benchmark_fake" in row.what


def test_every_listed_plugin_function_exists():
    """The static list names functions that are there (a rename shows here, not as an error row)."""
    for plugin in PLUGINS:
        fn, where = find_plugin(plugin)
        assert fn is not None, where
        assert set(inspect.signature(fn).parameters) >= {"quick"}, where


def test_mapping_row_with_repeats_and_quick_passed(monkeypatch):
    seen = {}

    def benchmark_fake(*, quick=False):
        seen["quick"] = quick
        return {"values": [31.0, 29.0, 40.0], "unit": "fps", "what": "640x480, 3 repeats"}

    _install(monkeypatch, "fake_feature", benchmark_fake=benchmark_fake)
    [row] = plugin_rows(_plugin(), quick=True)
    assert seen == {"quick": True}
    assert (row.median, row.low, row.high) == (31.0, 29.0, 40.0)
    assert row.target_met is True and row.what == "640x480, 3 repeats"


def test_flat_mapping_becomes_rows_with_units_from_suffixes(monkeypatch):
    def benchmark_fake():  # no quick parameter: called without it
        return {"rate": 1000.0, "seconds": 10.0, "lateness_p50_us": 12.0, "lateness_max_ms": 1.5,
                "missed": 3, "label": "ignored text"}

    _install(monkeypatch, "fake_feature", benchmark_fake=benchmark_fake)
    rows = {r.key: r for r in plugin_rows(_plugin(), quick=False)}
    assert set(rows) == {"fake.lateness_p50_us", "fake.lateness_max_ms", "fake.missed"}
    assert rows["fake.lateness_p50_us"].unit == "µs" and rows["fake.lateness_max_ms"].unit == "ms"
    assert rows["fake.missed"].values == (3.0,)
    assert "rate 1000" in rows["fake.missed"].what and "seconds 10" in rows["fake.missed"].what


def test_float_list_and_row_results(monkeypatch):
    _install(monkeypatch, "fake_feature", benchmark_fake=lambda: [1.0, 3.0, 2.0])
    [row] = plugin_rows(_plugin(), quick=False)
    assert row.median == 2.0 and row.unit == "fps"
    own = Row("fake.own", "own row", "s", (4.0,), "their words")
    _install(monkeypatch, "fake_feature", benchmark_fake=lambda quick: [own, {"value": 2.5, "unit": "s"}])
    rows = plugin_rows(_plugin(), quick=True)
    assert rows[0] == own and rows[1].values == (2.5,) and rows[1].unit == "s"


def test_a_failing_plugin_is_an_error_row_not_a_crash(monkeypatch):
    def benchmark_fake(quick=False):
        raise RuntimeError("EGL went away")

    _install(monkeypatch, "fake_feature", benchmark_fake=benchmark_fake)
    [row] = plugin_rows(_plugin(), quick=True)
    assert row.status == "error" and "EGL went away" in row.what
    _install(monkeypatch, "fake_feature", benchmark_fake=lambda: {"nothing": "numeric"})
    [row] = plugin_rows(_plugin(), quick=True)
    assert row.status == "error" and "shapes" in row.what


def test_row_validation_and_target_text():
    with pytest.raises(ValueError, match="status"):
        Row("k", "l", status="fine")
    with pytest.raises(ValueError, match="target"):
        Row("k", "l", values=(1.0,), target=("==", 1.0))
    short = Row("r", "ratio", "×", (0.1, 0.2, 0.3), target=(">=", 0.5))
    text = format_table(Report(dict(_HEADER), (short,), False, 1.0))
    assert "target >= 0.5: not met (40% of it, 2.5× short)" in text and "0.1 – 0.3" in text
    assert math.isclose(short.to_dict()["median"], 0.2)


def test_settings_validation():
    with pytest.raises(ValueError, match="did you mean 'render'"):
        BenchSettings(groups=("rendr",))
    with pytest.raises(ValueError, match="repeats"):
        BenchSettings(repeats=0)
    assert BenchSettings.quick_settings().quick and BenchSettings.quick_settings(batch=8).batch == 8


_HEADER = {"python": "3", "mujoco": "4", "numpy": "2", "blas": "x", "blas_env": "none set", "cpus": "2",
           "machine": "m", "preset": "thesis-square", "scenario": "square"}


@pytest.mark.parametrize("quick, overrides", [(True, {}), (False, {"repeats": 7, "preset": "lab-arm"}),
                                              (True, {"batch": 8, "nthread": 1})])
def test_each_rows_command_parses_back_to_the_settings_that_measured_it(quick, overrides):
    from benchmarks.suite import reproduce_command
    from srarm_twin.cli import build_parser
    from srarm_twin.cli.cmd_bench import settings_from_args

    settings = (BenchSettings.quick_settings if quick else BenchSettings)(**overrides, groups=("afir",))
    argv = reproduce_command(settings, "afir").split()
    assert argv[:2] == ["srarm-twin", "bench"] and "--json" in argv
    parsed = settings_from_args(build_parser(argv[1:]).parse_args(argv[1:]))
    assert parsed == settings
