"""A run's figures taken from the chunks its logger wrote (`ChunkTap`, the log not read back)
equal those of the log read back chunk by chunk (`summarize_log` without a tap): a completed
run, and one stopped in the middle of a chunk (fewer ticks, so another last 40 % and other
segment ends than planned)."""

from __future__ import annotations

from pathlib import Path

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
    config = RunConfig(scenario="square", params="lab-arm", controller="afir", duration=12.0, rate=1000 / 3, seed=2,
                       out=tmp_path / "run", plots=False)
    outcome = run_experiment(config, progress=stop)
    assert outcome.summary.stop.reason == "error"
    figures = outcome.summary.figures
    assert figures.ticks == 3000
    assert figures == _from_log(config, outcome.log_path)


def test_a_chunk_of_text_state_is_not_tapped() -> None:
    import numpy as np

    tap = summary.ChunkTap()
    tap(1_000_000, {"tick": np.arange(3), "reference": np.zeros(3), "measurement": np.zeros(3),
                    "command": np.zeros(3), "json": [{"mode": "a"}] * 3}, 3)
    assert not tap.complete and tap.ticks == 0
