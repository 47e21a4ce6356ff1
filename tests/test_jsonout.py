"""The one JSON writer (srarm_twin.core.jsonout): strict JSON from every result file, inf written one way.

The rule is checked against the standard library's strict parser (a NaN or Infinity token is a
failure) and against values built here; each writer is run for real and its file parsed."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from srarm_twin.cli import main
from srarm_twin.core.jsonout import JsonRecord, dumps, json_number, json_ready, write_json
from srarm_twin.experiments.experiment import RunConfig, run_experiment


def strict_loads(text: str):
    """json.loads that refuses the NaN / Infinity / -Infinity tokens the standard library allows."""
    def refuse(token: str):
        raise ValueError(f"non-strict JSON token {token}")
    return json.loads(text, parse_constant=refuse)


def non_finite_paths(value, path=""):
    """Where a parsed document holds the writer's marks: {path: "inf" | "-inf" | None}."""
    if isinstance(value, dict):
        return {k: v for key, x in value.items() for k, v in non_finite_paths(x, f"{path}/{key}").items()}
    if isinstance(value, list):
        return {k: v for i, x in enumerate(value) for k, v in non_finite_paths(x, f"{path}[{i}]").items()}
    return {path: value} if value in ("inf", "-inf") or value is None else {}


@dataclasses.dataclass(frozen=True)
class _Fields:
    a: float
    where: Path


@dataclasses.dataclass(frozen=True)
class _Own:
    def to_dict(self):
        return {"own": np.float32(-np.inf)}


def test_the_rule_for_each_kind() -> None:
    doc = {"nan": math.nan, "inf": math.inf, "-inf": -math.inf, "f32": np.float32(np.inf), "i64": np.int64(7),
           "b": np.bool_(True), "arr": np.array([[1.5, np.nan], [np.inf, -np.inf]]), "t": (1, 2.5),
           "path": Path("runs/a"), "dc": _Fields(np.nan, Path("x")), "own": _Own(), 3: "key"}
    text = dumps(doc)
    assert "NaN" not in text and "Infinity" not in text
    assert strict_loads(text) == {
        "nan": None, "inf": "inf", "-inf": "-inf", "f32": "inf", "i64": 7, "b": True,
        "arr": [[1.5, None], ["inf", "-inf"]], "t": [1, 2.5], "path": "runs/a",
        "dc": {"a": None, "where": "x"}, "own": {"own": "-inf"}, "3": "key"}
    assert [json_number(x) for x in (0.25, math.nan, math.inf, -math.inf)] == [0.25, None, "inf", "-inf"]
    assert type(json_ready(np.float64(0.1))) is float and json_ready(np.float64(0.1)) == 0.1


def test_a_record_reads_as_the_object_it_writes(tmp_path: Path) -> None:
    @dataclasses.dataclass(frozen=True)
    class Rec(JsonRecord):
        spread: float
        inner: _Fields
        missing: float | None = None

    rec = Rec(math.inf, _Fields(1.0, Path("p")))
    assert dict(rec) == {"spread": math.inf, "inner": {"a": 1.0, "where": Path("p")}}   # Python values
    assert "missing" not in rec and rec["inner"]["a"] == 1.0 and rec.spread == math.inf
    assert strict_loads(write_json(tmp_path / "r.json", rec).read_text()) == {"spread": "inf",
                                                                            "inner": {"a": 1.0, "where": "p"}}


def test_summary_json_is_strict_and_writes_inf_and_nan_the_one_way(tmp_path: Path, monkeypatch) -> None:
    """A run whose figures hold NaN and inf (here forced: an empty tail, a zero weight mean)."""
    from srarm_twin.logs import summary as summary_module

    real = summary_module.Accumulator.figures

    def figures(self, *args, **kwargs):
        return dataclasses.replace(real(self, *args, **kwargs), rms_error_last40=math.nan, weight_mean=0.0,
                                   weight_spread=math.inf)

    monkeypatch.setattr(summary_module.Accumulator, "figures", figures)
    out = run_experiment(RunConfig(scenario="step", params="lab-arm", duration=0.2, seed=0, out=tmp_path,
                                   plots=False, command_line="test"))
    doc = strict_loads((tmp_path / "summary.json").read_text())
    assert doc["weight_spread"] == "inf" and doc["rms_error_last40"] is None
    assert doc["stop"]["reason"] == "completed" and doc["ticks"] == out.summary.figures.ticks == 200
    assert doc == json_ready(out.summary)   # the file is the typed summary, by the one rule
    assert out.summary["weight_spread"] == math.inf   # the record reads as Python values


def test_validation_json_is_strict_and_its_digest_verifies(tmp_path: Path, capsys) -> None:
    from srarm_twin.validate.interlock import record_digest

    main(["validate", "--preset", "lab-arm", "--suite", "none", "--variants", "0", "--workers", "1", "--no-plots",
          "--out", str(tmp_path / "v")])
    capsys.readouterr()
    record = strict_loads((tmp_path / "v" / "validation.json").read_text())
    assert record["digest"] == record_digest(record)
    assert all(v in ("inf", "-inf", None) for v in non_finite_paths(record).values())


def test_hw_lateness_json_is_strict(capsys) -> None:
    assert main(["hw", "lateness", "--seconds", "0.05", "--json"]) == 0
    doc = strict_loads(capsys.readouterr().out)
    assert doc["ticks"] > 0 and "missed" in doc


@pytest.mark.parametrize("writer", ["compare", "calibrate"])
def test_compare_and_calibration_files_are_strict(tmp_path: Path, writer: str, capsys) -> None:
    """compare.json of a twin run compared with itself, and a calibration's report.json of it."""
    run_experiment(RunConfig(scenario="step", params="lab-arm", duration=1.0, seed=0, out=tmp_path / "run",
                             plots=False, command_line="test"))
    log = str(tmp_path / "run" / "run.mcap")
    if writer == "compare":
        assert main(["compare", log, "--mode", "replay", "--no-plots", "--out", str(tmp_path / "c")]) == 0
        doc = strict_loads((tmp_path / "c" / "compare.json").read_text())
        assert doc["mode"] == "replay" and doc["samples"] == 1000 and "fit" in doc["metrics"]["angle"]
    else:
        assert main(["calibrate", log, "--preset", "lab-arm", "--fit", "amplifier.gain", "--mode", "replay",
                     "--starts", "1", "--max-iters", "3", "--global-samples", "4", "--no-plots",
                     "--out", str(tmp_path / "cal.toml")]) == 0
        doc = strict_loads((tmp_path / "cal.report" / "report.json").read_text())
        assert any(p["name"] == "amplifier.gain" for p in doc["parameters"])
    capsys.readouterr()
