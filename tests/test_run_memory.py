"""A run's memory does not grow with its length (issue 14): an hour of simulated twin run, logged,
summarised and plotted, peaks within 1.5x of a minute's; its weights stay bounded and its log
holds every tick's messages. Peak RSS is the kernel's (getrusage of the CLI process and its
log writer, each run in a fresh wrapper process)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from benchmarks.memory import peak_rss
from srarm_twin.logs.reader import count_messages, read_parts

# Hz. Chunks are 1 s of ticks at any rate, so an hour is 3600 chunks either way; at the thesis's
# 1 kHz the hour takes over 10 minutes on a shared 2-core machine, at 100 Hz under two.
RATE = 100
PER_TICK = ("/srarm/reference", "/srarm/measurement", "/srarm/controller", "/srarm/twin", "/srarm/transform",
            "/srarm/transform_true")


def _max_abs_weight(log: Path, until: float = np.inf) -> float:
    peak = 0.0
    for part in read_parts(log, ["/srarm/controller"]):
        t = part.time("/srarm/controller")
        w = part["/srarm/controller"]["weights"][t < until]
        assert np.isfinite(w).all()
        if len(w):
            peak = max(peak, float(np.max(np.abs(w))))
    return peak


@pytest.mark.slow
def test_an_hour_peaks_within_one_and_a_half_minutes_memory(tmp_path):
    minute = peak_rss(60, tmp_path / "minute", rate=RATE)
    hour = peak_rss(3600, tmp_path / "hour", rate=RATE)
    print(f"peak RSS: 60 s run {minute / 2**20:.0f} MiB, 3600 s run {hour / 2**20:.0f} MiB, ratio {hour / minute:.2f}")
    assert hour <= 1.5 * minute
    log = tmp_path / "hour" / "run.mcap"
    ticks = 3600 * RATE
    counts = count_messages(log, [*PER_TICK, "/srarm/command", "/srarm/scene"])
    assert {t: counts[t] for t in PER_TICK} == dict.fromkeys(PER_TICK, ticks)
    assert counts["/srarm/command"] == ticks + 1 and counts["/srarm/scene"] == 3600  # + the 0 V stop; one a chunk
    summary = json.loads((tmp_path / "hour" / "summary.json").read_text())
    assert summary["ticks"] == ticks and summary["stop"]["reason"] == "completed"
    first, whole = _max_abs_weight(log, until=60.0), _max_abs_weight(log)
    print(f"max |weight|: first minute {first:.3f}, whole hour {whole:.3f}; final mean {summary['weight_mean']:.4f}")
    assert whole <= 2 * first  # bounded: no drift over the hour
    shutil.rmtree(tmp_path / "hour")  # a gigabyte of log
