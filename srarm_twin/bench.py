"""The benchmark behind `srarm-twin bench`: the twin's speed as ratios against bare MuJoCo.

  report = run_benchmarks(BenchSettings.quick_settings())
  print(format_table(report))            # or json.dumps(report.to_dict())

Every figure is a median over repeats with the min–max beside it, and each row says what was
measured. Speeds are also given as ratios against bare MuJoCo stepping the same compiled
model in the same process, the two interleaved repeat by repeat, so machine noise (a shared
2-core box) hits both and the ratio holds where the absolute number does not.

Rows measured here: the closed-loop twin run (AFIR, logging on and off) against a bare
`mujoco.mj_step` loop; where a closed-loop tick goes (the same ticks built up stage by
stage: physics, DAQ I/O, controller, safety, loop, ground truth, log); the AFIR step alone (one copy, and a batch); the batched closed loop
(`BatchTwin` on `mujoco.batch`) against bare `Batch.step` with the same threads; the logging
overhead; what `BatchTwin.truth()` costs per tick.

Plug-ins: rows of other features (rendering, validation, the real-time clock, calibration)
come from a function their module offers; `PLUGINS` (srarm_twin.bench_plugins) names each
one, "module:function". The contract, for the authors of those modules::

    def benchmark_render(*, quick: bool = False) -> Mapping | Sequence[Mapping] | Row | float:
        ...

  - quick=True must finish in a few seconds (the smoke test runs it); the full run may take
    a minute or two.
  - Return one row as a mapping: {"values": [one float per repeat] (or "value": x),
    "unit": "fps", "what": "what was measured, how many repeats", optional "label" and
    "target": (">=", 30.0)}; several rows as a sequence of such mappings (or {"rows": [...]});
    or a flat mapping of named figures, e.g. {"p50_us": 12.0, "p99_us": 40.0, "max_us": 90.0,
    "overruns": 0}, one row each (units read from the suffix _us, _ms, _s, _fps; a key
    "what" is taken as the description of them all). A bare float or a list of floats is
    one row in the plug-in's default unit. Raising is reported in the row, never fatal.

  The functions: render `srarm_twin.render:benchmark_render`; validation
  `srarm_twin.validate.bench:benchmark_validation` (256 variants × 60 s); clock
  `hardware.realtime:benchmark_clock` (lateness p50/p99/max and overruns over 10 s at 1 kHz);
  calibration `srarm_twin.calibrate:benchmark_calibration` (two 10 s recordings). One that is
  missing or raises is an "error" row naming it.

Every row carries the command that measures it again (`Row.command`, "command" in --json),
its target where the project has one, and whether the median meets it ("target_met").
"""

from __future__ import annotations

import dataclasses
import os
import platform
import statistics
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from .bench_plugins import PLUGINS, Plugin, plugin_rows
from .bench_report import Report, Row, format_table
from .userinput import did_you_mean

__all__ = ["GROUPS", "PLUGINS", "BenchSettings", "Plugin", "Report", "Row", "format_table", "plugin_rows",
           "run_benchmarks"]

GROUPS = ("closed_loop", "breakdown", "afir", "batch", "render", "validate", "clock", "calibrate")


@dataclass(frozen=True)
class BenchSettings:
    """How long and how often to measure. Defaults: the full run (a minute or two)."""

    preset: str = "thesis-square"
    scenario: str = "square"
    duration: float = 20.0        # closed-loop run, simulated s (long enough to amortise the log's
    repeats: int = 5              #   start and close: the process writer's child takes ~0.5 s)
    afir_calls: int = 20000       # AFIR single-copy calls per repeat (a tenth of it for the batch)
    batch: int = 1024             # B of the batched rows
    batch_ticks: int = 100        # ticks per batched repeat
    batch_repeats: int = 11
    nthread: int = 0              # mujoco.batch threads, 0: all CPUs
    groups: tuple[str, ...] = GROUPS
    quick: bool = False

    def __post_init__(self) -> None:
        for name in ("repeats", "afir_calls", "batch", "batch_ticks", "batch_repeats"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"BenchSettings.{name} must be an integer >= 1, got {value!r}")
        if not (self.duration > 0):
            raise ValueError(f"BenchSettings.duration must be > 0 s, got {self.duration!r}")
        unknown = [g for g in self.groups if g not in GROUPS]
        if unknown:
            hint = did_you_mean(unknown[0], GROUPS)
            raise ValueError(f"unknown bench group {unknown[0]!r}{hint} (groups: {', '.join(GROUPS)})")

    @classmethod
    def quick_settings(cls, **overrides: Any) -> BenchSettings:
        """Shorter runs, the same rows: under 20 s in all on a 2-core machine, for the smoke test.
        The batch stays large enough (256) for mujoco.batch's threads to pay as they do at 1024,
        and three repeats give a median; the plug-ins run their own quick forms."""
        values = dict(duration=2.0, repeats=3, afir_calls=2000, batch=256, batch_ticks=40, batch_repeats=3,
                      quick=True)
        values.update(overrides)
        return cls(**values)



# --------------------------------------------------------------------------- timing helpers
def _timed(fn: Callable[[], Any]) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def bare_mj_step(model: mujoco.MjModel, steps: int) -> float:
    """Seconds for `steps` calls of mujoco.mj_step on a fresh MjData of model, from a Python loop."""
    data = mujoco.MjData(model)
    step = mujoco.mj_step
    t0 = time.perf_counter()
    for _ in range(steps):
        step(model, data)
    return time.perf_counter() - t0


def _prepared(settings: BenchSettings):
    from .experiment import RunConfig, prepare

    return prepare(RunConfig(scenario=settings.scenario, params=settings.preset, duration=settings.duration,
                             seed=0, plots=False, command_line="srarm-twin bench"))


def closed_loop_run(settings: BenchSettings, *, log: bool) -> tuple[float, int, mujoco.MjModel]:
    """One closed-loop twin run as `srarm-twin run` makes it (AFIR, SafetyStage, lockstep clock),
    logging to a temporary MCAP file when log. Returns (seconds of run_loop and the log's
    close, ticks, the twin's compiled model); building and the log's header are not timed."""
    from hardware import SafetyStage

    from .experiment import RunConfig, run_metadata
    from .loop import run_loop
    from .model import build_spec
    from .runlog import RunLogger
    from .twin_daq import open_twin_daq

    prep = _prepared(settings)
    daq = open_twin_daq(prep.params, prep.period)
    with daq, tempfile.TemporaryDirectory(prefix="srarm-bench-") as tmp:
        clock = daq.native_clock(prep.period)
        safety = SafetyStage(daq.output_range)
        if log:
            config = RunConfig(scenario=settings.scenario, params=settings.preset, duration=settings.duration,
                               seed=0, command_line="srarm-twin bench", out=Path(tmp))
            logger = RunLogger(Path(tmp) / "run.mcap", period=prep.period, metadata=run_metadata(prep, daq, config),
                               attachments={"srarm.xml": build_spec(prep.params).to_xml()})
            t0 = time.perf_counter()
            with logger:
                result = run_loop(prep.controller, daq, clock, prep.references, safety=safety, recorder=logger)
            wall = time.perf_counter() - t0
        else:
            t0 = time.perf_counter()
            result = run_loop(prep.controller, daq, clock, prep.references, safety=safety)
            wall = time.perf_counter() - t0
    if not result.completed:
        raise RuntimeError(f"bench run stopped early: {result.reason} ({result.detail})")
    return wall, result.ticks, daq.twin.model


# --------------------------------------------------------------------------- the rows measured here
def closed_loop_rows(settings: BenchSettings, progress: Callable[[str], None] = lambda _: None) -> list[Row]:
    """Closed loop with and without the log, and the bare mj_step loop, interleaved."""
    from .twin_daq import open_twin_daq

    prep = _prepared(settings)
    twin = open_twin_daq(prep.params, prep.period).twin
    ticks, steps = len(prep.references), len(prep.references) * twin.substeps
    times: dict[str, list[float]] = {"log": [], "nolog": [], "bare": []}
    for i in range(settings.repeats):
        progress(f"closed loop, repeat {i + 1}/{settings.repeats}")
        order = ["log", "nolog", "bare"]
        for name in order[i % 3:] + order[:i % 3]:  # rotated, so drift reaches all three alike
            if name == "bare":
                times[name].append(bare_mj_step(twin.model, steps))
            else:
                times[name].append(closed_loop_run(settings, log=name == "log")[0])
    bare, log, nolog = (np.array(times[k]) for k in ("bare", "log", "nolog"))
    run = (f"{settings.scenario} on {settings.preset}, {settings.duration:g} s = {ticks} ticks, "
           f"{settings.repeats} repeats")
    integ = f"{mujoco.mjtIntegrator(twin.model.opt.integrator).name.removeprefix('mjINT_')}, " \
            f"{twin.model.opt.timestep * 1e3:g} ms, {twin.model.nv} DoF"
    return [
        Row("closed_loop.log", "closed loop, AFIR, logging on", "ticks/s", ticks / log,
            f"run_loop + RunLogger (MCAP, temp dir) incl. its close; {run}"),
        Row("closed_loop.log_ratio", "  ratio to bare mj_step loop", "×", bare / log,
            f"same compiled model, {steps} mj_step calls ({integ}), interleaved", target=(">=", 0.5)),
        Row("closed_loop.nolog", "closed loop, AFIR, no log", "ticks/s", ticks / nolog,
            f"run_loop without a recorder (so no twin.truth() either); {run}"),
        Row("closed_loop.nolog_ratio", "  ratio to bare mj_step loop", "×", bare / nolog,
            "same as above, without the log"),
        Row("closed_loop.bare", "bare mujoco.mj_step loop", "steps/s", steps / bare,
            f"for _ in range(n): mj_step(m, d); {integ}"),
        Row("logging.overhead", "logging overhead", "×", log / nolog,
            "wall with the log / without (the log's cost includes twin.truth() each tick)"),
    ]


class _NullRecorder:
    """A recorder that keeps nothing: what the loop pays for truth() and controller.state."""

    def record(self, *args: Any) -> None:
        pass

    def stopped(self, *args: Any) -> None:
        pass


def breakdown_rows(settings: BenchSettings, progress: Callable[[str], None] = lambda _: None) -> list[Row]:
    """Where a closed-loop tick goes: the same ticks built up stage by stage (µs per tick)."""
    from hardware import SafetyStage

    from .loop import run_loop
    from .twin_daq import open_twin_daq

    def setup():
        prep = _prepared(settings)
        daq = open_twin_daq(prep.params, prep.period)
        return prep, daq, daq.twin, prep.references.tolist()

    def bare():
        prep, daq, twin, refs = setup()
        return bare_mj_step(twin.model, len(refs) * twin.substeps)

    def advance():
        prep, daq, twin, refs = setup()
        adv = twin.advance
        t0 = time.perf_counter()
        for _ in refs:
            adv()
        return time.perf_counter() - t0

    def daq_io(control: bool, safety: bool):
        prep, daq, twin, refs = setup()
        adv, read, write, step = twin.advance, daq.read, daq.write, prep.controller.step
        stage = SafetyStage(daq.output_range)
        check, cond = stage.check_measurement, stage.filter_command
        t0 = time.perf_counter()
        for k, r in enumerate(refs):
            y = read()
            if safety:
                check(k, y)
            u = step(r, y) if control else 0.0
            write(cond(k, u) if safety else u)
            adv()
        return time.perf_counter() - t0

    def loop(recorder: bool):
        prep, daq, twin, refs = setup()
        rec = _NullRecorder() if recorder else None
        t0 = time.perf_counter()
        run_loop(prep.controller, daq, daq.native_clock(prep.period), prep.references,
                 safety=SafetyStage(daq.output_range), recorder=rec)
        return time.perf_counter() - t0

    stages = [
        ("bare", "bare mj_step", "for _ in range(n): mj_step(m, d)", bare),
        ("advance", "+ Twin.advance", "the lockstep clock's physics call", advance),
        ("io", "+ DAQ read/write", "TwinDAQ.read (sensor chain, ADC) and write (DAC, amplifier), no control",
         lambda: daq_io(False, False)),
        ("control", "+ AFIR step", "controller.step(r, y) between read and write", lambda: daq_io(True, False)),
        ("safety", "+ safety stage", "SafetyStage.check_measurement and filter_command", lambda: daq_io(True, True)),
        ("loop", "= run_loop, no recorder", "the project loop itself (clock.tick, bookkeeping)",
         lambda: loop(False)),
        ("truth", "+ truth() and state", "run_loop with a recorder that keeps nothing: twin.truth() and "
         "controller.state each tick", lambda: loop(True)),
    ]
    ticks = len(_prepared(settings).references)
    times: dict[str, list[float]] = {key: [] for key, *_ in stages}
    times["log"] = []
    for i in range(settings.repeats):
        progress(f"tick breakdown, repeat {i + 1}/{settings.repeats}")
        order = list(range(len(stages) + 1))
        order = order[i % len(order):] + order[:i % len(order)]
        for j in order:
            if j == len(stages):
                times["log"].append(closed_loop_run(settings, log=True)[0])
            else:
                times[stages[j][0]].append(stages[j][3]())
    rows, previous = [], None
    stages.append(("log", "= run_loop + RunLogger", "the whole logged run (its encoding and close included)", None))
    for key, label, what, _ in stages:
        per_tick = np.array(times[key]) / ticks * 1e6
        median = float(np.median(per_tick))
        step = f"; +{median - previous:.2f} µs over the row above" if previous is not None else ""
        rows.append(Row(f"breakdown.{key}", f"tick: {label}", "µs/tick", per_tick, what + step))
        previous = median
    return rows


def afir_rows(settings: BenchSettings, progress: Callable[[str], None] = lambda _: None) -> list[Row]:
    """The AFIR step alone: one copy (python floats) and a batch of B ((B,) arrays)."""
    from controllers import make_controller

    rng = np.random.default_rng(0)
    n = settings.afir_calls
    nb = max(1, n // 10)
    b = settings.batch
    refs = np.where(np.arange(n) % 4000 < 2000, 4.0, -4.0)
    ys = (refs * 0.8 + rng.normal(0.0, 0.2, n)).tolist()
    refs = refs.tolist()
    rb = np.full(b, 4.0)
    yb = [rb * 0.8 + rng.normal(0.0, 0.2, b) for _ in range(16)]
    single, batch = [], []
    for i in range(settings.repeats):
        progress(f"AFIR step, repeat {i + 1}/{settings.repeats}")
        ctl = make_controller("afir", None, dt=1e-3)
        step = ctl.step
        t0 = time.perf_counter()
        for r, y in zip(refs, ys):
            step(r, y)
        single.append((time.perf_counter() - t0) / n * 1e6)
        ctl = make_controller("afir", None, dt=1e-3, batch=b)
        step = ctl.step
        t0 = time.perf_counter()
        for k in range(nb):
            step(rb, yb[k % 16])
        batch.append((time.perf_counter() - t0) / nb * 1e6)
    return [
        Row("afir.single", "AFIR step, single copy", "µs", single,
            f"controller.step(r, y) on python floats, N = 10 taps; {n} calls × {settings.repeats} repeats"),
        Row("afir.batch", f"AFIR step, B = {b}", "µs", batch,
            f"one step of {b} copies on (B,) arrays (≈ {statistics.median(batch) * 1e3 / b:.0f} ns a copy); "
            f"{nb} calls × {settings.repeats} repeats"),
    ]


def batch_rows(settings: BenchSettings, progress: Callable[[str], None] = lambda _: None) -> list[Row]:
    """The batched closed loop (BatchTwin, AFIR, run_loop) against bare Batch.step, interleaved."""
    from controllers import make_controller

    from .loop import run_loop
    from .params import load_params
    from .scenarios import scenario
    from .twin import BatchTwin
    from .twin_daq import TwinDAQ

    b, n = settings.batch, settings.batch_ticks
    progress(f"batched closed loop: compiling {b} variants")
    params = load_params(settings.preset)
    bt = BatchTwin([params] * b, control_period=1e-3, nthread=settings.nthread)
    refs = np.repeat(scenario(settings.scenario).reference(np.arange(n) * 1e-3)[:, None], b, axis=1)
    loop_t, bare_t = [], []
    for i in range(settings.batch_repeats):
        progress(f"batched closed loop, repeat {i + 1}/{settings.batch_repeats}")
        for name in (("loop", "bare") if i % 2 == 0 else ("bare", "loop")):
            bt.reset()
            if name == "bare":
                step = bt.batch.step
                nstep = bt.substeps
                t0 = time.perf_counter()
                for _ in range(n):
                    step(nstep=nstep)
                bare_t.append(time.perf_counter() - t0)
            else:
                ctl = make_controller("afir", None, dt=1e-3, batch=b)
                daq = TwinDAQ(bt)
                result = run_loop(ctl, daq, daq.native_clock(1e-3), refs)
                if not result.completed:
                    raise RuntimeError(f"batched bench run stopped early: {result.reason} ({result.detail})")
                loop_t.append(result.wall_time)
    truth_t = []
    calls = max(2, min(20, n // 10))
    for _ in range(calls):
        truth_t.append(_timed(bt.truth) * 1e3)
    loop, bare = np.array(loop_t), np.array(bare_t)
    threads = bt.batch.nthread
    what = f"B = {b} copies of {settings.preset}, {n} ticks × {settings.batch_repeats} repeats, {threads} threads"
    return [
        Row("batch.loop", f"batched closed loop, B = {b}, AFIR", "env-steps/s", n * b / loop,
            f"run_loop over BatchTwin (mujoco.batch), no recorder; {what}"),
        Row("batch.loop_ratio", "  ratio to bare Batch.step", "×", bare / loop,
            f"Batch.step on the same Batch, same {threads} threads, interleaved", target=(">=", 0.8)),
        Row("batch.bare", f"bare Batch.step, B = {b}", "env-steps/s", n * b / bare, what),
        Row("batch.truth", f"BatchTwin.truth(), B = {b}", "ms/tick", truth_t,
            f"ground truth of the batch once (what a recorder costs a batched tick); {calls} calls"),
    ]


# --------------------------------------------------------------------------- the whole run
def environment_header(settings: BenchSettings) -> dict[str, str]:
    """Machine and software facts that move the numbers (BLAS and its env included)."""
    header = {
        "python": platform.python_version(),
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "cpus": f"{len(os.sched_getaffinity(0)) if hasattr(os, 'sched_getaffinity') else os.cpu_count()}",
        "machine": f"{platform.machine()} {platform.processor() or platform.system()}".strip(),
        "preset": settings.preset,
        "scenario": settings.scenario,
    }
    try:
        blas = np.show_config(mode="dicts")["Build Dependencies"]["blas"]
        header["blas"] = f"{blas.get('name', '?')} {blas.get('version', '')}".strip()
    except Exception:  # noqa: BLE001 - numpy without that API
        header["blas"] = "unknown"
    env = [f"{k}={os.environ[k]}" for k in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE", "OPENBLAS_NUM_THREADS",
                                            "OMP_NUM_THREADS") if k in os.environ]
    header["blas_env"] = (", ".join(env) + " (OPENBLAS_CORETYPE/L2_SIZE slow numpy's BLAS kernels here)"
                          if env else "none set")
    return header


def reproduce_command(settings: BenchSettings, group: str) -> str:
    """The `srarm-twin bench` command line that measures group's rows again with settings."""
    base = BenchSettings.quick_settings() if settings.quick else BenchSettings()
    parts = ["srarm-twin", "bench", "--json", "--only", group] + (["--quick"] if settings.quick else [])
    for name, flag in (("preset", "--preset"), ("repeats", "--repeats"), ("batch", "--batch"),
                       ("nthread", "--threads")):
        if getattr(settings, name) != getattr(base, name):
            parts += [flag, str(getattr(settings, name))]
    return " ".join(parts)


def run_benchmarks(settings: BenchSettings | None = None, *,
                   progress: Callable[[str], None] = lambda _: None) -> Report:
    """Measure every group in settings.groups; rows in GROUPS order."""
    settings = settings or BenchSettings()
    started = time.perf_counter()
    rows: list[Row] = []
    measured = {"closed_loop": closed_loop_rows, "breakdown": breakdown_rows, "afir": afir_rows,
                "batch": batch_rows}
    for group in GROUPS:
        if group not in settings.groups:
            continue
        if group in measured:
            try:
                found = measured[group](settings, progress)
            except Exception as exc:  # noqa: BLE001 - reported in the table; the other rows still run
                found = [Row(group, f"{group.replace('_', ' ')} rows", status="error",
                             what=f"{type(exc).__name__}: {exc}")]
        else:
            plugin = next(p for p in PLUGINS if p.group == group)
            progress(f"{plugin.label}" + (" (its quick form)" if settings.quick else ""))
            found = plugin_rows(plugin, quick=settings.quick)
        command = reproduce_command(settings, group)
        rows += [r if r.command else dataclasses.replace(r, command=command) for r in found]
    return Report(environment_header(settings), tuple(rows), settings.quick, time.perf_counter() - started)
