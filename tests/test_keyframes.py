"""Key frames land where the arm is away from rest: on a logged sine, at its peaks (|sin| = 1,
closed form), where evenly spaced instants fall on its zero crossings; a still span gives its
middle. No GL needed: the times come from the log alone."""

from __future__ import annotations

import numpy as np
import pytest

from srarm_twin.render.run import keyframe_times
from srarm_twin.render.source import load_replay
from render_support import write_log


def test_sine_frames_at_the_peaks_not_the_zero_crossings(tmp_path) -> None:
    period, amplitude = 20.0, 1.2
    t = np.arange(0, 10_000) * 1e-2                                    # 100 s at 100 Hz: a tick off a
    q = amplitude * np.sin(2 * np.pi * t / period)                     # peak is |sin| > 1 - 3e-6
    replay = load_replay(write_log(tmp_path / "sine.mcap", q, period=1e-2))
    even = np.linspace(replay.start, replay.end, 6)
    assert np.abs(amplitude * np.sin(2 * np.pi * even / period)).max() < 0.01   # what the old default showed
    times = keyframe_times(replay, 6)
    assert len(times) == 6 and times == sorted(times)
    assert np.abs(np.sin(2 * np.pi * np.array(times) / period)) == pytest.approx(np.ones(6), abs=1e-4)


def test_a_span_at_rest_gives_its_middle_and_n_is_checked(tmp_path) -> None:
    t = np.arange(0, 10_000) * 1e-3
    q = np.where(t >= 5.0, 0.5, 0.0)                                    # still, then a step at 5 s
    replay = load_replay(write_log(tmp_path / "step.mcap", q))
    first, second = keyframe_times(replay, 2)
    assert first == pytest.approx((replay.start + replay.end) / 4, abs=1e-3)
    assert 5.0 <= second <= replay.end
    with pytest.raises(ValueError, match=">= 1"):
        keyframe_times(replay, 0)
