"""The output stage: saturation and slew limits hold for every controller, scalar and batch."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers import OutputConditioner, make_controller

SLACK = 1e-12  # one rounding of u_prev ± slew_rate·dt, volts

volts = st.floats(-50.0, 50.0, allow_nan=False)
limits = st.fixed_dictionaries(
    {
        "u_max": st.floats(0.1, 20.0),
        "slew_rate": st.one_of(st.none(), st.floats(0.5, 5000.0)),
        "dt": st.floats(1e-4, 1e-2),
    }
)
CONFIGS = {
    "afir": {"step_size": 0.5},
    "pid": {"kp": 3.0, "ki": 20.0, "kd": 0.2, "tf": 0.005},
    "none": {},
}


def assert_within_limits(us: np.ndarray, u_max: float, slew_rate: float | None, dt: float) -> None:
    """us: (K,) or (K, B) commands, starting from u_prev = 0 V."""
    assert np.all(np.abs(us) <= u_max)
    if slew_rate is not None:
        steps = np.diff(np.concatenate([np.zeros((1,) + us.shape[1:]), us]), axis=0)
        assert np.all(np.abs(steps) <= slew_rate * dt + SLACK)


def test_clip_then_slew_from_zero():
    out = OutputConditioner(10.0, 50.0, dt=0.001)
    assert out.apply(7.0) == pytest.approx(0.05)
    assert out.apply(-7.0) == pytest.approx(0.0)
    assert out.apply(0.01) == pytest.approx(0.01)
    out.reset()
    assert out.apply(7.0) == pytest.approx(0.05)  # from u_prev = 0 V again
    free = OutputConditioner(10.0, None, dt=0.001)
    assert [free.apply(v) for v in (12.0, -30.0, 3.0)] == [10.0, -10.0, 3.0]


def test_bounds_are_the_reachable_interval():
    out = OutputConditioner(1.0, 100.0, dt=0.01)  # one step moves at most 1 V
    out.apply(0.9)
    assert out.bounds() == pytest.approx((-0.1, 1.0))


def test_nan_raw_command_is_refused():
    with pytest.raises(ValueError, match="NaN"):
        OutputConditioner(dt=0.001).apply(float("nan"))
    with pytest.raises(ValueError, match="NaN"):
        OutputConditioner(dt=0.001, batch=2).apply(np.array([0.0, np.nan]))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"u_max": 0.0}, "u_max must be a finite number of volts > 0, got 0.0"),
        ({"slew_rate": -1.0}, "slew_rate must be None .* got -1.0"),
        ({"dt": 0.0}, "dt must be a finite sample period in seconds > 0, got 0.0"),
        ({"batch": 0}, "batch must be None .* got 0"),
    ],
)
def test_conditioner_rejects_bad_settings(kwargs, match):
    with pytest.raises(ValueError, match=match):
        OutputConditioner(**{"dt": 0.001, **kwargs})


@settings(max_examples=60, deadline=None)
@given(limits, st.lists(volts, min_size=1, max_size=80))
def test_conditioner_never_exceeds_limits(lim, raw):
    out = OutputConditioner(lim["u_max"], lim["slew_rate"], dt=lim["dt"])
    assert_within_limits(np.array([out.apply(v) for v in raw]), **lim)


@settings(max_examples=40, deadline=None)
@given(
    st.sampled_from(sorted(CONFIGS)),
    limits,
    st.lists(st.tuples(volts, volts), min_size=1, max_size=80),
)
def test_controllers_never_exceed_limits_scalar(name, lim, signals):
    cfg = {**CONFIGS[name], "u_max": lim["u_max"], "slew_rate": lim["slew_rate"]}
    ctl = make_controller(name, cfg, dt=lim["dt"])
    us = np.array([ctl.step(r, y) for r, y in signals])
    assert_within_limits(us, **lim)


@settings(max_examples=40, deadline=None)
@given(
    st.sampled_from(sorted(CONFIGS)),
    limits,
    st.integers(1, 5).flatmap(
        lambda b: st.lists(
            st.tuples(*[st.lists(volts, min_size=b, max_size=b)] * 2),
            min_size=1,
            max_size=60,
        )
    ),
)
def test_controllers_never_exceed_limits_batch(name, lim, signals):
    b = len(signals[0][0])
    cfg = {**CONFIGS[name], "u_max": lim["u_max"], "slew_rate": lim["slew_rate"]}
    ctl = make_controller(name, cfg, dt=lim["dt"], batch=b)
    us = np.array([ctl.step(np.array(r), np.array(y)) for r, y in signals])
    assert us.shape == (len(signals), b)
    assert_within_limits(us, **lim)
