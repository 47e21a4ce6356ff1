"""Binned plot series fed in parts: every series gets the same bins as numpy's min/max over the
whole run, also when the last part lacks one (a last chunk with no /srarm/controller message,
as a 10 000-tick run's log ends), and a 10 s run's figures are drawn."""

from __future__ import annotations

import numpy as np

from srarm_twin.experiments.experiment import RunConfig, run_experiment
from srarm_twin.logs.plots import MAX_POINTS, PlotSeries


def test_bins_match_numpy_when_a_part_lacks_a_series() -> None:
    rng = np.random.default_rng(0)
    n, width = 10_000, 3                                  # 10 000 = 3 · 3333 + 1: one sample left over
    t, w = np.arange(n) * 1e-3, rng.standard_normal((n, 4))
    env = PlotSeries(width * MAX_POINTS)  # bins of `width` ticks
    for lo in range(0, n, 1000):
        env.add_series({"t": t[lo:lo + 1000], "w": w[lo:lo + 1000]})
    env.add_series({"t": t[:0]})                                 # the last part: no weights in it
    got = env.result()
    starts = np.arange(0, n, width)
    assert np.array_equal(got["t"], t[starts])
    assert np.array_equal(got["w"][0], np.minimum.reduceat(w, starts, axis=0))
    assert np.array_equal(got["w"][1], np.maximum.reduceat(w, starts, axis=0))


def test_a_ten_second_run_draws_its_figures(tmp_path) -> None:
    out = run_experiment(RunConfig(scenario="step", params="lab-arm", duration=10.0, out=tmp_path))
    assert {p.name for p in out.plots} >= {"tracking.png", "weights.png", "overview.png"}
