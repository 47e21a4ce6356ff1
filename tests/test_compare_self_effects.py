"""A twin run compared with itself in every mode fits >= 99.9 % with zero lag, also with a
sensor offset, an input delay or gear backlash (issue 13: with sensor.offset = 0.2 the twin's
angle was reported with the offset removed while the recording kept it)."""

from __future__ import annotations

import pytest

from srarm_twin.fit.compare import MODES, CompareConfig, compare, recording_params
from srarm_twin.experiments.experiment import RunConfig, run_experiment
from srarm_twin.core.params import load_params
from srarm_twin.fit.recording import load_recording

EFFECTS = {
    "offset": {"sensor.offset": 0.2},
    "delay": {"amplifier.delay": 0.0035},
    "backlash": {"gear.backlash": 0.02},
}


@pytest.fixture(scope="module", params=sorted(EFFECTS))
def run_log(request, tmp_path_factory):
    out = tmp_path_factory.mktemp(request.param)
    params = load_params("thesis-square").with_values(EFFECTS[request.param])
    (out / "params.toml").write_text(params.to_toml())
    outcome = run_experiment(RunConfig(scenario="square", params=str(out / "params.toml"), duration=6.0, seed=0,
                                       plots=False, out=out / "run", command_line=""))
    return request.param, outcome.log_path


@pytest.mark.parametrize("mode", MODES)
def test_self_compare_fits_with_zero_lag(run_log, mode) -> None:
    effect, path = run_log
    rec = load_recording(path)
    params = recording_params(rec)
    assert all(params.value(k) == v for k, v in EFFECTS[effect].items())
    result = compare(rec, params, CompareConfig(mode=mode))
    # windows restart from a smoothed state with the gear's play at its best-fitting contact: a
    # residual of ~1e-3 rad leaves a sub-sample lag estimate there (measured 2.4e-5 s)
    lag_tol = 1e-4 if (effect, mode) == ("backlash", "windows") else 1e-9  # s; one sample is 1e-3 s
    for name, m in result.metrics.items():
        assert m.fit >= 99.9, (effect, mode, name, m.fit)
        assert abs(m.lag) < lag_tol, (effect, mode, name, m.lag)
