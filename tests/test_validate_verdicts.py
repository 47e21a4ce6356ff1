"""Verdicts: the thesis controller passes on its plant, a bad one fails with the failing checks named."""

from __future__ import annotations

import json

import pytest

from srarm_twin.validate.interlock import InterlockError, config_hash, params_hash, require_validation
from srarm_twin.validate import ValidationConfig, validate, write_outputs
from srarm_twin.validate.sweep import InlineExecutor


@pytest.fixture(scope="module")
def thesis_square(tmp_path_factory):
    """AFIR with the thesis defaults on thesis-square: the thesis's square wave, 8 variants × 60 s.

    60 s, not less: the weights adapt for the first 40 s (the thesis scores "after 40 s"), so a
    shorter sweep would judge the adaptation, not the converged loop. Inline: a process pool gives
    the same numbers (test_validate_executors) and costs each worker its own start.
    """
    config = ValidationConfig(params="thesis-square", suite=("square",), variants=8, seed=0, sweep_duration=60.0,
                              command_line="test")
    result = validate(config, executor=InlineExecutor())
    out = tmp_path_factory.mktemp("val")
    return result, write_outputs(result, out), out


@pytest.mark.slow
def test_thesis_controller_passes_on_the_thesis_square_plant(thesis_square):
    result, _, _ = thesis_square
    assert result.passed, result.failed
    checks = {c.key: c for c in result.checks}
    # the thesis's own figures: steady state near 1 % of full scale, within the 1.5 % threshold
    assert 0.05 < checks["nominal/square/steady_state"].value <= 0.15
    assert checks["sweep/square/steady_state"].variants == 8
    # every check names its worst variant and that variant's drawn parameters
    sweep_ss = checks["sweep/square/steady_state"]
    assert sweep_ss.worst_variant in range(8) and "link.mass" in sweep_ss.worst_values
    assert checks["nominal/square/phase_margin"].value > 30


@pytest.mark.slow
def test_outputs_hold_every_check_and_the_hashes(thesis_square):
    result, paths, out = thesis_square
    record = json.loads(paths["json"].read_text())
    assert record["passed"] is True and record["failed"] == []
    assert record["hashes"]["controller_config"] == config_hash(result.controller_toml)
    assert record["hashes"]["params"] == params_hash(result.params.to_toml())
    assert record["seed"] == 0 and record["variants"] == 8
    assert "link.mass" in record["spreads"] and record["spreads"]["loop.delay"]["values"] == [0, 1, 2]
    assert {"mujoco", "numpy", "scipy", "python"} <= set(record["versions"])
    names = {c["name"] for c in record["checks"]}
    assert {"command_range", "slew", "soft_limits", "hard_stops", "steady_state", "settling", "oscillation",
            "divergence", "stability", "gain_margin", "phase_margin"} <= names
    for c in record["checks"]:
        assert {"value", "threshold", "passed", "worst"} <= set(c)
    assert record["scopes"]["nominal/square"]["margins"]["angle_rad"] == pytest.approx(-1.2566, abs=1e-3)
    for png in ("envelopes.png", "worst.png", "nominal.png", "margins.png"):
        assert (out / png).stat().st_size > 10_000
    md = paths["report"].read_text()
    assert "**PASSED**" in md and "## Robustness set" in md and "![envelopes.png](envelopes.png)" in md
    # the interlock reads it (digest and code intact) and refuses it only for its 8 variants
    with pytest.raises(InterlockError, match="swept 8 variants; hardware needs at least 64"):
        require_validation(paths["json"], controller_name=result.controller_name, rate_hz=1000.0,
                           controller_config_toml=result.controller_toml, params_toml=result.params.to_toml())


def test_an_oscillating_afir_fails_with_the_failing_checks_named():
    """step_size 0.05 (50x the thesis's): the leakage equilibrium puts the weights near 100 each, a
    loop gain the slew-limited arm cannot follow; it rings at ~0.6 Hz and its linearisation is
    unstable."""
    config = ValidationConfig(params="thesis-square", controller="afir", controller_config={"step_size": 0.05},
                              suite=("square",), duration=20.0, variants=2, sweep_duration=12.0, command_line="test")
    result = validate(config, executor=InlineExecutor())
    assert not result.passed
    failed = set(result.failed)
    for key in ("nominal/square/oscillation", "nominal/square/stability", "nominal/square/gain_margin",
                "nominal/square/steady_state", "sweep/square/oscillation", "sweep/square/stability"):
        assert key in failed, sorted(failed)
    assert "nominal/square/slew" not in failed and "nominal/square/command_range" not in failed
    osc = next(c for c in result.checks if c.key == "nominal/square/oscillation")
    assert osc.value > 0.5 and "Hz" in osc.detail
    stab = next(c for c in result.checks if c.key == "nominal/square/stability")
    assert stab.value > 1.0  # a closed-loop pole outside the unit circle


def test_a_pid_with_far_too_much_gain_fails():
    config = ValidationConfig(params="thesis-square", controller="pid", controller_config={"kp": 300.0},
                              suite=("square",), duration=20.0, variants=0, command_line="test")
    result = validate(config, executor=InlineExecutor())
    failed = set(result.failed)
    assert {"nominal/square/oscillation", "nominal/square/steady_state", "nominal/square/phase_margin"} <= failed


def test_thesis_sine_tracks_but_its_phase_margin_is_thin():
    """On thesis-sine (λ1 = 1.7) the converged weights (~2 each, loop gain ~20 V/V) leave the loop
    lightly damped: the thesis's sine is tracked well within 0.15 V RMS, but the phase margin is
    about 10° — and the same controller on the same plant with the square wave rings in a
    ~0.65 Hz limit cycle. The validation says so rather than pass it."""
    config = ValidationConfig(params="thesis-sine", suite=("sine", "square"), duration=60.0, variants=0,
                              command_line="test")
    result = validate(config, executor=InlineExecutor())
    checks = {c.key: c for c in result.checks}
    assert checks["nominal/sine/rms_last40"].passed and checks["nominal/sine/rms_last40"].value < 0.15
    assert not checks["nominal/sine/phase_margin"].passed
    assert 8 < checks["nominal/sine/phase_margin"].value < 12
    assert checks["nominal/sine/stability"].passed and checks["nominal/sine/gain_margin"].passed
    for name in ("oscillation", "steady_state"):
        assert not checks[f"nominal/square/{name}"].passed
    assert "Hz" in checks["nominal/square/oscillation"].detail
