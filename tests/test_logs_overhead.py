"""Logging changes nothing: the same seeded run with and without the MCAP logger is the same run,
and the log holds exactly the values the loop handed over, bit for bit.

(How fast logging is belongs to the benchmark: `python -m benchmarks.logs`, `srarm-twin bench`.)
"""

from __future__ import annotations

import numpy as np
import pytest

from srarm_twin.experiments.experiment import RunConfig, prepare
from srarm_twin.experiments.loop import run_loop
from srarm_twin.logs.reader import load_run
from srarm_twin.logs.runlog import RunLogger
from srarm_twin.plant.daq import open_twin_daq

TRUTH = ("q", "qdot", "current", "torque")


class Memory:
    """Keeps copies of everything the loop hands a recorder."""

    def __init__(self, then=None) -> None:
        self.then = then
        self.rows: list[tuple] = []
        self.stop: tuple | None = None

    def record(self, tick, reference, measurement, command, state, truth):
        self.rows.append((tick, reference, measurement, command, float(state["error"]),
                          np.array(state["weights"], dtype=float), tuple(truth[k] for k in TRUTH)))
        if self.then is not None:
            self.then.record(tick, reference, measurement, command, state, truth)

    def stopped(self, tick, reason, detail):
        self.stop = (tick, reason, detail)
        if self.then is not None:
            self.then.stopped(tick, reason, detail)

    def arrays(self) -> dict[str, np.ndarray]:
        tick, r, y, u, e, w, truth = zip(*self.rows)
        return {"tick": np.array(tick), "r": np.array(r, dtype=float), "y": np.array(y, dtype=float),
                "u": np.array(u, dtype=float), "error": np.array(e), "weights": np.array(w),
                "truth": np.array(truth, dtype=float)}


def _run(recorder, *, before=None):
    prep = prepare(RunConfig(scenario="square", duration=2.5, seed=4, plots=False, command_line="overhead test"))
    with open_twin_daq(prep.params, prep.period) as daq:
        logger = before(prep) if before is not None else None
        if logger is not None:
            recorder.then = logger
        try:
            result = run_loop(prep.controller, daq, daq.native_clock(prep.period), prep.references, recorder=recorder)
        finally:
            if logger is not None:
                logger.close()
    return prep, result


@pytest.fixture(scope="module")
def bare() -> Memory:
    mem = Memory()
    _run(mem)
    return mem


@pytest.mark.parametrize("writer", ["thread", "process"])
def test_logging_changes_nothing_and_logs_exactly_what_the_loop_had(bare, tmp_path, writer):
    path = tmp_path / "run.mcap"

    def logger(prep):
        log = RunLogger(path, period=prep.period, params=prep.params, flush_every=500, writer=writer)
        if writer == "process":  # as on hardware: the writer process is up before the first chunk
            assert log._sink._ready.wait(60)
        return log

    logged = Memory()
    prep, result = _run(logged, before=logger)
    a, b = bare.arrays(), logged.arrays()
    n = len(a["tick"])
    assert n == 2500 and result.ticks == n and logged.stop == bare.stop == (n, "completed", "")
    for key in a:  # the same run, bit for bit, with the logger in the loop
        assert a[key].tobytes() == b[key].tobytes(), key

    run = load_run(path)
    assert run.recovery is None
    np.testing.assert_array_equal(run.log_times_ns["/srarm/measurement"], b["tick"] * 1_000_000)
    assert run["/srarm/reference"]["volts"].tobytes() == b["r"].tobytes()
    assert run["/srarm/measurement"]["volts"].tobytes() == b["y"].tobytes()
    command = run["/srarm/command"]["volts"]
    assert command[:n].tobytes() == b["u"].tobytes() and command[n] == 0.0 and len(command) == n + 1
    ctl = run["/srarm/controller"]
    assert ctl["error"].tobytes() == b["error"].tobytes() and ctl["weights"].tobytes() == b["weights"].tobytes()
    for i, key in enumerate(TRUTH):
        assert run["/srarm/twin"][key].tobytes() == b["truth"][:, i].copy().tobytes(), key
    s = prep.params.sensor
    q = (b["y"] - s.offset) / s.volts_per_rad
    assert run["/srarm/transform"]["rotation.y"].tobytes() == np.sin(q / 2).tobytes()
    assert run["/srarm/transform"]["rotation.w"].tobytes() == np.cos(q / 2).tobytes()
    assert run["/srarm/transform_true"]["rotation.y"].tobytes() == np.sin(b["truth"][:, 0] / 2).tobytes()
    assert len(run.time("/srarm/scene")) == n // 500
    assert run.metadata["srarm.log.end"]["ticks"] == str(n)


def test_the_benchmark_runs_and_reports_every_case(capsys):
    from benchmarks.logs import main
    assert main(["--duration", "0.2", "--repeats", "1", "--modes", "thread,process"]) == 0
    out = capsys.readouterr().out
    assert "bare loop" in out and "RunLogger thread" in out and "RunLogger process" in out


def test_the_zstd_comparison_compresses_the_same_chunks_every_way(capsys):
    from benchmarks.logs import compression_comparison, main
    r = compression_comparison(duration=2.0, repeats=1)
    assert r["chunks"] == 3 and r["bytes_in"] > 0  # 2000 ticks of ~1 s chunks, and the stop's
    assert set(r["bytes_out"]) == {"ours", "level -1", "level 1", "level 3"}
    assert all(0 < size < r["bytes_in"] for size in r["bytes_out"].values())
    assert main(["--zstd", "--duration", "0.5", "--repeats", "1"]) == 0
    assert "× level 1" in capsys.readouterr().out
