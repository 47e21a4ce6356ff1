"""Validation runs as tasks for any `concurrent.futures`-style executor.

  tasks = [RunTask(...nominal...), *chunk_tasks(variants, ..., chunks=2)]
  with local_executor(workers=2) as ex:          # or dask_executor("tcp://scheduler:8786")
      results = run_tasks(tasks, ex)             # TaskResult per task, in task order

A task is plain, picklable data; its figures depend only on its variants (any chunking and
executor give the same numbers)."""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import math
import multiprocessing
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from controllers import controller_class

from srarm_twin.core.scenarios import Scenario, tick_count
from srarm_twin.validate.checks import Figure, Limits, measure
from srarm_twin.validate.harness import run_variants
from srarm_twin.validate.margins import (controller_polynomials, discrete_plants, frequency_grid, loop_margins,
                                         loop_responses)
from srarm_twin.validate.spreads import Variant
from srarm_twin.validate.thresholds import Thresholds


@dataclass(frozen=True)
class RunTask:
    """One run: `variants` (one for a single run) on `scenario` for `duration` s.

    controller_config: the controller's full config as TOML text. single: run the one
    variant on a plain Twin (the nominal suite) instead of a BatchTwin. trace_every: ticks
    between the samples of error and command kept for the report's envelopes."""

    scope: str
    variants: tuple[Variant, ...]
    scenario: Scenario
    duration: float
    controller: str
    controller_config: str
    period: float
    thresholds: Thresholds
    limits: Limits
    single: bool = False
    trace_every: int = 10


@dataclass
class TaskResult:
    """What a task sends back: per-variant figures, thinned traces and the final weights.

    traces: {"t": (m,), "r": (m,), "e": (m, B), "u": (m, B)} float32 (t float64).
    margins: per variant {"gain_margin", ..., "angle_rad", ...} (or None), for the report."""

    scope: str
    ids: list[int]
    figures: dict[str, Figure]
    traces: dict[str, np.ndarray]
    final_weights: np.ndarray | None
    margins: list[dict[str, Any] | None]
    ticks: int
    stop: str
    wall_time: float
    loop_response: np.ndarray | None = None
    """(B, m) complex L(e^{jωT}) at `loop_grid(period)` rad/s per variant (None without margins)."""


def execute_task(task: RunTask) -> TaskResult:
    """Run a task and measure it (module-level: picklable for any executor)."""
    n = tick_count(task.duration, task.period)
    refs = task.scenario.reference(np.arange(n) * task.period)
    run = run_variants(task.variants, task.controller, task.controller_config, refs,
                       period=task.period, single=task.single)
    figures = measure(run, task.scenario, task.thresholds, task.limits)
    margin_figures, margin_rows, responses = _margin_figures(task, run.final_weights, refs)
    figures.update(margin_figures)
    k, r = run.result.ticks, run.references   # r: (n,), the scenario's
    sl = slice(0, k, max(1, task.trace_every))
    traces = {"t": np.arange(k)[sl] * task.period, "r": np.asarray(r[sl], dtype=np.float32),
              "e": np.asarray(r[sl, None] - run.recorder.y[sl], dtype=np.float32),
              "u": np.asarray(run.recorder.u[sl], dtype=np.float32)}
    return TaskResult(task.scope, [v.id for v in task.variants], figures, traces, run.final_weights, margin_rows,
                      k, run.result.reason if run.result.completed else f"{run.result.reason}: {run.result.detail}",
                      run.result.wall_time, responses)


def loop_grid(period: float) -> np.ndarray:
    """The frequencies (rad/s) at which tasks sample L for the report's plots."""
    return frequency_grid(period, 300)


def _margin_figures(task: RunTask, weights: np.ndarray | None, refs: np.ndarray
                    ) -> tuple[dict[str, Figure], list[dict[str, Any] | None], np.ndarray | None]:
    """stability (spectral radius < 1), gain_margin (dB), phase_margin (deg) per variant; the
    report's rows per variant (None without a linear form) and L at `loop_grid`, (B, m) complex64 or None."""
    b, th = len(task.variants), task.thresholds
    gm_min, pm_min = (th.gain_margin, th.phase_margin) if task.single else (th.sweep_gain_margin, th.sweep_phase_margin)
    cfg = controller_class(task.controller).config_class.from_toml(task.controller_config)
    r_end = float(refs[-1]) if len(refs) else 0.0   # refs: (n,) V
    angles = [(r_end - v.params.sensor.offset) / v.params.sensor.volts_per_rad for v in task.variants]
    ctls = [controller_polynomials(task.controller, cfg, weights=w, dt=task.period)
            for w in (weights if weights is not None else [None] * b)]
    specs = {"stability": ("spectral_radius", 1.0, "<", ""), "gain_margin": ("gain_margin", gm_min, ">=", "dB"),
             "phase_margin": ("phase_margin", pm_min, ">=", "deg")}   # check: Margins field, threshold, relation, unit
    if any(c is None for c in ctls):
        note = f"no linear form known for controller {task.controller!r}"
        figures = {name: Figure(np.zeros(b), *spec, applicable=False, note=note) for name, (_, *spec) in specs.items()}
        return figures, [None] * b, None
    plants = discrete_plants([v.params for v in task.variants], period=task.period, angles=angles,
                             loop_delays=[v.loop_delay for v in task.variants])
    margins = loop_margins(plants, ctls)
    rows: list[dict[str, Any] | None] = []
    where = []
    for m, plant, ctl, angle in zip(margins, plants, ctls, angles):
        delay_margin = math.radians(m.phase_margin) / m.w_gc if math.isfinite(m.phase_margin) and m.w_gc > 0 else math.inf
        rows.append({**m.to_mapping(), "delay_margin_s": delay_margin if math.isfinite(delay_margin) else None,
                     "angle_rad": angle, "hold_V": plant.hold, "delay_ticks": plant.delay, "controller": ctl.kind,
                     "note": plant.note})
        where.append(f"at q = {angle:.3f} rad (reference {r_end:+.2f} V at the end), delay {plant.delay} ticks, "
                     f"crossovers {m.w_gc:.3g} rad/s (gain), {m.w_pc:.3g} rad/s (phase); {plant.note}")
    figures = {name: Figure(np.array([getattr(m, key) for m in margins]), *spec, where)
               for name, (key, *spec) in specs.items()}
    figures["stability"].note = "value: the largest closed-loop pole modulus"
    return figures, rows, loop_responses(plants, ctls, loop_grid(task.period)).astype(np.complex64)


def chunk_tasks(variants: Sequence[Variant], *, chunks: int, make: Callable[[str, tuple[Variant, ...]], RunTask]
                ) -> list[RunTask]:
    """Split variants into `chunks` near-equal consecutive groups, one task (one BatchTwin) each."""
    chunks = max(1, min(int(chunks), len(variants)))
    bounds = np.linspace(0, len(variants), chunks + 1).round().astype(int)
    return [make(f"chunk{i}", tuple(variants[a:b])) for i, (a, b) in enumerate(zip(bounds[:-1], bounds[1:])) if b > a]


class InlineExecutor(cf.Executor):
    """Runs each task at submit time in this process (no pool): for debugging and tiny runs."""

    def submit(self, fn, /, *args, **kwargs):  # noqa: D102
        future: cf.Future = cf.Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001 - handed to the caller through the future
            future.set_exception(exc)
        return future


#: The environment of a pool's workers: one BLAS thread each (the workers already fill the cores).
WORKER_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@contextlib.contextmanager
def local_executor(workers: int = 2) -> Iterator[cf.Executor]:
    """A process pool of `workers` (spawned, so no thread state is forked); 1 runs inline. os.environ has
    `WORKER_ENV` set while the pool runs (a spawned worker reads it before it imports numpy; the variables a
    user set stay theirs), restored after."""
    if workers <= 1:
        yield InlineExecutor()
        return
    added = {k: v for k, v in WORKER_ENV.items() if k not in os.environ}
    os.environ.update(added)
    try:
        with cf.ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as ex:
            yield ex
    finally:
        for k in added:
            os.environ.pop(k, None)


@contextlib.contextmanager
def dask_executor(address: str, *, timeout: float = 30.0) -> Iterator[cf.Executor]:
    """A Dask distributed cluster's executor (`Client(address).get_executor()`); closed after.
    timeout: seconds to wait for the scheduler."""
    try:
        from distributed import Client
    except ImportError as exc:  # pragma: no cover - a dependency of the project
        raise RuntimeError(f"--dask needs the 'distributed' package (pip install 'dask[distributed]'): {exc}") from None
    try:
        client = Client(address, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError) as exc:
        raise OSError(f"cannot reach the Dask scheduler at {address!r}: {exc}") from None
    with client:   # closed after
        yield client.get_executor(pure=False)


def run_tasks(tasks: Sequence[RunTask], executor: cf.Executor, *,
              progress: Callable[[int, int, TaskResult], None] | None = None) -> list[TaskResult]:
    """Submit every task, wait for all; results in task order. progress(done, total, result)."""
    futures = {executor.submit(execute_task, t): i for i, t in enumerate(tasks)}
    results: list[Any] = [None] * len(tasks)
    try:
        for done, fut in enumerate(cf.as_completed(futures), 1):
            results[futures[fut]] = fut.result()
            if progress is not None:
                progress(done, len(tasks), results[futures[fut]])
    except BaseException:
        for fut in futures:
            fut.cancel()
        raise
    return results
