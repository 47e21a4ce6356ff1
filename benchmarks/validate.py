"""The sweep's speed, for `srarm-twin bench`: 256 variants × 60 s at 1 kHz on a process pool.

  wall = benchmark_sweep(variants=256, duration=60.0)      # seconds, on this machine's workers
  rows = benchmark_validation(quick=True)                  # the bench plug-in's rows

Only the robustness sweep runs (no nominal suite, no report); the variants, spreads, chunks
and checks are those of `srarm-twin validate`. Beside the wall time the plug-in gives the
physics floor: bare `BatchTwin.advance` for one chunk's variants, extrapolated to the sweep.
"""

from __future__ import annotations

import math
import time
from typing import Any

from srarm_twin.validate.core import ValidationConfig, plan
from srarm_twin.validate.sweep import local_executor, run_tasks


def benchmark_sweep(variants: int = 256, duration: float = 60.0, *, params: str = "lab-arm",
                    controller: str = "afir", workers: int = 2, seed: int = 0, rate: float = 1000.0) -> float:
    """Wall seconds for the sweep alone (variants × duration s of the square wave), checks included."""
    config = ValidationConfig(controller=controller, params=params, suite=(), variants=variants, seed=seed,
                              sweep_duration=duration, rate=rate, workers=workers, command_line="benchmark")
    _, tasks, _ = plan(config)
    started = time.perf_counter()
    with local_executor(workers) as ex:
        run_tasks(tasks, ex)
    return time.perf_counter() - started


def physics_floor(variants: int = 256, duration: float = 60.0, *, params: str = "lab-arm", workers: int = 2,
                  ticks: int = 1000, rate: float = 1000.0) -> float:
    """Seconds that bare physics (BatchTwin.advance, one thread, no controller, no loop) would take
    for the sweep spread over `workers` cores, extrapolated from `ticks` ticks of one chunk."""
    from srarm_twin.plant.twin import BatchTwin

    config = ValidationConfig(params=params, suite=(), variants=variants, sweep_duration=duration, rate=rate,
                              workers=workers, command_line="benchmark")
    _, tasks, _ = plan(config)
    chunk = tasks[0].variants
    twin = BatchTwin([v.params for v in chunk], control_period=1.0 / rate, nthread=1)
    twin.apply_command(1.0)
    started = time.perf_counter()
    for _ in range(ticks):
        twin.advance()
    per_variant_tick = (time.perf_counter() - started) / ticks / len(chunk)
    return per_variant_tick * variants * round(duration * rate) / min(workers, len(tasks))


def benchmark_validation(*, quick: bool = False) -> list[dict[str, Any]]:
    """The bench plug-in: sweep wall time (256 × 60 s; quick: 16 × 2 s) and its physics floor."""
    variants, duration = (16, 2.0) if quick else (256, 60.0)
    wall = benchmark_sweep(variants, duration)
    floor = physics_floor(variants, duration, ticks=200 if quick else 2000)
    ticks = variants * round(duration * 1000)
    what = (f"{variants} variants × {duration:g} s at 1 kHz of lab-arm, AFIR, square wave, checks and margins, "
            "process pool of 2")
    return [
        {"key": "validate.sweep", "label": f"validation sweep, {variants} variants × {duration:g} s", "values": [wall],
         "unit": "s", "what": what, **({} if quick else {"target": ("<=", 60.0)})},
        {"key": "validate.per_tick", "label": "validation, per variant-tick (2 cores)",
         "values": [wall / ticks * 1e6], "unit": "µs", "what": "sweep wall time / (variants × ticks)"},
        {"key": "validate.physics", "label": "validation, bare physics floor", "values": [floor], "unit": "s",
         "what": f"BatchTwin.advance alone for the same variant-ticks on 2 cores ({100 * floor / wall:.0f} % of the "
                 "sweep)" if wall > 0 and math.isfinite(floor) else "BatchTwin.advance alone"},
    ]
