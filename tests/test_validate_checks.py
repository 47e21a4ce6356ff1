"""The checks on recorded arrays: each figure against a hand-made run whose answer is known."""

from __future__ import annotations

import math

import numpy as np
import pytest

from srarm_twin import load_params
from srarm_twin.experiments.loop import LoopResult
from srarm_twin.core.scenarios import Scenario, Sine, Square, Step
from srarm_twin.core.metrics import hysteresis_cycles
from srarm_twin.validate.checks import Limits, judge, measure, scored_segments
from srarm_twin.validate.harness import ArrayRecorder, BatchRun
from srarm_twin.validate.spreads import Variant
from srarm_twin.validate.thresholds import ThresholdError, Thresholds, load_thresholds

DT = 1e-3
TH = Thresholds()
LIMITS = Limits(soft=(-2.0, 2.0), hard=(-3.0, 3.0), command_range=10.0, slew=50.0)


def fake_run(r: np.ndarray, e: np.ndarray, *, u: np.ndarray | None = None, q: np.ndarray | None = None,
             completed: bool = True, state: float = 2.0) -> BatchRun:
    """A BatchRun whose measurement is r - e (e: (n, B)), command u, angle q."""
    n, b = e.shape
    rec = ArrayRecorder(n, b)
    rec.y[:] = r[:, None] - e
    rec.u[:] = np.zeros((n, b)) if u is None else u
    rec.raw[:] = rec.u
    rec.q[:] = np.zeros((n, b)) if q is None else q
    rec.state_max["weights"] = np.full(b, state)
    result = LoopResult(n, 0, "completed" if completed else "safety", "" if completed else "tripped", 0.0)
    variants = [Variant(i, load_params("thesis-square"), 0, {"link.mass": 0.2 + i}) for i in range(b)]
    return BatchRun(variants, DT, r, rec, result, None)


def square(duration: float = 100.0) -> tuple[Scenario, np.ndarray]:
    sc = Scenario("square", Square(), duration=duration)
    return sc, sc.reference(np.arange(round(duration / DT)) * DT)


def test_scored_segments_follow_the_thesis_reading():
    sc, r = square(100.0)
    segs = scored_segments(r, sc, DT, TH)
    # the adaptation (first 40 s) is not scored: segments ending at 40, 50, ..., 100 s
    assert [s.end * DT for s in segs] == [40, 50, 60, 70, 80, 90, 100]
    assert [s.start * DT for s in segs] == [30, 40, 50, 60, 70, 80, 90]
    assert segs[0].jump == pytest.approx(-8.0) and segs[1].jump == pytest.approx(8.0)
    # a 10 s run keeps its last 60 %: the step's one segment ends at 10 s
    step = Scenario("step", Step(), duration=10.0)
    rs = step.reference(np.arange(10_000) * DT)
    assert [(s.start * DT, s.end * DT) for s in scored_segments(rs, step, DT, TH)] == [(1.0, 10.0)]


def test_steady_state_settling_and_worst_variant():
    sc, r = square(100.0)
    n = len(r)
    t = np.arange(n) * DT
    since = t - np.floor(t / 10.0) * 10.0  # time since the last jump
    # variant 0 settles fast to 0.05 V; variant 1 slowly (tau 2 s) to 0.2 V
    e0 = 0.05 + 7.95 * np.exp(-since / 0.2)
    e1 = 0.2 + 7.8 * np.exp(-since / 2.0)
    figs = measure(fake_run(r, np.stack([e0, e1], axis=1)), sc, TH, LIMITS)
    ss = figs["steady_state"]
    assert ss.values == pytest.approx([0.05, 0.2 + 7.8 * math.exp(-5.0)], abs=2e-3)
    settle = figs["settling"]
    # band: 5 % of the 8 V jump = 0.4 V; e0 enters at 0.2 ln(7.95/0.35) s
    assert settle.values[0] == pytest.approx(0.2 * math.log(7.95 / 0.35), abs=2e-3)
    assert settle.values[1] == pytest.approx(2.0 * math.log(7.8 / 0.2), abs=2e-3)
    checks = {c.name: c for c in judge(figs, fake_run(r, np.stack([e0, e1], axis=1)).variants, scope="x")}
    assert not checks["steady_state"].passed and checks["steady_state"].worst_variant == 1
    assert checks["steady_state"].worst_values == {"link.mass": 1.2}
    assert checks["steady_state"].failing_variants == 1
    assert not checks["settling"].passed  # 7.3 s > 5 s
    assert checks["rms_last40"].applicable is False  # the square is scored by steady state
    assert checks["oscillation"].passed and checks["oscillation"].value == 0.0


def test_an_oscillation_is_detected_and_noise_is_not():
    sc, r = square(100.0)
    t = np.arange(len(r)) * DT
    quiet = 0.002 * np.random.default_rng(0).standard_normal(len(r))
    ringing = 0.3 * np.sin(2 * np.pi * 0.7 * t)  # a 0.7 Hz limit cycle, 0.3 V
    figs = measure(fake_run(r, np.stack([quiet, ringing], axis=1)), sc, TH, LIMITS)
    osc = figs["oscillation"]
    assert osc.values[0] == 0.0
    assert osc.values[1] == pytest.approx(0.3, rel=0.05)
    hz = float(osc.where[1].split("≈ ")[1].split(" Hz")[0])
    assert hz == pytest.approx(0.7, abs=0.03)


def test_hysteresis_cycles_count_full_cycles():
    t = np.arange(0, 5, DT)
    x = np.stack([np.sin(2 * np.pi * 2 * t), 0.01 * np.sin(2 * np.pi * 2 * t)], axis=1)
    cycles = hysteresis_cycles(x, 0.5)
    assert cycles[0] == pytest.approx(10, abs=0.5)  # 2 Hz for 5 s
    assert cycles[1] == 0  # never beyond the hysteresis


def test_sine_references_are_scored_by_rms_over_the_last_40_percent():
    sc = Scenario("sine", Sine(), duration=100.0)
    r = sc.reference(np.arange(100_000) * DT)
    t = np.arange(100_000) * DT
    e = np.stack([0.1 * np.sin(2 * np.pi * 0.05 * t + 0.3), np.where(t > 60, 0.3, 0.0)], axis=1)
    figs = measure(fake_run(r, e), sc, TH, LIMITS)
    assert figs["rms_last40"].values == pytest.approx([0.1 / math.sqrt(2), 0.3], rel=1e-3)
    assert not figs["steady_state"].applicable and not figs["settling"].applicable
    assert figs["oscillation"].values[0] == 0.0  # the slow tracking error is no oscillation


def test_command_slew_and_angle_limits():
    n = 2000
    r = np.zeros(n)
    e = np.zeros((n, 3))
    u = np.zeros((n, 3))
    u[:, 0] = np.clip(np.arange(n) * 0.05, 0, 10)  # 50 V/s ramp to 10 V: within limits
    u[:, 1] = np.clip(np.arange(n) * 0.1, 0, 10)   # 100 V/s: too fast
    u[100:, 2] = 12.0                               # beyond the DAQ range (and a jump)
    q = np.zeros((n, 3))
    q[:, 1] = np.linspace(0, -2.5, n)  # past the soft limit, short of the stop
    q[:, 2] = np.linspace(0, 3.05, n)  # onto the hard stop
    figs = measure(fake_run(r, e, u=u, q=q), Scenario("step", Step(), duration=2.0), TH, LIMITS)
    assert figs["slew"].passed_each().tolist() == [True, False, False]
    assert figs["slew"].values[1] == pytest.approx(100.0)
    assert figs["command_range"].passed_each().tolist() == [True, True, False]
    assert figs["soft_limits"].values == pytest.approx([0.0, 1.25, 1.525])
    assert figs["hard_stops"].passed_each().tolist() == [True, True, False]


def test_divergence_nonfinite_and_stopped_runs():
    sc, r = square(20.0)
    e = np.zeros((len(r), 2))
    run = fake_run(r, e)
    run.recorder.y[500, 1] = np.nan
    figs = measure(run, sc, TH, LIMITS)
    assert figs["divergence"].passed_each().tolist() == [True, False]
    stopped = measure(fake_run(r, e, completed=False), sc, TH, LIMITS)["divergence"]
    assert not stopped.passed_each().any() and "safety" in stopped.where[0]
    huge = measure(fake_run(r, e, state=1e7), sc, TH, LIMITS)["divergence"]
    assert not huge.passed_each().any()


def test_soft_limits_default_to_ninety_percent_of_the_stops():
    lab = load_params("lab-arm")
    assert Limits.of(lab, TH).soft == pytest.approx((-2.7, 2.7))
    assert Limits.of(load_params("thesis-square"), TH).soft == pytest.approx((-0.9 * math.pi, 0.9 * math.pi))
    assert Limits.of(lab, Thresholds(soft_limits=(-1.0, 2.0))).soft == (-1.0, 2.0)
    assert Limits.of(lab, TH).command_range == 10.0


def test_thresholds_from_toml(tmp_path):
    f = tmp_path / "th.toml"
    f.write_text("steady_state = 0.1\nsoft_limits = [-1.5, 1.5]\n")
    th = load_thresholds(f)
    assert th.steady_state == 0.1 and th.soft_limits == (-1.5, 1.5) and th.slew_limit == 50.0
    f.write_text("steady_sate = 0.1\n")
    with pytest.raises(ThresholdError, match="did you mean 'steady_state'"):
        load_thresholds(f)
    with pytest.raises(ThresholdError, match="soft_limits"):
        Thresholds(soft_limits=(0.5, 1.0))
    with pytest.raises(ThresholdError, match="steady_state"):
        Thresholds(steady_state=-1.0)
