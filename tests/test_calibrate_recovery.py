"""Parameter recovery: the twin's own closed-loop runs (12-bit sensor with noise) calibrated from a
wrong start recover every identifiable parameter within 2 %, and flag those the data cannot
separate (gain, resistance and inertia without a current measurement) instead of reporting them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from benchmarks.calibrate import twin_recordings
from srarm_twin.fit.calibrate import CalibrationConfig, calibrate, parse_fit, set_values, write_calibration
from srarm_twin.core.params import TwinParams, load_params


def _base() -> TwinParams:
    # a 14-bit sensor (0.22 mrad) with 1.6 mrad rms noise; the rig's own 10-bit pot is in test_calibrate_real
    return load_params("gkeiel-servo").with_values({"daq.adc_bits": 14, "motor.rotor_inertia": 3e-5})


def test_unseparable_motor_constants_are_reported_not_fitted(tmp_path) -> None:
    # no friction, no viscous loss: J q'' = (r K g / R) u - (r K)^2 / R q', so only g and R·J show
    true = _base().with_values({"joint.frictionloss": 0.0, "amplifier.gain": 1.0, "motor.resistance": 5.0,
                                "amplifier.delay": 0.01, "sensor.noise": 0.0005})
    recs = twin_recordings(true, [6.0, 6.0], seed=3)
    start = true.with_values({"amplifier.gain": 1.3, "motor.resistance": 6.5, "motor.rotor_inertia": 2e-5,
                              "amplifier.delay": 0.0, "sensor.noise": 0.0})
    fit = parse_fit("amplifier.gain=0.2:5,motor.resistance,motor.rotor_inertia,amplifier.delay=0:0.03", start)
    res = calibrate(recs, start, fit, CalibrationConfig(mode="replay"))
    for name in ("amplifier.gain", "amplifier.delay"):
        assert res.values[name] == pytest.approx(true.value(name), rel=0.02), name
        assert res.identifiable[name], name
    for name in ("motor.resistance", "motor.rotor_inertia"):
        assert not res.identifiable[name], name
        ci = res.intervals[name]
        assert not math.isfinite(ci) or ci > 0.5 * res.values[name], (name, ci)
    assert ["motor.resistance", "motor.rotor_inertia"] in res.not_separable
    # what the data do fix: the mechanical time constant ~ R·J
    j = lambda p: p.link.inertia_hinge + p.gear.ratio**2 * p.motor.rotor_inertia  # noqa: E731
    got = res.params
    assert got.motor.resistance * j(got) == pytest.approx(true.motor.resistance * j(true), rel=0.02)
    assert all(r["fit_after"] > r["fit_before"] and r["fit_after"] > 95 for r in res.recordings)
    paths = write_calibration(res, tmp_path / "cal.toml")
    report = (tmp_path / "cal.report" / "report.md").read_text()
    assert "Not separable" in report and "motor.resistance, motor.rotor_inertia" in report
    cal = load_params(tmp_path / "cal.toml")
    assert cal.amplifier.gain == pytest.approx(res.values["amplifier.gain"])
    assert "NOT identifiable" in cal.sources["motor.resistance"]
    assert any(p.suffix == ".png" for p in paths)


def test_friction_and_direction_asymmetry_are_recovered() -> None:
    true = _base().with_values({"joint.frictionloss": 0.8, "joint.damping": 1.2, "amplifier.gain": 1.0,
                                "amplifier.gain_negative": 0.8, "amplifier.delay": 0.01, "sensor.noise": 0.0005})
    recs = twin_recordings(true, [6.0, 6.0], seed=5)
    start = true.with_values({"joint.frictionloss": 1.1, "joint.damping": 0.8, "amplifier.gain": 1.25,
                              "amplifier.gain_negative": 1.2, "amplifier.delay": 0.0, "sensor.noise": 0.0})
    fit = parse_fit("amplifier.gain=0.2:5,amplifier.gain_negative=0.2:5,joint.frictionloss=0.05:5,"
                    "joint.damping=0.01:3,amplifier.delay=0:0.03", start)
    res = calibrate(recs, start, fit, CalibrationConfig(mode="replay"))
    for f in fit:
        assert res.values[f.name] == pytest.approx(true.value(f.name), rel=0.02), f.name
        assert res.identifiable[f.name], f.name
        assert res.intervals[f.name] < 0.05 * res.values[f.name]
        assert abs(res.values[f.name] - true.value(f.name)) < 1.5 * res.intervals[f.name]  # the interval is honest
    assert not res.not_separable


def test_set_values_writes_lugre_elements() -> None:
    p = _base().with_values({"motor.lugre": (100.0, 0.0, 0.004, 0.008, 2.0)})
    q = set_values(p, {"motor.lugre.static": 0.01, "amplifier.gain": 2.0})
    assert q.motor.lugre == (100.0, 0.0, 0.004, 0.01, 2.0) and q.amplifier.gain == 2.0
    assert parse_fit("motor.lugre.coulomb", p)[0].start == 0.004


def test_stiction_above_coulomb_through_lugre() -> None:
    """LuGre (dcmotor) friction: breakaway needs more drive than keeping the motor turning, which
    joint frictionloss (static = Coulomb) cannot show; both come from MuJoCo's own features."""
    from srarm_twin.fit.playback import replay

    t = np.arange(0, 8, 0.002)
    u = np.interp(t, [0, 4, 8], [0.0, 2.0, 0.0])   # a slow ramp up and back down, V

    def thresholds(p: TwinParams) -> tuple[float, float]:
        moving = np.abs(np.gradient(replay([p], t, u, q0=0.0)[0], t)) > 0.005
        first, last = np.flatnonzero(moving)[[0, -1]]
        return u[first], u[last]

    base = _base().with_values({"sim.timestep": 5e-4, "joint.frictionloss": 0.0})
    up, down = thresholds(base.with_values({"motor.lugre": (100.0, 0.0, 0.004, 0.008, 2.0)}))
    assert up > 1.6 * down                 # stiction: it breaks away late and keeps going to a lower drive
    coulomb_up, coulomb_down = thresholds(base.with_values({"joint.frictionloss": 0.4}))
    assert coulomb_up < 1.2 * coulomb_down
