"""Results pinned before the one-plant/one-loop refactor (issue 13): the same runs must give the
same numbers after it. Every literal below was measured on commit c9beb54 (main before the
refactor) with this file's own code; a change in any of them is a change in behaviour.

- `srarm-twin thesis`'s chapter-5 runs (thesis-square, thesis-sine), shortened to 8 s: sha256 of
  the logged measurement and command volts (bit for bit) and the summary's headline figures.
- The development rigs' compare fits (gkeiel DC servo rerun and windows, DFKI pendulum windows)
  on the start presets; skipped where ../shared is absent.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from srarm_twin.fit.compare import CompareConfig, compare
from srarm_twin.experiments.experiment import RunConfig, run_experiment
from srarm_twin.core.params import load_params
from srarm_twin.logs.reader import load_run
from srarm_twin.fit.recording import load_recording

# measured on c9beb54: (sha256 of measurement+command volts, rms_error, rms_error_last40,
# max_abs_command, max_slew)
THESIS_RUNS = {
    ("square", "thesis-square"): ("6b8ad9629354ace6c17989e20ccca1c8b07e5b8695541225b2327e19242bffb4",
                                  1.3287823768099225, 0.31675563855975586, 4.355939624034598, 50.00000000000004),
    ("sine", "thesis-sine"): ("179c166a55a2dc6a34829c5c33be89f704e89e0d9233603d721a9b1ab0712dea",
                              0.5100214520903252, 0.3217648000986799, 2.363638097529189, 3.5571831512993324),
}

# measured on c9beb54: angle (fit %, RMSE rad) of the start preset
GKEIEL_FITS = {
    ("dc_motor_position_control_pr/data.csv", "rerun"): (97.69587944664609, 0.025659593955411536),
    ("dc_motor_position_control_pr/data.csv", "windows"): (93.95932873166235, 0.06727129435048126),
    ("dc_motor_position_control_repetitive/data.csv", "rerun"): (96.50545532046581, 0.03903341522412086),
    ("dc_motor_position_control_repetitive/data.csv", "windows"): (94.21231579188694, 0.06464735798183535),
}
DFKI_FIT = ("control_method_pd/system_identification/data_measured.csv", 90.50486587706719, 0.13171901059924462)

GKEIEL_MAP = "examples/mappings/gkeiel_dc_servo.toml"
DFKI_MAP = "examples/mappings/dfki_simple_pendulum.toml"


def _digest(run) -> str:
    h = hashlib.sha256()
    for topic in ("/srarm/measurement", "/srarm/command"):
        h.update(np.ascontiguousarray(run[topic]["volts"], dtype="<f8").tobytes())
    return h.hexdigest()


@pytest.mark.parametrize("scenario,preset", sorted(THESIS_RUNS))
def test_thesis_runs_unchanged(tmp_path: Path, scenario: str, preset: str) -> None:
    outcome = run_experiment(RunConfig(scenario=scenario, params=preset, duration=8.0, seed=0, plots=False,
                                       out=tmp_path, command_line=""))
    digest, rms, rms40, umax, slew = THESIS_RUNS[(scenario, preset)]
    s = outcome.summary
    # the logged run bit for bit; its figures to the last bits (the summary is now summed
    # chunk by chunk from the log, so a sum of squares may round differently in its last bit)
    assert _digest(load_run(outcome.log_path)) == digest
    assert (s["max_abs_command"], s["max_slew"]) == (umax, slew)
    assert (s["rms_error"], s["rms_error_last40"]) == pytest.approx((rms, rms40), rel=1e-13, abs=0)


@pytest.mark.parametrize("name,mode", sorted(GKEIEL_FITS))
def test_gkeiel_compare_fits_unchanged(shared_data: Path, name: str, mode: str) -> None:
    rec = load_recording(shared_data / "gkeiel_dc_servo" / name, GKEIEL_MAP)
    m = compare(rec, load_params("gkeiel-servo"), CompareConfig(mode=mode)).metrics["angle"]
    fit, rmse = GKEIEL_FITS[(name, mode)]
    assert m.fit == pytest.approx(fit, abs=1e-9)
    assert m.rmse == pytest.approx(rmse, rel=1e-9)


def test_dfki_compare_fit_unchanged(shared_data: Path) -> None:
    name, fit, rmse = DFKI_FIT
    rec = load_recording(shared_data / "dfki_simple_pendulum" / "results" / name, DFKI_MAP)
    m = compare(rec, load_params("dfki-pendulum"), CompareConfig(mode="windows", window=0.3)).metrics["angle"]
    assert m.fit == pytest.approx(fit, abs=1e-9)
    assert m.rmse == pytest.approx(rmse, rel=1e-9)
