"""One sweep task's cost beyond its physics floor, for comparing two trees of the project
(issue 16's per-task fixed costs): run it with the tree to measure as the working directory,

  cd TREE && OPENBLAS_NUM_THREADS=1 python /path/to/tools/task_overhead.py 5 [ft] [profile]

It prints one JSON line: the first task of `sweep_tasks(256, DURATION)` (128 variants) timed
once by `execute_task` and once by `bare_task` on its own `sweep_drive` (order "tf" or "ft"),
wall and CPU seconds and their differences; with "profile", instead, a cProfile (CPU clock) of
`execute_task` and its cumulative seconds: `fixed` = execute_task − run_loop (set-up, checks,
margins), `margins`, `batchtwin_init`, `measure`, `compile`. Alternate trees and orders by
hand (the machine's noise reaches both); compare medians."""

import cProfile
import dataclasses
import json
import os
import pstats
import sys
import time


def main(argv: list[str]) -> None:
    sys.path.insert(0, os.getcwd())  # the tree measured, before any installed copy
    from benchmarks.validate import bare_task, sweep_drive, sweep_tasks
    from srarm_twin.validate.sweep import execute_task

    duration, order = float(argv[0]), (argv[1] if len(argv) > 1 else "tf")
    task = sweep_tasks(256, duration)[0]
    small = dataclasses.replace(task, variants=task.variants[:2], duration=0.05)
    execute_task(small)  # first calls and imports, paid before timing
    bare_task(small, sweep_drive(small))
    out = {"tree": os.getcwd(), "duration": duration}
    if "profile" in argv[1:]:
        prof = cProfile.Profile(time.process_time)
        prof.runcall(execute_task, task)
        stats = pstats.Stats(prof).stats
        cum = lambda where: sum(v[3] for k, v in stats.items() if where in f"{k[0]}:{k[2]}")  # noqa: E731
        out.update({name: cum(where) for name, where in (
            ("execute_task", "sweep.py:execute_task"), ("run_loop", "loop.py:run_loop"),
            ("margins", "sweep.py:_margin_figures"), ("batchtwin_init", "twin.py:__init__"),
            ("measure", "checks.py:measure"), ("compile", "model.py:compile_model"))})
        out["fixed"] = out["execute_task"] - out["run_loop"]
    else:
        drive = sweep_drive(task)
        for name in ("task", "floor") if order == "tf" else ("floor", "task"):
            wall, cpu = time.perf_counter(), time.process_time()
            execute_task(task) if name == "task" else bare_task(task, drive)
            out[name], out[name + "_cpu"] = time.perf_counter() - wall, time.process_time() - cpu
        out["overhead"], out["overhead_cpu"] = out["task"] - out["floor"], out["task_cpu"] - out["floor_cpu"]
    print(json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1:])
