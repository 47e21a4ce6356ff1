"""The batched sweep gives each variant exactly what running it alone gives, through the one loop."""

from __future__ import annotations

import numpy as np
import pytest

from srarm_twin import load_params
from srarm_twin.twin import BatchTwin, Twin
from srarm_twin.twin_daq import TwinDAQ
from srarm_twin.validate.harness import ArrayRecorder, DelayedDAQ, run_variants
from srarm_twin.validate.spreads import default_spreads, sample_variants

PERIOD = 1e-3


def _applied(twin) -> np.ndarray:
    """The dcmotor control the twin holds now (what the amplifier delivers)."""
    return np.array(twin.batch.bind("ctrl")[:, 0]) if isinstance(twin, BatchTwin) else np.array([twin.data.ctrl[0]])


def test_delayed_daq_applies_each_command_d_ticks_late():
    p = load_params("thesis-square")  # ideal chain: ctrl = volts
    twin = BatchTwin([p, p, p], control_period=PERIOD, nthread=1)
    daq = DelayedDAQ(TwinDAQ(twin), [0, 1, 2])
    seen = []
    for u in (1.0, 2.0, 3.0, 4.0):
        daq.write(np.full(3, u))
        seen.append(_applied(twin))
    np.testing.assert_array_equal(np.array(seen), [[1, 0, 0], [2, 1, 0], [3, 2, 1], [4, 3, 2]])
    daq.safe_state()  # 0 V at once, nothing left in flight
    np.testing.assert_array_equal(_applied(twin), [0, 0, 0])
    daq.write(np.full(3, 5.0))
    np.testing.assert_array_equal(_applied(twin), [5, 0, 0])
    daq.close()


def test_delayed_daq_single_twin_and_ground_truth():
    p = load_params("thesis-square")
    twin = Twin(p, control_period=PERIOD)
    with DelayedDAQ(TwinDAQ(twin), 2) as daq:
        for u in (1.0, 2.0, 3.0):
            daq.write(u)
        assert _applied(twin)[0] == 1.0
        assert daq.ground_truth() == {"q": twin.angle}
        assert daq.native_clock(PERIOD) is not None
    assert _applied(twin)[0] == 0.0  # closing puts the output at 0 V


def test_recorder_preallocates_and_tracks_state_bounds():
    rec = ArrayRecorder(4, batch=2, every=2)
    for k in range(4):
        rec.record(k, 1.0, np.array([0.5, 0.25]) * k, np.array([k, -k]), {"error": np.zeros(2),
                   "weights": np.array([[k, -2 * k], [1.0, 0.0]])}, {"q": np.array([0.1, 0.2])})
    rec.stopped(4, "completed", "")
    np.testing.assert_array_equal(rec.y[:, 1], [0, 0.25, 0.5, 0.75])
    np.testing.assert_array_equal(rec.u[:, 1], [0, -1, -2, -3])
    assert rec.q.shape == (4, 2) and rec.stop == (4, "completed", "")
    # sampled at ticks 0, 2 and the last (3): max |weights| per variant
    np.testing.assert_array_equal(rec.state_max["weights"], [6.0, 1.0])
    assert "error" not in rec.state_max


@pytest.mark.parametrize("preset", ["lab-arm", "thesis-square"])
def test_batch_equals_each_variant_alone(preset):
    """4 variants with backlash, noise, offsets, ADC and 0-2 tick delays: bit for bit."""
    variants = sample_variants(load_params(preset), default_spreads(), 4, seed=11)
    assert len({v.loop_delay for v in variants}) > 1
    refs = np.where(np.arange(3000) < 1500, 2.0, -1.0)  # 3 s: a step up from rest, then a jump down
    batch = run_variants(variants, "afir", None, refs, period=PERIOD)
    assert batch.result.completed
    for i, v in enumerate(variants):
        alone = run_variants([v], "afir", None, refs, period=PERIOD, single=True)
        for name in ("y", "u", "raw", "q"):
            np.testing.assert_array_equal(getattr(batch.recorder, name)[:, i], getattr(alone.recorder, name)[:, 0],
                                          err_msg=f"{name} of variant {v.id}")
        np.testing.assert_array_equal(batch.final_weights[i], alone.final_weights[0])
        for key in alone.recorder.state_max:
            assert batch.recorder.state_max[key][i] == alone.recorder.state_max[key][0]


def test_per_variant_references_broadcast():
    variants = sample_variants(load_params("thesis-square"), default_spreads(), 2, seed=0)
    refs = np.stack([np.full(500, 1.0), np.full(500, -1.0)], axis=1)  # (n, B)
    run = run_variants(variants, "pid", None, refs, period=PERIOD)
    assert run.final_weights is None  # a PID has no weights
    assert run.recorder.y[-1, 0] > 0 > run.recorder.y[-1, 1]
    with pytest.raises(ValueError, match=r"\(n,\) or \(n, 2\)"):
        run_variants(variants, "pid", None, np.zeros((10, 3)), period=PERIOD)
