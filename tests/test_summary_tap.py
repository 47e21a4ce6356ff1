"""A run's figures taken from the chunks its logger wrote (`ChunkTap`, the log not read back)
equal those of the log read back chunk by chunk (`summarize_log` without a tap): a completed
run, and one stopped in the middle of a chunk (fewer ticks, so another last 40 % and other
segment ends than planned)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from srarm_twin.experiments.experiment import RunConfig, prepare, run_experiment, summarize_log
from srarm_twin.logs import summary


def _from_log(config: RunConfig, log: Path):
    return summarize_log(log, prepare(config), title="", plots=False)[0]


def test_a_completed_runs_figures_equal_the_logs(tmp_path: Path, monkeypatch) -> None:
    config = RunConfig(scenario="square", params="lab-arm", controller="afir", duration=5.0, seed=1,
                       out=tmp_path / "run", plots=False)
    reads = []
    real = summary.Accumulator.add
    monkeypatch.setattr(summary.Accumulator, "add", lambda self, *a: (reads.append(len(a[0])), real(self, *a)))
    outcome = run_experiment(config)
    assert sum(reads) == 5000   # the figures were fed once, from the run's own chunks
    assert outcome.summary.figures == _from_log(config, outcome.log_path)
    assert outcome.summary.figures.ticks == 5000 and outcome.summary.figures.final_weights is not None


def test_a_stopped_runs_figures_equal_the_logs(tmp_path: Path) -> None:
    def stop(k: int, n: int) -> None:
        if k == 3000:
            raise RuntimeError("stopped by the test")

    # 333 Hz (3 ms): 333 ticks a chunk, so the stop at tick 3000 falls inside the tenth chunk
    config = RunConfig(scenario="sampled-sine", params="lab-arm", controller="afir", duration=12.0, rate=1000 / 3, seed=2,
                       out=tmp_path / "run", plots=False)
    outcome = run_experiment(config, progress=stop)
    assert outcome.summary.stop.reason == "error"
    figures = outcome.summary.figures
    assert figures.ticks == 3000
    assert figures == _from_log(config, outcome.log_path)
    assert [s.t_end for s in figures.steady_state] == [2.0, 4.0, 6.0, 8.0]   # not the planned 10 and 12


def test_a_run_of_unknown_length_has_the_figures_of_its_final_length() -> None:
    rng = np.random.default_rng(5)
    period, n = 1e-3, 7_050   # planned 10 000 ticks; it ends at 7.05 s, inside the window of the end at 7.1
    t = np.arange(n) * period
    r, y, u = rng.normal(size=(3, n))
    planned, final = np.arange(0.5, 10.0 + 1e-12, 0.3), np.arange(0.5, n * period + 1e-12, 0.3)
    unknown = summary.Accumulator(None, period=period, segment_ends=planned)
    cuts = [0, 333, 1000, 4100, 4230, 6999, n]
    for a, b in zip(cuts[:-1], cuts[1:]):
        unknown.add(t[a:b], r[a:b], y[a:b], u[a:b])
    got = unknown.figures(final)
    e = r - y
    tail = e[int(0.6 * n):]
    assert got.ticks == n and got.rms_error == pytest.approx(np.sqrt(np.mean(e**2)), rel=1e-14)
    assert got.rms_error_last40 == pytest.approx(np.sqrt(np.mean(tail**2)), rel=1e-14)
    assert got.max_abs_error_last40 == np.max(np.abs(tail))
    ends = [s.t_end for s in got.steady_state]
    assert ends == pytest.approx(final.tolist()) and max(ends) < 7.05
    known = summary.Accumulator(n, period=period, segment_ends=final)   # the length known from the start
    for a, b in zip(cuts[:-1], cuts[1:]):
        known.add(t[a:b], r[a:b], y[a:b], u[a:b])
    assert got == known.figures()


def test_a_chunk_of_text_state_is_not_tapped() -> None:
    tap = summary.ChunkTap(1e-3, lambda d: np.arange(1.0, d, 1.0), planned=3)
    tap(1_000_000, {"tick": np.arange(3), "reference": np.zeros(3), "measurement": np.zeros(3),
                    "command": np.zeros(3), "json": [{"mode": "a"}] * 3}, 3)
    assert not tap.complete and tap.ticks == 0
