"""A run's memory does not grow with its length (issue 14): the peak of an hour of simulated twin
run, logged, summarised and plotted, is within 1.5x of a minute's; its weights stay bounded and its
log holds every tick's messages. Peak RSS is the kernel's (getrusage of the CLI process and its
log writer, each run in a fresh wrapper process).

The hour's peak is projected, not run: a minute and twenty minutes are run, and the growth
between them is carried on in a straight line to 3600 s (growth with the run's length is growth
per tick or per chunk, both linear in it; the twin's own, about 20 kB a chunk, projects to ~1.3x).
A recorder that keeps each tick's controller state (tests/leaking_recorder, about 0.6 kB a tick)
projects to over 2x and fails this test."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from benchmarks.memory import peak_rss
from srarm_twin.logs.reader import count_messages, read_parts

# Hz. Chunks are 1 s of ticks at any rate, so twenty minutes are 1200 chunks either way; at the
# thesis's 1 kHz the runs take ten times as long.
RATE = 100
MINUTE, LONG, HOUR = 60.0, 1200.0, 3600.0  # s
PER_TICK = ("/srarm/reference", "/srarm/measurement", "/srarm/controller", "/srarm/twin", "/srarm/transform",
            "/srarm/transform_true")


def _max_abs_weights(log: Path, until: float) -> tuple[float, float]:
    """The largest |weight| before `until` s and over the whole log."""
    first = whole = 0.0
    for part in read_parts(log, ["/srarm/controller"]):
        t = part.time("/srarm/controller")
        w = np.abs(part["/srarm/controller"]["weights"])
        assert np.isfinite(w).all()
        if not len(w):
            continue
        whole = max(whole, float(w.max()))
        if (t < until).any():
            first = max(first, float(w[t < until].max()))
    return first, whole


@pytest.mark.slow
def test_an_hours_projected_peak_is_within_one_and_a_half_minutes_memory(tmp_path):
    minute = peak_rss(MINUTE, tmp_path / "minute", rate=RATE)
    long = peak_rss(LONG, tmp_path / "long", rate=RATE)
    hour = minute + (long - minute) * (HOUR - MINUTE) / (LONG - MINUTE)
    print(f"peak RSS: {MINUTE:g} s run {minute / 2**20:.1f} MiB, {LONG:g} s run {long / 2**20:.1f} MiB, "
          f"{HOUR:g} s projected {hour / 2**20:.1f} MiB, ratio {hour / minute:.2f}")
    assert hour <= 1.5 * minute
    log = tmp_path / "long" / "run.mcap"
    ticks = round(LONG * RATE)
    counts = count_messages(log, [*PER_TICK, "/srarm/command", "/srarm/scene"])
    assert {t: counts[t] for t in PER_TICK} == dict.fromkeys(PER_TICK, ticks)
    assert counts["/srarm/command"] == ticks + 1 and counts["/srarm/scene"] == LONG  # + the 0 V stop; one a chunk
    summary = json.loads((tmp_path / "long" / "summary.json").read_text())
    assert summary["ticks"] == ticks and summary["stop"]["reason"] == "completed"
    first, whole = _max_abs_weights(log, until=MINUTE)
    print(f"max |weight|: first minute {first:.3f}, whole run {whole:.3f}; final mean {summary['weight_mean']:.4f}")
    assert whole <= 2 * first  # bounded: no drift over the run
