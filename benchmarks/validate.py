"""The sweep's speed, for `srarm-twin bench`: 256 variants × 60 s at 1 kHz on a process pool,
against its physics floor measured the same way.

  timing = sweep_vs_floor(variants=256, duration=60.0, repeats=2)   # {"sweep": [s], "floor": [s], ...}
  rows = benchmark_validation(quick=True)                          # the bench plug-in's rows

Only the robustness sweep runs (no nominal suite, no report); the variants, spreads, chunks
and checks are those of `srarm-twin validate`. The floor is the same tasks with the loop
taken out: each chunk's `BatchTwin` built as the harness builds it, then bare `Batch.step`
for every tick of the sweep, on the sweep's own trajectory: each tick's motor control is the
one the sweep's closed loop applied (`sweep_drive`, computed once before timing), written to
the batch's ctrl before its step. MuJoCo's cost depends on the state (the constraint solver's
iterations through friction and backlash), so a floor on another trajectory (a constant
command settles the arm) would time other work. One thread per worker, on the same pool. Both
run in one pool, warmed up first (its processes spawned, a small task run both ways in each),
interleaved repeat by repeat, so the pool's start-up is in neither and machine noise reaches both.
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import statistics
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from srarm_twin.validate.core import ValidationConfig, plan
from srarm_twin.validate.sweep import RunTask, local_executor, run_tasks


def sweep_tasks(variants: int = 256, duration: float = 60.0, *, params: str = "lab-arm", controller: str = "afir",
                workers: int = 2, seed: int = 0, rate: float = 1000.0) -> list[RunTask]:
    """The sweep's tasks as `srarm-twin validate` plans them (variants × duration s of the square wave)."""
    config = ValidationConfig(controller=controller, params=params, suite=(), variants=variants, seed=seed,
                              sweep_duration=duration, rate=rate, workers=workers, command_line="benchmark")
    return plan(config)[1]


def _floor_twin(task: RunTask):
    """The task's BatchTwin as `run_variants` builds it (loop delays included, one thread)."""
    from srarm_twin.plant.twin import BatchTwin
    from srarm_twin.validate.harness import with_loop_delay

    return BatchTwin(with_loop_delay(task.variants, task.period), control_period=task.period, nthread=1)


def sweep_drive(task: RunTask) -> np.ndarray:
    """(n, B) the motor's control at each tick of the task's closed-loop run: the task run by
    `run_variants`, then its commands replayed through a fresh BatchTwin (the same chain and
    delay line) and the batch's ctrl read after each write. RuntimeError unless the replay
    retraces the run's link angles exactly (else the floor would time another trajectory)."""
    from srarm_twin.core.scenarios import tick_count
    from srarm_twin.validate.harness import run_variants

    n = tick_count(task.duration, task.period)
    run = run_variants(task.variants, task.controller, task.controller_config,
                       task.scenario.reference(np.arange(n) * task.period), period=task.period)
    twin = _floor_twin(task)
    ctrl = twin.batch.bind("ctrl")
    drive = np.empty((run.result.ticks, len(task.variants)))
    for k, u in enumerate(run.recorder.u[:run.result.ticks]):
        if not np.array_equal(twin.angle, run.recorder.q[k]):
            raise RuntimeError(f"{task.scope}: the replayed commands leave the sweep's trajectory at tick {k}")
        twin.apply_command(u)
        drive[k] = ctrl[:, 0]
        twin.advance()
    return drive


def bare_task(task: RunTask, drive: np.ndarray) -> np.ndarray:
    """A sweep task's physics alone: its BatchTwin as `run_variants` builds it, then for each
    tick its drive row (`sweep_drive`, (n, B)) written to ctrl and `Batch.step` of one period
    (held over the period: the sweep's trajectory where a period is one physics step, as at
    1 kHz). Module-level, so a process pool can run it; returns the link angles after the
    last tick, rad (B,)."""
    twin = _floor_twin(task)
    ctrl = twin.batch.bind("ctrl")
    step, nstep = twin.batch.step, twin.substeps
    for row in drive:
        ctrl[:, 0] = row
        step(nstep=nstep)
    return twin.angle


def constant_vs_own_drive(variants: int = 128, duration: float = 2.0, *, block: int = 50) -> dict[str, float]:
    """Why the floor takes the sweep's drive: bare `Batch.step` of one sweep task's BatchTwin
    held at 1 V (the floor before) and of another on `sweep_drive`, alternating every `block`
    ticks in this process (so machine noise reaches both); seconds of stepping each and
    {"ratio": constant / own}."""
    (task,) = sweep_tasks(variants, duration, workers=1)
    drive = sweep_drive(task)
    held, own = _floor_twin(task), _floor_twin(task)
    held.apply_command(1.0)
    ctrl = own.batch.bind("ctrl")
    out = {"constant": 0.0, "own": 0.0}
    for k0 in range(0, len(drive), block):
        rows = drive[k0:k0 + block]
        started = time.perf_counter()
        for _ in rows:
            held.batch.step(nstep=held.substeps)
        middle = time.perf_counter()
        for row in rows:
            ctrl[:, 0] = row
            own.batch.step(nstep=own.substeps)
        out["constant"] += middle - started
        out["own"] += time.perf_counter() - middle
    return {**out, "ratio": out["constant"] / out["own"]}


def _warm(task: RunTask) -> None:
    """A worker's start-up, paid before timing: a small task run both ways (the first task of a
    fresh worker imports and calls for the first time what every later one reuses)."""
    from srarm_twin.validate.sweep import execute_task

    execute_task(task)
    bare_task(task, sweep_drive(task))
    time.sleep(0.5)  # so that each worker takes one


def _timed_floor(tasks: Sequence[RunTask], drives: Sequence[np.ndarray], executor: cf.Executor) -> float:
    started = time.perf_counter()
    for fut in [executor.submit(bare_task, t, d) for t, d in zip(tasks, drives)]:
        fut.result()
    return time.perf_counter() - started


def _timed_sweep(tasks: Sequence[RunTask], executor: cf.Executor) -> float:
    started = time.perf_counter()
    run_tasks(tasks, executor)
    return time.perf_counter() - started


def sweep_vs_floor(variants: int = 256, duration: float = 60.0, *, repeats: int = 2, workers: int = 2,
                   params: str = "lab-arm", controller: str = "afir") -> dict[str, Any]:
    """Wall seconds of the sweep (loop, checks and margins) and of its physics floor
    (`bare_task` for every task on its `sweep_drive`, computed on the pool before timing),
    interleaved on one warmed pool of `workers`;
    {"sweep": [s], "floor": [s], "ratio": [floor / sweep per repeat], "tasks": n, "chunk": B}."""
    tasks = sweep_tasks(variants, duration, params=params, controller=controller, workers=workers)
    out: dict[str, Any] = {"sweep": [], "floor": [], "ratio": [], "tasks": len(tasks),
                           "chunk": max(len(t.variants) for t in tasks)}
    small = dataclasses.replace(tasks[0], variants=tasks[0].variants[:2], duration=0.05)
    with local_executor(workers) as ex:
        list(ex.map(_warm, [small] * workers))
        drives = list(ex.map(sweep_drive, tasks))
        for i in range(repeats):
            for name in (("sweep", "floor") if i % 2 == 0 else ("floor", "sweep")):
                out[name].append(_timed_sweep(tasks, ex) if name == "sweep" else _timed_floor(tasks, drives, ex))
            out["ratio"].append(out["floor"][-1] / out["sweep"][-1])
    return out


def benchmark_validation(*, quick: bool = False) -> list[dict[str, Any]]:
    """The bench plug-in: the sweep's wall time, its physics floor, and floor / sweep (goal >= 0.8).
    Full: 256 variants × 60 s, 2 repeats; quick: 256 variants × 10 s (the same chunks of 128, a
    sixth of the ticks), 2 repeats; at 2 s the per-task set-up, margins and checks weighed three
    times more and the ratio read 0.71 against 1.02 at 20 s. Before timing, the floor's drives take
    one more untimed sweep and replay."""
    variants, duration, repeats = (256, 10.0, 2) if quick else (256, 60.0, 2)
    got = sweep_vs_floor(variants, duration, repeats=repeats)
    ticks = variants * round(duration * 1000)
    what = (f"{variants} variants × {duration:g} s at 1 kHz of lab-arm, AFIR, square wave, checks and margins; "
            f"{got['tasks']} tasks of {got['chunk']} variants on a warmed process pool of 2, interleaved with "
            "the floor")
    return [
        {"key": "validate.sweep", "label": f"validation sweep, {variants} variants × {duration:g} s",
         "values": got["sweep"], "unit": "s", "what": what, **({} if quick else {"target": ("<=", 60.0)})},
        {"key": "validate.per_tick", "label": "validation, per variant-tick (2 cores)",
         "values": [w / ticks * 1e6 for w in got["sweep"]], "unit": "µs",
         "what": "sweep wall time / (variants × ticks)"},
        {"key": "validate.physics", "label": "validation, bare physics floor", "values": got["floor"], "unit": "s",
         "what": ("benchmarks.validate.bare_task on the same pool: each task's BatchTwin built as the harness "
                  "builds it, then Batch.step for every tick on the sweep's own drive, one thread a worker "
                  f"(median {statistics.median(got['floor']):.3g} s)")},
        {"key": "validate.floor_ratio", "label": "  floor / sweep", "values": got["ratio"], "unit": "×",
         "target": (">=", 0.8),
         "what": "bare Batch.step of the same variants and ticks over the sweep's wall, per interleaved repeat"},
    ]
