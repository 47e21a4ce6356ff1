"""The peer the twin must beat: the thesis's AFIR law in plain Python floats around `mj_step`.

  angles, commands = peer_run(model, references, AFIRConfig(), volts_per_rad=10 / math.pi)
  rows = peer_rows(BenchSettings.quick_settings())

What a control engineer would write in forty lines for an ideal chain (a noiseless sensor,
ideal converters, a unit-gain voltage amplifier, no delay): read the hinge, convert to volts,
AFIR with leaky NLMS (thesis eq. 5.1, weights held where the error is exactly 0), saturation,
then the slew limit, write the motor volts, step. It is written from the thesis, not from
`controllers.afir`, so it is also an independent check of the twin's run
(tests/test_bench_peer.py: the same trajectory on thesis-square).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import mujoco
import numpy as np


def peer_run(model: mujoco.MjModel, references: Sequence[float], config, *, volts_per_rad: float,
             substeps: int = 1, period: float = 1e-3) -> tuple[list[float], list[float]]:
    """Run AFIR (an `AFIRConfig`: taps, step_size, leakage, eps, init "randn" or "zeros", seed,
    u_max V, slew_rate V/s or None) on the model's first hinge against references (V, one per
    tick of period s). Returns (measurements V, commands V), one per tick."""
    d = mujoco.MjData(model)
    step = mujoco.mj_step
    taps, alpha, gamma, eps = config.taps, config.step_size, config.leakage, config.eps
    theta = np.random.default_rng(config.seed).standard_normal(taps).tolist() if config.init == "randn" \
        else [0.0] * taps
    x = [0.0] * taps
    u_max = config.u_max
    du = config.slew_rate * period if config.slew_rate is not None else None
    last = 0.0
    ys, us = [], []
    for r in references:
        y = d.qpos[0] * volts_per_rad
        e = r - y
        x.insert(0, e)
        x.pop()
        dot = norm = 0.0
        for j in range(taps):
            dot += theta[j] * x[j]
            norm += x[j] * x[j]
        if e != 0.0:
            g = alpha * e / (eps + norm)
            theta = [gamma * t + g * xj for t, xj in zip(theta, x)]
        u = min(max(dot, -u_max), u_max)
        if du is not None:
            u = last = min(max(u, last - du), last + du)
        d.ctrl[0] = u
        for _ in range(substeps):
            step(model, d)
        ys.append(y)
        us.append(u)
    return ys, us


def peer_rows(settings, progress: Callable[[str], None] = lambda _: None) -> list:
    """The twin's unlogged closed loop against the peer on the same compiled model, interleaved."""
    from benchmarks.report import Row
    from benchmarks.suite import _prepared, bare_mj_step, closed_loop_run
    from srarm_twin.plant.daq import open_twin_daq

    prep = _prepared(settings)
    twin = open_twin_daq(prep.params, prep.period).twin
    refs = [float(r) for r in prep.references]
    twin_s, peer_s, bare_s = [], [], []
    for i in range(settings.repeats):
        progress(f"the peer, repeat {i + 1}/{settings.repeats}")
        t0 = time.perf_counter()
        peer_run(twin.model, refs, prep.controller.config, volts_per_rad=prep.params.sensor.volts_per_rad,
                 substeps=twin.substeps, period=prep.period)
        peer_s.append(time.perf_counter() - t0)
        twin_s.append(closed_loop_run(settings, log=False)[0])
        bare_s.append(bare_mj_step(twin.model, len(refs) * twin.substeps))
    peer, ours, bare = (np.array(v) for v in (peer_s, twin_s, bare_s))
    what = (f"{settings.scenario} on {settings.preset}, {len(refs)} ticks, {settings.repeats} interleaved repeats; "
            "benchmarks/peer.py: pure-float AFIR + mj_step")
    return [Row("peer.ratio_to_bare", "the 40-line peer: ratio to bare mj_step loop", "×", bare / peer, what),
            Row("peer.twin_vs_peer", "the twin's unlogged loop: speed relative to the peer", "×", peer / ours,
                what, target=(">=", 1.0))]
