"""`srarm-twin bench --quick` runs end to end and reports every row (speed is not asserted).

The rows the suite measures itself (closed loop, peer, breakdown, AFIR, batch) are measured here;
the plug-in rows' functions are each tested where their feature is (and one that raises is an
"error" row, test_bench_plugins), so here each plug-in's row is checked for its JSON contract
with a stand-in function."""

from __future__ import annotations

import dataclasses
import json
import sys
import types

import pytest

import benchmarks.suite
from benchmarks.suite import GROUPS, PLUGINS
from srarm_twin.cli import main

OWN = ("closed_loop", "peer", "breakdown", "afir", "batch")  # GROUPS measured by benchmarks.suite itself


def _reproduces(row: dict, group: str) -> bool:
    return row["command"].startswith(f"srarm-twin bench --json --only {group} ") and "--quick" in row["command"]


@pytest.mark.slow  # the suite's own groups; two repeats (the fewest a median and a min-max need)
def test_bench_quick_json(capsys):
    assert set(OWN) | {p.group for p in PLUGINS} == set(GROUPS)
    assert main(["bench", "--quick", "--json", "--repeats", "2", "--only", ",".join(OWN)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["quick"] is True and report["header"]["mujoco"]
    rows = {r["key"]: r for r in report["rows"]}
    own = ["closed_loop.log", "closed_loop.log_ratio", "closed_loop.nolog", "closed_loop.nolog_ratio",
           "closed_loop.log_per_tick_ratio", "closed_loop.nolog_per_tick_ratio", "closed_loop.bare",
           "logging.overhead", "peer.ratio_to_bare", "peer.twin_vs_peer", "afir.single", "afir.batch",
           "batch.loop", "batch.loop_ratio", "batch.bare", "batch.truth"] + [
        f"breakdown.{k}" for k in ("tick", "physics", "read", "write", "controller", "safety", "truth", "state",
                                   "record", "loop")]
    assert set(own) == set(rows), set(own) ^ set(rows)  # every own row, and no plug-in group's (not asked for)
    for key in own:
        row = rows[key]
        assert row["status"] == "ok", row
        assert len(row["values"]) >= 2 and all(v > 0 for v in row["values"]), row
        assert row["min"] <= row["median"] <= row["max"] and row["what"]
        assert _reproduces(row, "closed_loop" if key == "logging.overhead" else key.split(".")[0]), row
    assert rows["closed_loop.log_ratio"]["target"] == [">=", 0.6]
    assert rows["closed_loop.nolog_ratio"]["target"] == [">=", 0.8]
    assert rows["batch.loop_ratio"]["target"] == [">=", 0.8]


def test_bench_json_has_each_plugin_row_with_its_label_unit_target_and_command(capsys, monkeypatch):
    """Every plug-in of the static list, its function replaced by one returning two figures."""
    seen = []

    def benchmark_stand_in(*, quick=False):
        seen.append(quick)
        return {"values": [2.0, 4.0]}

    monkeypatch.setitem(sys.modules, "srarm_stand_in", types.SimpleNamespace(benchmark=benchmark_stand_in))
    monkeypatch.setattr(benchmarks.suite, "PLUGINS",
                        tuple(dataclasses.replace(p, function="srarm_stand_in:benchmark") for p in PLUGINS))
    groups = [p.group for p in PLUGINS]
    assert main(["bench", "--quick", "--json", "--repeats", "2", "--only", ",".join(groups)]) == 0
    rows = {r["key"]: r for r in json.loads(capsys.readouterr().out)["rows"]}
    assert seen == [True] * len(PLUGINS) and set(rows) == set(groups)
    for p in PLUGINS:
        row = rows[p.group]
        assert (row["status"], row["label"], row["unit"]) == ("ok", p.label, p.unit), row
        assert (row["values"], row["median"], row["min"], row["max"]) == ([2.0, 4.0], 3.0, 2.0, 4.0), row
        assert row["target"] == (list(p.target) if p.target else None), row
        assert row["target_met"] == (None if p.target is None else (3.0 >= p.target[1] if p.target[0] == ">="
                                                                      else 3.0 <= p.target[1])), row
        assert _reproduces(row, p.group), row


def test_bench_table_only_some_groups(capsys):
    # afir and clock: the two cheapest groups (1 s of clock; a quick calibration is interleaved pairs)
    assert main(["bench", "--quick", "--only", "afir,clock", "--repeats", "2"]) == 0
    out = capsys.readouterr().out
    assert "AFIR step, single copy" in out and "µs" in out
    assert "closed loop" not in out and "calibration" not in out and set(GROUPS) >= {"afir", "clock"}


def test_bench_bad_group_is_one_line_error(capsys):
    assert main(["bench", "--quick", "--only", "renderr"]) == 2
    err = capsys.readouterr().err
    assert "did you mean 'render'" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("flag", ["--help"])
def test_bench_help_explains_options(capsys, flag):
    with pytest.raises(SystemExit):
        main(["bench", flag])
    out = capsys.readouterr().out
    for option in ("--quick", "--json", "--only", "--preset", "--repeats", "--batch", "--threads"):
        assert option in out
