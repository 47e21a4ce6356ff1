"""A run's figures fed a chunk at a time equal the figures of the whole arrays (computed here
directly with numpy), and the plots' bins keep each bin's extremes (a one-tick spike shows)."""

from __future__ import annotations

import numpy as np
import pytest

from srarm_twin.logs.plots import MAX_POINTS, PlotSeries
from srarm_twin.logs.summary import Accumulator

PERIOD = 1e-3


def _parts(n: int, rng) -> list[slice]:
    cuts = np.sort(rng.choice(np.arange(1, n), size=12, replace=False))
    edges = [0, *cuts.tolist(), n]
    return [slice(a, b) for a, b in zip(edges[:-1], edges[1:])]


def test_chunked_figures_equal_the_whole_run():
    rng = np.random.default_rng(3)
    n = 20_000
    t = np.arange(n) * PERIOD
    r = np.where((t // 2.0) % 2 == 0, 4.0, -4.0)
    y = r + rng.normal(scale=0.3, size=n)
    u = np.clip(np.cumsum(rng.normal(scale=0.01, size=n)), -10, 10)
    w = rng.normal(size=(n, 10))
    ends = np.arange(2.0, 20.0 + 1e-12, 2.0)
    acc = Accumulator(n, period=PERIOD, segment_ends=ends)
    for part in _parts(n, rng):
        acc.add(t[part], r[part], y[part], u[part], w[part])
    s = dict(acc.figures())
    e = r - y
    tail = e[int(0.6 * n):]
    assert s["ticks"] == n and s["duration"] == n * PERIOD
    assert s["rms_error"] == pytest.approx(np.sqrt(np.mean(e**2)), rel=1e-14)
    assert s["rms_error_last40"] == pytest.approx(np.sqrt(np.mean(tail**2)), rel=1e-14)
    assert s["max_abs_error"] == np.max(np.abs(e)) and s["max_abs_error_last40"] == np.max(np.abs(tail))
    assert s["max_abs_command"] == np.max(np.abs(u))
    assert s["max_slew"] == np.max(np.abs(np.diff(u, prepend=0.0))) / PERIOD
    expected = [np.mean(e[(t < end - 1e-9) & (t >= end - 0.1 - 1e-9)]) for end in ends]
    assert [x["error"] for x in s["steady_state"]] == expected  # each window averaged whole
    assert s["max_abs_steady_state"] == max(np.abs(expected))
    assert s["max_abs_steady_state_late"] == max(np.abs(expected)[ends > 0.4 * n * PERIOD])  # ends after 8 s
    assert s["final_weights"] == w[-1].tolist()
    one = Accumulator(n, period=PERIOD, segment_ends=ends)
    one.add(t, r, y, u, w)  # the whole run as one part
    whole = dict(one.figures())
    assert whole["rms_error"] == np.sqrt(np.mean(e**2))  # one part: numpy's figure exactly
    assert {k: v for k, v in whole.items() if "rms" not in k} == {k: v for k, v in s.items() if "rms" not in k}


@pytest.mark.parametrize("width", [1, 100])
def test_plot_bins_keep_each_bins_extremes(width):
    rng = np.random.default_rng(5)
    n = 12_345
    t = np.arange(n) * PERIOD
    v = rng.normal(size=n)
    v[7_777] = 50.0  # a one-tick spike
    w = rng.normal(size=(n, 3))
    env = PlotSeries(width * MAX_POINTS)  # bins of `width` ticks
    for part in _parts(n, rng):
        env.add_series({"t": t[part], "v": v[part], "w": w[part]})
    out = env.result()
    if width == 1:
        assert out["t"].tobytes() == t.tobytes() and out["v"].tobytes() == v.tobytes()
        return
    starts = range(0, n, width)
    np.testing.assert_array_equal(out["t"], t[::width])
    np.testing.assert_array_equal(out["v"][0], [v[k:k + width].min() for k in starts])
    np.testing.assert_array_equal(out["v"][1], [v[k:k + width].max() for k in starts])
    np.testing.assert_array_equal(out["w"][1], [w[k:k + width].max(axis=0) for k in starts])
    assert out["v"][1].max() == 50.0
