"""The logging-overhead measurement runs and reports ratios (the numbers belong to the benchmark)."""

from __future__ import annotations

from srarm_twin.logbench import logging_overhead, main


def test_logging_overhead_reports_wall_and_loop_thread_ratios(capsys):
    r = logging_overhead(duration=0.3, repeats=1, modes=("inline", "process"))
    assert set(r["ratio"]) == {"inline", "process"} and r["ticks"] == 300
    assert all(v > 0 for v in r["ratio"].values()) and r["bare_s"] > 0 and r["null_ratio"] > 0
    assert set(r["cpu_ratio"]) == {"bare", "null", "inline", "process"}
    assert main(["--duration", "0.2", "--repeats", "1", "--modes", "thread"]) == 0
    assert "RunLogger thread" in capsys.readouterr().out
