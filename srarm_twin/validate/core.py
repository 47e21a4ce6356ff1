"""The scenario suite on the nominal twin and a Monte-Carlo robustness sweep, every check
pass/fail with its worst case.

  result = validate(ValidationConfig(controller="afir", params="lab-arm", variants=256))
  result.passed, result.failed           # ["sweep/square/steady_state", ...]
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import math
import os
import platform
import shlex
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np
import scipy

from controllers import make_controller

from srarm_twin import __version__
from srarm_twin.validate.interlock import SCHEMA, code_hash, config_hash, params_hash
from srarm_twin.core.params import TwinParams, load_params
from srarm_twin.core.scenarios import Scenario, ScenarioError, check_duration, check_rate, scenario, tick_count
from srarm_twin.core.userinput import read_toml
from srarm_twin.validate.checks import Check, Figure, Limits, judge
from srarm_twin.validate.harness import run_variants
from srarm_twin.validate.spreads import (Spread, Variant, load_spreads, nominal_variant, sample_variants,
                                         spreads_from_mapping)
from srarm_twin.validate.sweep import RunTask, TaskResult, chunk_tasks, dask_executor, local_executor, run_tasks
from srarm_twin.validate.thresholds import Thresholds, load_thresholds

SUITE = ("square", "sine", "sampled-sine", "time-varying", "step")
"""The named scenarios every controller runs on the nominal twin."""


#: The largest robustness set (variants) a validation runs: every variant's run is held in memory.
MAX_VARIANTS = 4096


@dataclass(frozen=True)
class ValidationConfig:
    """What to validate and how hard.

    controller: "afir" | "pid" | "none" | "module:Class". controller_config: TOML path, text or
    mapping (None: defaults). params: preset or TOML file (the nominal twin). suite: named
    scenarios on the nominal twin; user_scenarios: a TOML file of more. duration: overrides the
    suite's durations, s. variants, seed: the robustness set. spreads: TOML file or mapping.
    thresholds: TOML file, mapping or Thresholds. sweep_scenario, sweep_duration: what the
    variants run. rate: Hz. workers: local processes (1: inline). chunks: sweep tasks (None: one
    per worker, ≥ ~32 variants each; Dask: 64 a task). dask: a scheduler address."""

    controller: str = "afir"
    controller_config: str | Mapping[str, Any] | None = None
    params: str = "lab-arm"
    suite: tuple[str, ...] = SUITE
    user_scenarios: str | None = None
    duration: float | None = None
    variants: int = 256
    seed: int = 0
    spreads: str | Mapping[str, Any] | None = None
    thresholds: str | Mapping[str, Any] | Thresholds | None = None
    sweep_scenario: str = "square"
    sweep_duration: float = 60.0
    rate: float = 1000.0
    workers: int = 2
    chunks: int | None = None
    dask: str | None = None
    command_line: str = field(default_factory=lambda: shlex.join(sys.argv))

    def __post_init__(self) -> None:
        if not (isinstance(self.variants, int) and self.variants >= 0):
            raise ValueError(f"variants must be an integer >= 0, got {self.variants!r}")
        if self.variants > MAX_VARIANTS:
            raise ValueError(f"variants must be at most {MAX_VARIANTS} (the sweep holds every variant's run "
                             f"in memory), got {self.variants}")
        check_rate(self.rate, what="rate")          # limits: scenarios.LIMITS_HELP
        tick_count(check_duration(self.sweep_duration, what="sweep_duration"), 1.0 / self.rate)
        if self.duration is not None:
            tick_count(check_duration(self.duration, what="duration"), 1.0 / self.rate)
        if not (isinstance(self.workers, int) and self.workers >= 1):
            raise ValueError(f"workers must be an integer >= 1, got {self.workers!r}")
        if self.chunks is not None and not (isinstance(self.chunks, int) and self.chunks >= 1):
            raise ValueError(f"chunks must be an integer >= 1, got {self.chunks!r}")
        object.__setattr__(self, "suite", tuple(self.suite))


@dataclass
class ValidationResult:
    """Every check and what it was computed from; `passed` when every applicable check passed."""

    config: ValidationConfig
    params: TwinParams
    controller_name: str
    controller_toml: str
    params_toml: str
    thresholds: Thresholds
    spreads: dict[str, Spread]
    variants: list[Variant]
    checks: list[Check]
    results: dict[str, TaskResult]
    scenarios: dict[str, Scenario]
    period: float
    wall_time: float
    sweep_wall_time: float
    chunks: int = 0
    worst_variant: Variant | None = None

    @property
    def passed(self) -> bool:
        """Every check passed, and there was at least one (an empty validation shows nothing)."""
        return bool(self.checks) and all(c.passed for c in self.checks)

    @property
    def failed(self) -> list[str]:
        return [c.key for c in self.checks if not c.passed]

    @property
    def hashes(self) -> dict[str, str]:
        return {"controller_config": config_hash(self.controller_toml), "params": params_hash(self.params_toml)}

    @property
    def sweep(self) -> TaskResult | None:
        """The merged sweep run (None without variants)."""
        return next((r for s, r in self.results.items() if s.startswith("sweep/")), None)


def load_user_scenarios(path: str | os.PathLike) -> list[Scenario]:
    """Scenarios from a TOML file: [[scenario]] tables, or one scenario at the top level."""
    data = read_toml(path, what="scenario", error=ScenarioError)
    tables = data.get("scenario")
    if isinstance(tables, list):
        extra = set(data) - {"scenario"}
        if extra:
            raise ScenarioError(f"{path}: top-level keys {sorted(extra)} beside [[scenario]] tables")
        return [Scenario.from_mapping(t, origin=f"{path} [[scenario]] #{i}") for i, t in enumerate(tables)]
    return [Scenario.from_mapping(data, origin=str(path))]


def plan(config: ValidationConfig) -> tuple[list[RunTask], list[RunTask], ValidationResult]:
    """The nominal tasks, the sweep tasks and the result they fill (resolved inputs, no checks yet)."""
    period = 1.0 / config.rate
    params = load_params(config.params)
    ctoml = make_controller(config.controller, config.controller_config, dt=period).config_toml()  # every field
    th = config.thresholds
    th = th if isinstance(th, Thresholds) else (Thresholds.from_mapping(th) if isinstance(th, Mapping) else
                                                load_thresholds(th))
    spreads = (spreads_from_mapping(config.spreads) if isinstance(config.spreads, Mapping) else
               load_spreads(config.spreads))
    limits = Limits.of(params, th)
    suite = [scenario(s) for s in config.suite]
    if config.user_scenarios:
        suite += load_user_scenarios(config.user_scenarios)
    names = [s.name for s in suite]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ScenarioError(f"scenario names must be unique, {dup} appear twice")
    sweep_sc = scenario(config.sweep_scenario)
    nominal = nominal_variant(params)

    def task(scope: str, variants: tuple[Variant, ...], sc: Scenario, duration: float, single: bool) -> RunTask:
        return RunTask(scope, variants, sc, duration, config.controller, ctoml, period, th, limits, single=single,
                       trace_every=max(1, round(0.01 / period)))

    nominal_tasks = [task(f"nominal/{sc.name}", (nominal,), sc, config.duration or sc.duration, True) for sc in suite]
    variants = sample_variants(params, spreads, config.variants, seed=config.seed)
    # one chunk per worker, but at least ~32 variants a chunk (a batch step has a fixed per-tick cost)
    chunks = config.chunks or (math.ceil(config.variants / 64) if config.dask else
                               max(1, min(config.workers, math.ceil(config.variants / 32))))
    sweep_tasks = chunk_tasks(variants, chunks=chunks,
                              make=lambda tag, vs: task(f"sweep/{sweep_sc.name}#{tag}", vs, sweep_sc,
                                                        config.sweep_duration, False)) if variants else []
    result = ValidationResult(config=config, params=params, controller_name=config.controller, controller_toml=ctoml,
                              params_toml=params.to_toml(), thresholds=th, spreads=spreads, variants=variants,
                              checks=[], results={}, scenarios={s.name: s for s in [*suite, sweep_sc]}, period=period,
                              wall_time=0.0, sweep_wall_time=0.0, chunks=len(sweep_tasks))
    return nominal_tasks, sweep_tasks, result


def validate(config: ValidationConfig, *, executor: Any = None,
             progress: Callable[[int, int, str], None] | None = None) -> ValidationResult:
    """Run the suite and the sweep and judge every check.

    executor: a concurrent.futures-style executor (None: a spawned process pool of config.workers,
    or Dask at config.dask; a calling script needs the `if __name__ == "__main__":` guard).
    progress(done, total, label): as each task finishes."""
    started = time.perf_counter()
    nominal_tasks, sweep_tasks, result = plan(config)
    tasks = [*sweep_tasks, *nominal_tasks]  # the long ones first
    report = (lambda d, n, r: progress(d, n, r.scope)) if progress else None
    sweep_started = time.perf_counter()
    with (contextlib.nullcontext(executor) if executor is not None else
          dask_executor(config.dask) if config.dask else local_executor(config.workers)) as ex:
        by_scope = {r.scope: r for r in run_tasks(tasks, ex, progress=report)}
    result.sweep_wall_time = time.perf_counter() - sweep_started
    for t in nominal_tasks:
        result.results[t.scope] = by_scope[t.scope]
        result.checks += judge(by_scope[t.scope].figures, [nominal_variant(result.params)], scope=t.scope)
    if sweep_tasks:
        scope = f"sweep/{sweep_tasks[0].scenario.name}"
        result.results[scope] = sweep = merge_results(scope, [by_scope[t.scope] for t in sweep_tasks])
        by_id = {v.id: v for v in result.variants}
        result.checks += judge(sweep.figures, [by_id[i] for i in sweep.ids], scope=scope)
    result.wall_time = time.perf_counter() - started
    if sweep_tasks:
        result.worst_variant = worst_variant(result)
    return result


def merge_results(scope: str, parts: Sequence[TaskResult]) -> TaskResult:
    """One TaskResult over the chunks of a sweep (variants in chunk order)."""
    first = parts[0]
    figures: dict[str, Figure] = {}
    for name, fig in first.figures.items():
        figs = [p.figures[name] for p in parts]
        where = None if any(f.where is None for f in figs) else [w for f in figs for w in f.where]
        figures[name] = dataclasses.replace(fig, values=np.concatenate([f.values for f in figs]), where=where,
                                            applicable=all(f.applicable for f in figs))
    m = min(len(p.traces["t"]) for p in parts)
    traces = {"t": first.traces["t"][:m], "r": first.traces["r"][:m],
              "e": np.concatenate([p.traces["e"][:m] for p in parts], axis=1),
              "u": np.concatenate([p.traces["u"][:m] for p in parts], axis=1)}
    weights = None if any(p.final_weights is None for p in parts) else np.vstack([p.final_weights for p in parts])
    loops = None if any(p.loop_response is None for p in parts) else np.vstack([p.loop_response for p in parts])
    return TaskResult(scope, [i for p in parts for i in p.ids], figures, traces, weights,
                      [row for p in parts for row in p.margins], min(p.ticks for p in parts),
                      "; ".join(sorted({p.stop for p in parts})), max(p.wall_time for p in parts), loops)


def worst_variant(result: ValidationResult) -> Variant | None:
    """The variant furthest past (or nearest to) its thresholds over the sweep's checks."""
    sweep = result.sweep
    if sweep is None or not sweep.ids:
        return None
    score = np.zeros(len(sweep.ids))
    for fig in sweep.figures.values():
        if not fig.applicable or fig.threshold == 0:
            continue
        v = np.nan_to_num(fig.values.astype(float), nan=np.inf, posinf=1e6, neginf=-1e6)
        if np.ptp(v) <= 1e-12 * max(abs(fig.threshold), 1.0):
            continue  # every variant alike (all saturate at the DAQ range, say): says nothing of which is worst
        # margins (>=): how far below the threshold (1 = on it), relative to the threshold's size
        s = 1.0 + (fig.threshold - v) / max(abs(fig.threshold), 1e-9) if fig.relation == ">=" else v / fig.threshold
        score = np.maximum(score, s)
    by_id = {v.id: v for v in result.variants}
    return by_id[sweep.ids[int(np.argmax(score))]]


def rerun_variant(result: ValidationResult, variant: Variant):
    """The variant alone, on a Twin, on the sweep scenario: its full-rate arrays for the report."""
    sweep_sc = result.scenarios[result.sweep.scope.split("/", 1)[1]]
    n = tick_count(result.config.sweep_duration, result.period)
    refs = sweep_sc.reference(np.arange(n) * result.period)
    return run_variants([variant], result.controller_name, result.controller_toml, refs, period=result.period,
                        single=True)


def software_versions() -> dict[str, str]:
    out = {"srarm_twin": __version__, "python": platform.python_version(), "numpy": np.__version__,
           "scipy": scipy.__version__, "mujoco": mujoco.__version__, "platform": platform.platform()}
    with contextlib.suppress(ImportError):   # the optional cluster extra
        import distributed
        out["distributed"] = distributed.__version__
    return out


def to_record(result: ValidationResult) -> dict[str, Any]:
    """validation.json: every check, the worst variants, hashes, spreads, seed, versions."""
    cfg = result.config
    scopes: dict[str, dict[str, Any]] = {}
    for c in result.checks:
        s = scopes.setdefault(c.scope, {"passed": True, "checks": []})
        s["checks"].append(c.to_mapping())
        s["passed"] &= c.passed
    for scope, s in scopes.items():   # every check's scope is a run's
        r, nominal = result.results[scope], scope.startswith("nominal/")
        s.update(ticks=r.ticks, stop=r.stop, wall_time=r.wall_time,
                 scenario=result.scenarios[scope.split("/", 1)[1].split("#")[0]].to_mapping(),
                 duration=r.ticks * result.period)
        if nominal and r.margins and r.margins[0] is not None:
            s["margins"] = r.margins[0]
        if nominal and r.final_weights is not None:
            s["final_weights"] = r.final_weights[0].tolist()
    sweep = result.sweep
    record: dict[str, Any] = {
        "schema": SCHEMA,
        "passed": result.passed,
        "failed": result.failed,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "command_line": cfg.command_line,
        "hashes": result.hashes,
        "code": code_hash(result.controller_name),
        "controller": {"name": result.controller_name, "config_toml": result.controller_toml},
        "params": {"name": result.params.name, "source": cfg.params, "toml": result.params_toml},
        "rate_hz": cfg.rate,
        "seed": cfg.seed,
        "variants": len(result.variants),
        "spreads": {name: s.to_mapping() for name, s in sorted(result.spreads.items())},
        "thresholds": result.thresholds.to_mapping(),
        "limits": dataclasses.asdict(Limits.of(result.params, result.thresholds)),
        "sweep": {"scenario": cfg.sweep_scenario, "duration": cfg.sweep_duration, "variants": len(result.variants),
                  "chunks": result.chunks, "executor": f"dask {cfg.dask}" if cfg.dask else
                  (f"process pool of {cfg.workers}" if cfg.workers > 1 else "inline"),
                  "wall_time": result.sweep_wall_time},
        "scopes": scopes,
        "checks": [c.to_mapping() for c in result.checks],
        "worst_variant": None if result.worst_variant is None else {
            "id": result.worst_variant.id, "values": dict(result.worst_variant.values)},
        "versions": software_versions(),
        "wall_time": result.wall_time,
    }
    if sweep is not None and sweep.margins and any(m is not None for m in sweep.margins):
        record["sweep"]["margins"] = {str(i): m for i, m in zip(sweep.ids, sweep.margins)}
    return record
