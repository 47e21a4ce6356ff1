"""The calibration rows of `srarm-twin bench`, and recordings the twin makes of itself to fit.

  recs = twin_recordings(true_params, [6.0, 6.0], seed=3)      # closed-loop runs, as a rig logs them
  rows = benchmark_calibration(quick=True)
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from srarm_twin.core.params import TwinParams
from srarm_twin.fit.calibrate import CalibrationConfig, calibrate, get_value, parse_fit, set_values


def twin_recordings(true: TwinParams, durations: Sequence[float], *, period: float = 2e-3, seed: int = 0,
                    controller: str = f"{Path(__file__).resolve().parents[1] / 'examples/rigs/gkeiel.py'}:GkeielPID",
                    controller_config: Mapping[str, Any] | None = None) -> list[Any]:
    """Recordings made by the twin itself: closed-loop runs of `controller` on `true` tracking a
    random staircase plus a 0.5 Hz sine (rad), one per duration (s), each with its own seed.
    The angle is what the twin's sensor read (true.sensor's noise and the ADC), the command
    what the controller wrote, as a real rig's log would hold them."""
    from controllers import make_controller

    from srarm_twin.fit.playback import rerun
    from srarm_twin.fit.recording import Recording

    cfg = dict(controller_config or {"kp": 30.0, "ki": 20.0, "kd": 0.5})
    out = []
    for i, duration in enumerate(durations):
        n = int(round(duration / period))
        t = np.arange(n) * period
        rng = np.random.default_rng(seed + i)
        hold = max(1, int(round(1.0 / period)))
        ref = np.repeat(rng.uniform(-1.5, 1.5, n // hold + 1), hold)[:n] + 0.3 * np.sin(2 * np.pi * 0.5 * t)
        p = true.with_values({"sensor.seed": true.sensor.seed + i})
        res = rerun([p], ref, period=period, controller=lambda b: make_controller(controller, cfg, dt=period, batch=b))
        angle = res.measurement[0] / p.sensor.volts_per_rad  # the sensor's reading, as a rig logs it
        out.append(Recording(f"twin-{seed + i}", t, res.command[0], angle, ref, None,
                             {"controller": controller, "controller_config": cfg, "period": period,
                              "source": "benchmarks.calibrate.twin_recordings"}))
    return out


BENCH_TRUE = {"amplifier.gain": 1.0, "amplifier.gain_negative": 0.8, "joint.frictionloss": 0.8,
              "motor.rotor_inertia": 3e-5, "daq.adc_bits": 12, "sensor.noise": 0.001}
BENCH_START = {"amplifier.gain": 1.2, "amplifier.gain_negative": 1.2, "joint.frictionloss": 1.0,
               "motor.rotor_inertia": 2e-5, "daq.adc_bits": 12, "sensor.noise": 0.0}
BENCH_FIT = "amplifier.gain=0.3:5,amplifier.gain_negative=0.3:5,joint.frictionloss=0.05:5,motor.rotor_inertia=1e-6:1e-4"


def calibration_timing(mode: str = "windows", seconds: float = 10.0, *, period: float = 2e-3,
                       fit: str = BENCH_FIT) -> dict[str, Any]:
    """Calibrate the `fit` parameters (default 4: gain and negative gain, Coulomb friction,
    rotor inertia) of the gkeiel-servo twin to two `seconds`-s recordings the twin made itself
    at `period` (the Python PID in the loop, 12-bit sensor with noise), from a start 20–50 %
    off; wall time, the process's CPU time (s, all threads) and the worst relative error
    (absolute, rad·s, for a true value of 0)."""
    from srarm_twin.core.params import load_params

    base = load_params("gkeiel-servo")
    true = set_values(base, BENCH_TRUE)
    recs = twin_recordings(true, [seconds, seconds], period=period, seed=1)
    start = set_values(base, BENCH_START)
    fit = parse_fit(fit, start)
    cpu = time.process_time()
    result = calibrate(recs, start, fit, CalibrationConfig(mode=mode))
    cpu = time.process_time() - cpu
    worst = max(abs(v / get_value(true, k) - 1) if get_value(true, k) else abs(v) for k, v in result.values.items())
    return {"seconds": result.wall_time, "cpu_seconds": cpu, "mode": mode, "recordings": 2, "duration": seconds,
            "parameters": len(fit), "rollouts": result.evaluations, "worst_error": worst}


def rerun_vs_replay(seconds: float, repeats: int) -> dict[str, list[float]]:
    """`calibration_timing` in replay and in rerun mode on the same two `seconds`-s recordings,
    interleaved (the order alternating each repeat, after one untimed short calibration that
    pays the imports and first compiles for both); {"replay": [s...], "rerun": [s...],
    "ratio": [rerun / replay per repeat], "cpu": {mode: [CPU s...]}, "cpu_ratio": [the ratio of those],
    "rollouts": {mode: rollouts}, "worst_error": {mode: ...}}. On a loaded machine the CPU ratio moves less than
    the wall one (replay's rollout runs on every core, so it is the larger of the two)."""
    calibration_timing("replay", min(seconds, 0.3))
    out: dict[str, Any] = {"replay": [], "rerun": [], "ratio": [], "cpu": {"replay": [], "rerun": []},
                           "cpu_ratio": [], "rollouts": {}, "worst_error": {}}
    for i in range(repeats):
        for mode in (("replay", "rerun") if i % 2 == 0 else ("rerun", "replay")):
            r = calibration_timing(mode, seconds)
            out[mode].append(r["seconds"])
            out["cpu"][mode].append(r["cpu_seconds"])
            out["rollouts"][mode], out["worst_error"][mode] = r["rollouts"], r["worst_error"]
        out["ratio"].append(out["rerun"][-1] / out["replay"][-1])
        out["cpu_ratio"].append(out["cpu"]["rerun"][-1] / out["cpu"]["replay"][-1])
    return out


def rig_calibration_timing(seconds: float = 5.0) -> dict[str, Any]:
    """Issue 18's rig case: the synthetic rig of `srarm_twin.rigs.synthetic` (PWM H-bridge,
    motor-shaft encoder, offset, noise) calibrated from two `seconds`-s closed-loop logs at
    200 Hz (CSV, read through its mapping), its firmware (a Python controller from a file) in
    the loop, its five parameters from the catalogue start; wall time and the worst relative
    error against the rig's truth."""
    import tempfile

    from srarm_twin.fit.calibrate import RecordingSetup
    from srarm_twin.fit.compare import CompareConfig
    from srarm_twin.fit.recording import load_recording
    from srarm_twin.rigs import synthetic

    runs = {"closed_a": ("closed", 1), "closed_b": ("closed", 3)}
    with tempfile.TemporaryDirectory() as tmp:
        recs = [load_recording(p, synthetic.MAPPING) for p in synthetic.write_rig(tmp, runs, duration=seconds)]
    setup = RecordingSetup(CompareConfig(mode="rerun", controller=synthetic.FIRMWARE,
                                         controller_config=synthetic.FIRMWARE_CONFIG["closed"]))
    start, true = synthetic.start_params(), synthetic.true_params()
    fit = parse_fit(synthetic.FIT, start)
    result = calibrate(recs, start, fit, CalibrationConfig(mode="rerun"), setups=[setup] * len(recs))
    worst = max(abs(v / get_value(true, k) - 1) for k, v in result.values.items())
    return {"seconds": result.wall_time, "recordings": len(recs), "duration": seconds, "parameters": len(fit),
            "rollouts": result.evaluations, "worst_error": worst}


QUICK_RIG_SECONDS = 1.5
"""The quick rig row's recordings, s. The quick ratio row runs the full row's two 10 s recordings,
two interleaved pairs instead of three: shorter recordings are other work (at 3 s the rerun fit
needed relatively fewer iterations: 112 rollouts against replay's 90, at 10 s 142 against 92, so
its ratio read 1.5× against 2.5×; at 1 s the models compiled per rollout dominated)."""


def benchmark_calibration(seconds: float = 10.0, *, quick: bool = False, repeats: int | None = None) -> dict[str, Any]:
    """The rows `srarm-twin bench` prints: the wall time of `calibration_timing` (two `seconds`-s
    recordings, 4 parameters; target about a minute on this 2-core machine) in windows mode
    (full runs only) and in replay and rerun, interleaved (`rerun_vs_replay`, `repeats` pairs:
    3, quick 2), their ratio (goal <= 3: closing the loop in the twin costs at most three
    open-loop replays), and the rig case (two seconds/2 s closed-loop recordings at 200 Hz, 5
    parameters, target <= 60 s). quick: two pairs, `QUICK_RIG_SECONDS` rig recordings, no windows row."""
    repeats = repeats or (2 if quick else 3)
    rows = []

    def row(mode: str, values: list[float], rollouts: int, worst: float) -> dict[str, Any]:
        return {"key": f"calibrate.{mode}", "label": f"calibration, two {seconds:g} s recordings, {mode}",
                "unit": "s", "values": values, "target": ("<=", 90.0),
                "what": (f"benchmarks.calibrate.calibration_timing: 4 parameters, {rollouts} rollouts, worst error "
                         f"{100 * worst:.2g} % of the true values")}

    if not quick:
        r = calibration_timing("windows", seconds)
        rows.append(row("windows", [r["seconds"]], r["rollouts"], r["worst_error"]))
    pair = rerun_vs_replay(seconds, repeats)
    for mode in ("replay", "rerun"):
        rows.append(row(mode, pair[mode], pair["rollouts"][mode], pair["worst_error"][mode]))
    rows.append({"key": "calibrate.rerun_vs_replay", "label": "  rerun / replay, the same calibration", "unit": "×",
                 "values": pair["ratio"], "target": ("<=", 3.0),
                 "what": (f"benchmarks.calibrate.rerun_vs_replay: wall of the rerun calibration over the replay one, "
                          f"{repeats} interleaved pairs after an untimed warm-up; rerun closes the loop in Python "
                          "each tick (run_loop over one BatchTwin, its physics on every core: each candidate with "
                          "its finite-difference Jacobian's points, for both recordings at once), replay is one "
                          "batched rollout per call on every core; CPU-time ratio, median "
                          f"{statistics.median(pair['cpu_ratio']):.2f} (CPU s, medians: replay "
                          f"{statistics.median(pair['cpu']['replay']):.3g}, rerun {statistics.median(pair['cpu']['rerun']):.3g})")})
    rig_seconds = QUICK_RIG_SECONDS if quick else seconds / 2
    r = rig_calibration_timing(rig_seconds)
    rows.append({"key": "calibrate.rig", "unit": "s", "value": r["seconds"], "target": ("<=", 60.0),
                 "label": f"calibration, two {rig_seconds:g} s closed-loop recordings at 200 Hz, 5 parameters",
                 "what": (f"benchmarks.calibrate.rig_calibration_timing: the synthetic PWM/encoder rig, its Python "
                          f"firmware in the loop, {r['rollouts']} rollouts, worst error {100 * r['worst_error']:.2g} % "
                          "(issue 18's rig case)")})
    return {"rows": rows}
