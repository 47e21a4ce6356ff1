"""The batched sweep gives each variant exactly what running it alone gives, through the one loop."""

from __future__ import annotations

import numpy as np
import pytest

from srarm_twin import load_params
from srarm_twin.plant.twin import BatchTwin, Twin
from srarm_twin.validate.harness import ArrayRecorder, run_variants, with_loop_delay
from srarm_twin.validate.spreads import Variant, default_spreads, sample_variants

PERIOD = 1e-3


def _applied(twin) -> np.ndarray:
    """The dcmotor control the twin holds now (what the amplifier delivers)."""
    return np.array(twin.batch.bind("ctrl")[:, 0]) if isinstance(twin, BatchTwin) else np.array([twin.data.ctrl[0]])


def test_loop_delay_applies_each_command_d_ticks_late():
    """A variant's loop delay is the plant's input delay: the command written at tick k drives
    the motor from tick k + d (0 V before), in a BatchTwin and in a Twin alike."""
    p = load_params("thesis-square")  # ideal chain: ctrl = volts
    variants = [Variant(i, p, loop_delay=d) for i, d in enumerate((0, 1, 2))]
    twin = BatchTwin(with_loop_delay(variants, PERIOD), control_period=PERIOD, nthread=1)
    single = Twin(with_loop_delay(variants[2:], PERIOD)[0], control_period=PERIOD)
    seen, seen_single = [], []
    for u in (1.0, 2.0, 3.0, 4.0):
        twin.apply_command(np.full(3, u))
        single.apply_command(u)
        seen.append(_applied(twin))
        seen_single.append(_applied(single)[0])
        twin.advance()
        single.advance()
    np.testing.assert_array_equal(np.array(seen), [[1, 0, 0], [2, 1, 0], [3, 2, 1], [4, 3, 2]])
    assert seen_single == [0, 0, 1, 2]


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


def test_benchmark_floor_steps_the_sweeps_own_trajectory():
    """The bench's physics floor (bare Batch.step on `sweep_drive`) retraces the closed loop's
    link angles bit for bit, so it times the sweep's own physics; a constant drive (the old
    floor) ends elsewhere."""
    from benchmarks.validate import bare_task, sweep_drive, sweep_tasks

    (task,) = sweep_tasks(4, 0.3, workers=1)
    n = round(0.3 / task.period)
    run = run_variants(task.variants, task.controller, task.controller_config,
                       task.scenario.reference(np.arange(n) * task.period), period=task.period)
    drive = sweep_drive(task)
    assert drive.shape == (n, 4)
    np.testing.assert_array_equal(bare_task(task, drive[:-1]), run.recorder.q[-1])
    assert not np.array_equal(bare_task(task, np.full((n - 1, 4), drive[-1, 0])), run.recorder.q[-1])
