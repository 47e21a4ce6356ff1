"""The sweep's speed, for the benchmark command: 256 variants × 60 s at 1 kHz on a process pool.

  wall = benchmark_sweep(variants=256, duration=60.0)      # seconds, on this machine's workers

Only the robustness sweep runs (no nominal suite, no report); the variants, spreads and
checks are those of `srarm-twin validate`.
"""

from __future__ import annotations

import time

from .core import ValidationConfig, plan
from .sweep import local_executor, run_tasks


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
