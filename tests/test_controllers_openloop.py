"""Open loop ("none"): the reference through the output stage, measurement only logged."""

from __future__ import annotations

import numpy as np
import pytest

from controllers import OpenLoopConfig, OpenLoopController

DT = 1e-3


def test_reference_passes_through_clipped():
    ctl = OpenLoopController(OpenLoopConfig(), DT)
    refs = [0.0, 3.25, -9.5, 14.0, -20.0, 1e-3]
    assert [ctl.step(r, 1.0) for r in refs] == [0.0, 3.25, -9.5, 10.0, -10.0, 1e-3]
    assert ctl.state["error"] == pytest.approx(1e-3 - 1.0)


def test_optional_slew_limit():
    ctl = OpenLoopController(OpenLoopConfig(slew_rate=100.0), DT)
    assert [ctl.step(5.0, 0.0) for _ in range(3)] == pytest.approx([0.1, 0.2, 0.3])


def test_batch_equals_single_copies():
    rng = np.random.default_rng(5)
    refs, meas = rng.uniform(-15, 15, (2, 500, 8))
    fleet = OpenLoopController(OpenLoopConfig(slew_rate=300.0), DT, batch=8)
    singles = [OpenLoopController(OpenLoopConfig(slew_rate=300.0), DT) for _ in range(8)]
    for r, y in zip(refs, meas):
        u = fleet.step(r, y)
        assert np.array_equal(u, [c.step(float(a), float(b)) for c, a, b in zip(singles, r, y)])
    assert np.array_equal(fleet.state["error"], [c.state["error"] for c in singles])


def test_non_finite_measurement_is_rejected_even_though_unused():
    with pytest.raises(ValueError, match="measurement must be finite"):
        OpenLoopController(OpenLoopConfig(), DT).step(1.0, float("nan"))
