"""`compare` of a twin run against itself: 100 % fit and zero lag in every mode; with a 5 ms
input delay the lag found is 5 ms; the run log's own controller and parameters are used."""

from __future__ import annotations

import json

import numpy as np
import pytest

from srarm_twin.cli import main
from srarm_twin.fit.compare import CompareConfig, compare, recording_params
from srarm_twin.experiments.experiment import RunConfig, run_experiment
from srarm_twin.fit.recording import load_recording


@pytest.fixture(scope="module")
def twin_run(tmp_path_factory):
    """A 12 s square-wave run (one switch at 10 s) of AFIR on lab-arm (sensor noise, 12-bit converters)."""
    out = tmp_path_factory.mktemp("self")
    outcome = run_experiment(RunConfig(scenario="square", params="lab-arm", duration=12.0, out=out / "run",
                                       plots=False))
    return outcome.log_path


def test_rerun_of_a_twin_run_is_the_run_itself(twin_run) -> None:
    rec = load_recording(twin_run)
    params = recording_params(rec)
    assert params is not None and params.name == "lab-arm"
    result = compare(rec, params, CompareConfig(mode="rerun"))
    assert result.info["controller"] == "afir"          # from the log's metadata
    for name in ("angle", "command"):
        m = result.metrics[name]
        assert m.fit == pytest.approx(100.0, abs=1e-6), name
        assert m.lag == pytest.approx(0.0, abs=1e-6), name
        assert m.max_error < 1e-9


@pytest.mark.parametrize("mode", ["replay", "windows"])
def test_open_loop_replays_of_a_twin_run_fit_it(twin_run, mode) -> None:
    rec = load_recording(twin_run)
    result = compare(rec, recording_params(rec), CompareConfig(mode=mode))
    m = result.metrics["angle"]
    # the replay starts from the measured (noisy, 12-bit) angle, the windows from smoothed states
    assert m.fit > (99.9 if mode == "replay" else 99.0)
    assert abs(m.lag) < 1e-3


def test_a_5_ms_input_delay_is_found_as_5_ms_of_lag(twin_run) -> None:
    rec = load_recording(twin_run)
    params = recording_params(rec)
    late = compare(rec, params, CompareConfig(mode="replay", delay=0.005))
    assert late.metrics["angle"].lag == pytest.approx(0.005, abs=2e-4)
    assert late.info["delay"] == 0.005


def test_the_same_run_shifted_by_5_ms_lags_by_5_ms(twin_run) -> None:
    from srarm_twin.core.metrics import signal_metrics

    rec = load_recording(twin_run)
    result = compare(rec, recording_params(rec), CompareConfig(mode="rerun"))
    t = result.time
    shifted = np.interp(t - 0.005, t, result.twin["angle"])
    assert signal_metrics(t, result.real["angle"], shifted).lag == pytest.approx(0.005, abs=1e-4)


def test_compare_cli_writes_json_and_plot(twin_run, tmp_path, capsys) -> None:
    assert main(["compare", str(twin_run), "--out", str(tmp_path / "cmp")]) == 0
    report = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    assert report["mode"] == "rerun" and report["metrics"]["angle"]["fit"] == pytest.approx(100.0, abs=1e-6)
    assert report["steps"] and {"rise_time", "overshoot", "settling_time", "steady_state_error"} <= set(
        report["steps"][0]["real"])
    assert report["steps"][0]["real"] == pytest.approx(report["steps"][0]["twin"])
    assert (tmp_path / "cmp" / "compare.png").stat().st_size > 10_000
    assert "angle    fit 100.00 %" in capsys.readouterr().out


def test_a_different_twin_fits_less(twin_run) -> None:
    rec = load_recording(twin_run)
    heavier = recording_params(rec).with_values({"link.mass": 0.4, "amplifier.gain": 0.8})
    assert compare(rec, heavier, CompareConfig(mode="replay")).metrics["angle"].fit < 99.0
