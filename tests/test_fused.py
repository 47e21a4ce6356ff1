"""The fused tick (srarm_twin.fused) changes nothing: a twin run in compiled chunks logs what the
per-tick Python path logs, bit for bit, on every topic, including noise, backlash, converters,
PWM, encoders, inductance, substeps, input delays, clamps and trips; without numba the run
falls back."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from controllers.afir import AFIRConfig, AFIRController, afir_kernel, compiled_afir_kernel
from hardware import SafetyStage, VoltageRange
from srarm_twin.plant import fused
from srarm_twin.experiments.loop import TickArrays, run_loop
from srarm_twin.core.params import load_params
from srarm_twin.experiments.experiment import RunConfig, prepare
from srarm_twin.logs.reader import load_run
from srarm_twin.logs.runlog import RunLogger
from srarm_twin.plant.daq import open_twin_daq

pytestmark = pytest.mark.skipif(not fused.AVAILABLE, reason="numba is not installed")

PERIOD = 1e-3
# the one-plant variants the chunk covers: the thesis plant, the lab arm, and each effect the
# chunk's code branches on (noise, converters, backlash, PWM, encoder, inductance, substeps, delay)
VARIANTS = {
    "thesis-square": ("thesis-square", {}),
    "lab-arm noisy, 12-bit": ("lab-arm", {"sensor.noise": 0.02, "daq.adc_bits": 12, "daq.dac_bits": 12}),
    "backlash, mid-riser": ("lab-arm", {"gear.backlash": 0.02, "daq.adc_bits": 10, "daq.dac_bits": 10,
                                        "daq.transfer": "mid-riser", "sensor.noise": 0.01}),
    "pwm, deadband": ("lab-arm", {"amplifier.mode": "pwm", "amplifier.supply": 12.0, "amplifier.rail": None, "amplifier.pwm_counts": 255, "amplifier.deadband": 0.2,
                                  "amplifier.gain_negative": 0.8}),
    "encoder at the hinge": ("lab-arm", {"sensor.kind": "encoder", "sensor.cpr": 512, "gear.backlash": 0.01}),
    "inductance, Euler, substeps": ("lab-arm", {"motor.inductance": 1e-3, "sim.integrator": "Euler",
                                                "sim.timestep": 2.5e-4}),
    "current mode": ("lab-arm", {"amplifier.mode": "current", "amplifier.gain": 0.5}),
    "delay within a substep": ("lab-arm", {"amplifier.delay": 0.0023, "sim.timestep": 2.5e-4, "sensor.noise": 0.01}),
    "delay of whole ticks": ("thesis-square", {"amplifier.delay": 0.002}),
}


def square(n: int, amplitude: float = 3.0) -> np.ndarray:
    """A square reference, V: ±amplitude, 0.5 s halves at 1 kHz."""
    return np.where((np.arange(n) // 500) % 2 == 0, amplitude, -amplitude)


def logged_run(tmp: Path, params, refs, *, compiled: bool, monkeypatch, afir=None, safety=None):
    """One logged run (inline writer) on the fused path or the per-tick one; (result, the log, safety)."""
    monkeypatch.setattr(fused, "AVAILABLE", compiled)
    daq = open_twin_daq(params, PERIOD)
    clock = daq.native_clock(PERIOD)
    controller = AFIRController(afir or AFIRConfig(), dt=PERIOD)
    path = tmp / ("fused.mcap" if compiled else "python.mcap")
    with RunLogger(path, period=PERIOD, params=params, writer="inline") as log:
        stage = safety(daq, log) if safety else SafetyStage(daq.output_range, on_event=log.event)
        assert (daq.compiled_ticks(controller, clock, stage, log, None) is not None) == compiled
        result = run_loop(controller, daq, clock, refs, safety=stage, recorder=log)
    return result, load_run(path), stage


def assert_same_logs(a, b):
    assert set(a.topics) == set(b.topics)
    for topic in a.topics:
        fa, fb = a[topic], b[topic]
        assert set(fa) == set(fb), topic
        for name in fa:
            x, y = np.asarray(fa[name]), np.asarray(fb[name])
            assert x.shape == y.shape and x.dtype == y.dtype, (topic, name)
            if x.dtype.kind == "f":
                assert np.array_equal(x, y, equal_nan=True), (topic, name, np.flatnonzero(x != y)[:5])
            else:
                assert np.array_equal(x, y), (topic, name)
        assert np.array_equal(a.time(topic), b.time(topic)), topic


@pytest.mark.parametrize("name", list(VARIANTS))
def test_fused_run_logs_what_the_per_tick_path_logs(name, tmp_path, monkeypatch):
    preset, extra = VARIANTS[name]
    params = load_params(preset).with_values(extra)
    refs = square(2500)
    (ra, la, sa), (rb, lb, sb) = (logged_run(tmp_path, params, refs, compiled=c, monkeypatch=monkeypatch)
                                  for c in (True, False))
    assert ra.completed and rb.completed and ra.ticks == rb.ticks == len(refs)
    assert sa.counts() == sb.counts()
    assert_same_logs(la, lb)
    assert len(la.time("/srarm/measurement")) == len(refs)


def test_clamps_and_a_trip_end_the_run_as_the_per_tick_path_does(tmp_path, monkeypatch):
    """An output range narrower than the law's saturation clamps (counted, the first reported);
    a command beyond the bound trips at the same tick, with the same message and log."""
    params = load_params("lab-arm").with_values({"sensor.noise": 0.01})
    afir = AFIRConfig(u_max=40.0, slew_rate=None, step_size=0.05)
    stage = lambda daq, log: SafetyStage(VoltageRange(-2.0, 2.0), command_bound=6.0, on_event=log.event)  # noqa: E731
    refs = square(3000, amplitude=6.0)
    (ra, la, sa), (rb, lb, sb) = (logged_run(tmp_path, params, refs, compiled=c, monkeypatch=monkeypatch, afir=afir,
                                             safety=stage) for c in (True, False))
    assert ra.reason == rb.reason == "safety" and 0 < ra.ticks < len(refs)
    assert (ra.ticks, ra.detail) == (rb.ticks, rb.detail)
    assert sa.counts() == sb.counts() and sa.clamped > 1
    assert_same_logs(la, lb)
    events = la["/srarm/event"]
    assert list(events["reason"][:1]) == ["command clamped"]


def test_unlogged_and_array_recorded_runs_end_in_the_same_state(monkeypatch):
    params = load_params("lab-arm").with_values({"sensor.noise": 0.02, "gear.backlash": 0.02, "daq.adc_bits": 12,
                                                 "amplifier.delay": 0.0013})
    refs = square(2200)
    finals = []
    for compiled in (True, False):
        monkeypatch.setattr(fused, "AVAILABLE", compiled)
        out = []
        for recorder in (None, TickArrays(len(refs))):
            daq = open_twin_daq(params, PERIOD)
            controller = AFIRController(AFIRConfig(), dt=PERIOD)
            result = run_loop(controller, daq, daq.native_clock(PERIOD), refs, recorder=recorder)
            assert result.completed
            out.append((daq.twin.data.qpos.copy(), daq.twin.data.qvel.copy(), controller.weights,
                        daq.twin.measure(), None if recorder is None else (recorder.y, recorder.u, recorder.q)))
        finals.append(out)
    for (qa, va, wa, ya, reca), (qb, vb, wb, yb, recb) in zip(*finals):
        assert np.array_equal(qa, qb) and np.array_equal(va, vb) and np.array_equal(wa, wb) and ya == yb
        if reca is not None:
            assert all(np.array_equal(x, y, equal_nan=True) for x, y in zip(reca, recb))


def test_without_numba_the_run_takes_the_per_tick_path(tmp_path):
    """numba missing at import: no fused path, and the run gives the fused path's numbers."""
    script = f"""
import sys, json
sys.modules["numba"] = None  # what an environment without numba looks like to `import numba`
import numpy as np
from srarm_twin.plant import fused
from srarm_twin.experiments.loop import TickArrays, run_loop
from srarm_twin.core.params import load_params
from srarm_twin.experiments.experiment import RunConfig, prepare
from srarm_twin.plant.daq import open_twin_daq
from controllers.afir import AFIRController, AFIRConfig
params = load_params("lab-arm").with_values({{"sensor.noise": 0.02}})
daq = open_twin_daq(params, {PERIOD})
ctl = AFIRController(AFIRConfig(), dt={PERIOD})
clock = daq.native_clock({PERIOD})
rec = TickArrays(1500)
assert daq.compiled_ticks(ctl, clock, None, rec, None) is None
run_loop(ctl, daq, clock, np.where((np.arange(1500) // 500) % 2 == 0, 3.0, -3.0), recorder=rec)
np.save({str(tmp_path / "y.npy")!r}, rec.y)
print(json.dumps(fused.AVAILABLE))
"""
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout.strip().splitlines()[-1]) is False
    params = load_params("lab-arm").with_values({"sensor.noise": 0.02})
    daq = open_twin_daq(params, PERIOD)
    rec = TickArrays(1500)
    run_loop(AFIRController(AFIRConfig(), dt=PERIOD), daq, daq.native_clock(PERIOD), square(1500), recorder=rec)
    assert np.array_equal(np.load(tmp_path / "y.npy"), rec.y)


def test_the_compiled_afir_kernel_gives_the_interpreted_ones_bits_over_the_thesis_square():
    """The thesis square (20 s on thesis-square) in closed loop, every tick in Python with the
    compiled kernel the controller takes; the interpreted `afir_kernel` fed the run's errors gives
    the same u_raw(k), theta(k) and theta(k+1) at every tick, bit for bit (numba without fastmath
    keeps the tap-by-tap order and IEEE rounding: no reassociation, no fused multiply-add)."""
    compiled = compiled_afir_kernel()
    assert compiled is not afir_kernel
    prep = prepare(RunConfig(scenario="square", params="thesis-square", duration=20.0, seed=0, plots=False))
    assert prep.controller._kernel is compiled  # the per-tick path's kernel
    daq = open_twin_daq(prep.params, prep.period)
    n = len(prep.references)
    rec = TickArrays(n)
    with fused.per_tick():
        assert run_loop(prep.controller, daq, daq.native_clock(prep.period), prep.references, recorder=rec).completed
    errors = (np.asarray(prep.references, dtype=float) - rec.y[:, 0]).tolist()
    cfg = prep.controller.config
    law = (cfg.step_size, cfg.leakage, cfg.eps)
    runs = []
    for kernel in (afir_kernel, compiled):
        theta, used, x = cfg.initial_weights(), np.empty(cfg.taps), np.zeros(cfg.taps)
        u, w = np.empty(n), np.empty((n, cfg.taps))
        for k, e in enumerate(errors):
            u[k] = kernel(theta, used, x, e, *law)
            w[k] = used
        runs.append((u, w, theta))
    (ua, wa, ta), (ub, wb, tb) = runs
    assert np.array_equal(ua, ub) and np.array_equal(wa, wb) and np.array_equal(ta, tb)
    assert np.array_equal(tb, prep.controller.weights)  # and the run's controller ended there
    assert np.abs(wa[-1] - wa[0]).max() > 0.1 and (ua > 0).any() and (ua < 0).any()  # the law did adapt


def test_a_signal_during_a_fused_chunks_log_hand_over_stops_the_run_after_it(tmp_path):
    """SIGTERM arriving while a chunk is handed to the log (inside its on_chunk) is raised between
    chunks, not inside the hand-over: every tick reaches the chunk tap once, in order, and the run
    reports the signal."""
    fed = []

    def on_chunk(period_ns, buffers, n):
        fed.append(buffers["tick"][:n].copy())
        if len(fed) == 2:
            os.kill(os.getpid(), signal.SIGTERM)

    params = load_params("thesis-square")
    daq = open_twin_daq(params, PERIOD)
    with RunLogger(tmp_path / "run.mcap", period=PERIOD, params=params, writer="inline", flush_every=500,
                   on_chunk=on_chunk) as log:
        result = run_loop(AFIRController(AFIRConfig(), dt=PERIOD), daq, daq.native_clock(PERIOD), square(3000),
                          recorder=log)
    assert result.reason == "interrupted" and result.signum == signal.SIGTERM
    ticks = np.concatenate(fed)
    assert np.array_equal(ticks, np.arange(len(ticks))) and 1000 <= len(ticks) < 3000
    assert len(load_run(tmp_path / "run.mcap").time("/srarm/measurement")) == len(ticks)
