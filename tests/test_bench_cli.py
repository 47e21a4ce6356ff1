"""`srarm-twin bench --quick` runs end to end and reports every row (speed is not asserted)."""

from __future__ import annotations

import json

import pytest

from benchmarks.suite import GROUPS
from srarm_twin.cli import main


@pytest.mark.slow  # the whole quick benchmark, every group; two repeats (the fewest a median and a min-max need)
def test_bench_quick_json(capsys):
    assert main(["bench", "--quick", "--json", "--repeats", "2"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["quick"] is True and report["header"]["mujoco"]
    rows = {r["key"]: r for r in report["rows"]}
    own = ["closed_loop.log", "closed_loop.log_ratio", "closed_loop.nolog", "closed_loop.nolog_ratio",
           "closed_loop.log_per_tick_ratio", "closed_loop.nolog_per_tick_ratio", "closed_loop.bare", "logging.overhead", "afir.single", "afir.batch", "batch.loop", "batch.loop_ratio",
           "batch.bare", "batch.truth"] + [f"breakdown.{k}" for k in
                                            ("tick", "physics", "read", "write", "controller", "safety", "truth",
                                             "state", "record", "loop")]
    for key in own:
        row = rows[key]
        assert row["status"] == "ok", row
        assert len(row["values"]) >= 2 and all(v > 0 for v in row["values"]), row
        assert row["min"] <= row["median"] <= row["max"] and row["what"]
        assert row["command"].startswith("srarm-twin bench --json --only ") and "--quick" in row["command"]
    assert rows["closed_loop.log_ratio"]["target"] == [">=", 0.6]
    assert rows["closed_loop.nolog_ratio"]["target"] == [">=", 0.8]
    assert rows["batch.loop_ratio"]["target"] == [">=", 0.8]
    for group in ("render", "validate", "clock", "calibrate"):  # each feature: its rows, or one "not yet"
        mine = [r for k, r in rows.items() if k.split(".")[0] == group]
        assert mine and all(r["status"] in ("ok", "not yet", "error") for r in mine)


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
