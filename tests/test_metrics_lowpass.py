"""metrics.lowpass against the Butterworth's closed-form gain, and metrics.hold_level on a signal
whose hold levels are known."""

from __future__ import annotations

import numpy as np
import pytest

from srarm_twin.core.metrics import MetricsError, Step, hold_level, lowpass


def test_lowpass_keeps_the_passband_and_removes_the_stopband() -> None:
    t = np.arange(0, 4, 0.002)
    slow, fast = np.sin(2 * np.pi * 1.0 * t), np.sin(2 * np.pi * 60.0 * t)
    out = lowpass(t, slow + fast, 10.0)
    inner = slice(250, -250)                               # away from the ends' transients
    # forward and back through a 2nd-order Butterworth: gain 1 / (1 + (f / fc)^4)
    assert np.max(np.abs(out - slow / (1 + 0.1**4))[inner]) < 2e-3
    assert np.max(np.abs(lowpass(t, fast, 10.0))[inner]) < 1.5 / (1 + 6.0**4)
    assert np.array_equal(lowpass(t, fast, 400.0), fast)   # above Nyquist: unchanged
    with pytest.raises(MetricsError, match="cutoff"):
        lowpass(t, fast, 0.0)


def test_hold_level_is_the_mean_over_the_holds_last_quarter() -> None:
    t = np.arange(0, 2, 0.01)
    y = np.where(t < 1.5, 3.0, 1.0) + np.where(t >= 1.8, 1.0, 0.0)
    step = Step(time=0.0, before=0.0, after=1.0, end=1.99)
    expected = y[(t >= 1.99 - 0.25 * 1.99) & (t <= 1.99)].mean()
    assert hold_level(t, y, step) == pytest.approx(expected)
    assert hold_level(t, y, Step(0.0, 0.0, 1.0, 1.0)) == pytest.approx(3.0)
