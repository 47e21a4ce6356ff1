"""summary.max_slew: rates from the log's actual times, so a gap of skipped ticks is not a jump."""

from __future__ import annotations

import numpy as np
import pytest

from srarm_twin.logs.reader import load_run
from srarm_twin.logs.runlog import RunLogger
from srarm_twin.core.metrics import max_slew
from srarm_twin.logs.summary import Accumulator


def test_gapless_log_gives_the_per_tick_change_over_the_period():
    u = np.array([0.02, 0.07, 0.04, 0.04])
    t = np.arange(4) * 1e-3 + 12.345  # times in seconds carry float noise; whole ticks count exactly
    assert max_slew(t, u, 1e-3) == np.max(np.abs(np.diff(u, prepend=0.0))) / 1e-3  # 0.05 V in 1 ms


def test_first_sample_is_against_0_V_one_period_before():
    assert max_slew(np.array([5.0]), np.array([-0.3]), 0.01) == pytest.approx(30.0)


def test_a_gap_of_skipped_ticks_spreads_the_change_over_the_gap(tmp_path):
    """A hardware log that skipped ticks 3-6: the 0.5 V step from tick 2 to tick 7 took 5 ms
    (100 V/s), not 1 ms (the 500 V/s of |Δu| / period); the log carries the times."""
    period = 1e-3
    ticks = np.array([0, 1, 2, 7, 8, 9])
    u = np.array([0.01, 0.02, 0.03, 0.53, 0.54, 0.55])
    with RunLogger(tmp_path / "gap.mcap", period=period, writer="inline") as log:
        for k, v in zip(ticks, u):
            log.record(int(k), 0.0, 0.0, float(v), {"error": 0.0}, None)
        log.stopped(10, "completed", "")
    run = load_run(tmp_path / "gap.mcap")
    t = run.time("/srarm/measurement")
    np.testing.assert_array_equal(run.log_times_ns["/srarm/measurement"], ticks * 1_000_000)
    logged_u = run["/srarm/command"]["volts"][:len(ticks)]
    acc = Accumulator(len(t), period=period)
    acc.add(t, np.zeros(len(t)), np.zeros(len(t)), logged_u)
    assert acc.figures().max_slew == pytest.approx(0.5 / 5e-3)  # 100 V/s
    assert np.max(np.abs(np.diff(logged_u, prepend=0.0))) / period == pytest.approx(500.0)  # the old reading


def test_batch_and_bad_times():
    t = np.arange(3) * 0.1
    u = np.array([[0.0, 1.0], [0.5, 1.0], [0.5, 3.0]])
    assert max_slew(t, u, 0.1) == pytest.approx(20.0)  # variant 1: 1 V -> 3 V in 0.1 s
    with pytest.raises(ValueError, match=r"times must increase, got t\[2\]"):
        max_slew(np.array([0.0, 0.1, 0.1]), np.zeros(3), 0.1)
    with pytest.raises(ValueError, match="one time per command"):
        max_slew(np.zeros(2), np.zeros(3), 0.1)
    assert np.isnan(max_slew(np.zeros(0), np.zeros(0), 0.1))
