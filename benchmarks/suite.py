"""The benchmark behind `srarm-twin bench`: the twin's speed as ratios against bare MuJoCo.

  report = run_benchmarks(BenchSettings.quick_settings())
  print(format_table(report))            # or json.dumps(report.to_dict())

Every figure is a median over repeats with the min–max beside it, and each row says what was
measured. Speeds are also given as ratios against bare MuJoCo stepping the same compiled
model in the same process, the two interleaved repeat by repeat, so machine noise (a shared
2-core box) hits both and the ratio holds where the absolute number does not.

Rows measured here: the closed-loop twin run (AFIR, logging on and off) against a bare
`mujoco.mj_step` loop (and, full runs only, the whole `srarm-twin run` command); the unlogged
run against a 40-line pure-float peer (`benchmarks.peer`); where a
logged tick goes (each stage's share of a cProfile'd run, times the unprofiled tick); the
AFIR step alone (one copy, and a batch); the batched closed loop (`BatchTwin` on
`mujoco.batch`) against bare `Batch.step` with the same threads; the logging overhead; what
`BatchTwin.truth()` costs per tick.

Other rows (rendering, validation, the real-time clock, calibration, live view) come from one
function each in this package, listed in `benchmarks.rows.PLUGINS` ("module:function"):
render `benchmarks.render:benchmark_render`, validation `benchmarks.validate:benchmark_validation`,
clock `benchmarks.clock:benchmark_clock`, calibration `benchmarks.calibrate:benchmark_calibration`,
live `benchmarks.live:benchmark_live`. Each takes `quick` (shorter runs of the same work; the smoke test runs
it) and returns one row as a mapping {"values": [...] or "value": x, "unit", "what", optional
"label" and "target": (">=", 30.0)}, several as a sequence (or {"rows": [...]}), or a flat
mapping of named figures (units from the suffix _us, _ms, _s, _fps). One that raises is an
"error" row naming it, never fatal.

Every row carries the command that measures it again (`Row.command`, "command" in --json),
its target where the project has one, and whether the median meets it ("target_met").
"""

from __future__ import annotations

import cProfile
import dataclasses
import os
import pstats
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

from benchmarks.rows import PLUGINS, Plugin, plugin_rows
from benchmarks.report import Report, Row, format_table
from srarm_twin.core.userinput import did_you_mean

__all__ = ["GROUPS", "PLUGINS", "BenchSettings", "Plugin", "Report", "Row", "format_table", "plugin_rows",
           "run_benchmarks"]

GROUPS = ("closed_loop", "peer", "breakdown", "afir", "batch", "render", "validate", "clock", "calibrate", "live", "logs", "memory")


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
    end_to_end_duration: float = 300.0  # the whole `srarm-twin run` (full runs only)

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
        """Shorter runs of the same work, the same rows: the same batch (B = 1024: the per-tick
        Python of a batched tick is amortised over B, so a smaller B is different work), fewer
        ticks and repeats; closed-loop runs of 5 s (a 2 s run gave logged ratios 20-30 % under
        the 20 s ones), each row's start-up paid by an untimed warm-up run on both sides; three
        repeats give a median; the plug-ins run their own quick forms."""
        values = dict(duration=5.0, repeats=3, afir_calls=2000, batch=1024, batch_ticks=40, batch_repeats=3,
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
    from srarm_twin.experiments.experiment import RunConfig, prepare

    return prepare(RunConfig(scenario=settings.scenario, params=settings.preset, duration=settings.duration,
                             seed=0, plots=False, command_line="srarm-twin bench"))


def closed_loop_run(settings: BenchSettings, *, log: bool, compiled: bool = True) -> tuple[float, int, mujoco.MjModel]:
    """One closed-loop twin run as `srarm-twin run` makes it (AFIR, SafetyStage, lockstep clock),
    logging to a temporary MCAP file when log; compiled False: every tick in Python (no fused
    chunks, `srarm_twin.plant.fused.per_tick`). Returns (seconds of run_loop, ticks, the twin's
    compiled model); building, the log's header, the writer's start and the log's close are
    not timed (`end_to_end_rows` times the whole command)."""
    if not compiled:
        from srarm_twin.plant.fused import per_tick

        with per_tick():
            return closed_loop_run(settings, log=log)
    from hardware import SafetyStage

    from srarm_twin.experiments.experiment import RunConfig, run_metadata
    from srarm_twin.experiments.loop import run_loop
    from srarm_twin.plant.model import build_spec
    from srarm_twin.logs.runlog import RunLogger
    from srarm_twin.plant.daq import open_twin_daq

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
            logger.ready()  # the writer process has the file before the clock starts (run_loop waits so too)
            with logger:
                t0 = time.perf_counter()
                result = run_loop(prep.controller, daq, clock, prep.references, safety=safety, recorder=logger)
                wall = time.perf_counter() - t0  # the loop alone: the log's start and close do not
                #                                  shrink with the run (closed_loop.end_to_end has them)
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
    from srarm_twin.plant.daq import open_twin_daq

    prep = _prepared(settings)
    twin = open_twin_daq(prep.params, prep.period).twin
    ticks, steps = len(prep.references), len(prep.references) * twin.substeps
    warm = dataclasses.replace(settings, duration=min(settings.duration, 0.5))
    for log in (True, False):  # untimed: the first run's imports and first calls, on both sides
        closed_loop_run(warm, log=log)
    bare_mj_step(twin.model, min(steps, 1000))
    order = ["log", "nolog", "bare", "log_per_tick", "nolog_per_tick"]
    times: dict[str, list[float]] = {name: [] for name in order}
    for i in range(settings.repeats):
        progress(f"closed loop, repeat {i + 1}/{settings.repeats}")
        for name in order[i % 5:] + order[:i % 5]:  # rotated, so drift reaches all alike
            if name == "bare":
                times[name].append(bare_mj_step(twin.model, steps))
            else:
                times[name].append(closed_loop_run(settings, log=name.startswith("log"),
                                                   compiled=not name.endswith("per_tick"))[0])
    bare, log, nolog, log_py, nolog_py = (np.array(times[k]) for k in ("bare", "log", "nolog", "log_per_tick",
                                                                       "nolog_per_tick"))
    run = (f"{settings.scenario} on {settings.preset}, {settings.duration:g} s = {ticks} ticks, "
           f"{settings.repeats} repeats")
    integ = f"{mujoco.mjtIntegrator(twin.model.opt.integrator).name.removeprefix('mjINT_')}, " \
            f"{twin.model.opt.timestep * 1e3:g} ms, {twin.model.nv} DoF"
    return [
        Row("closed_loop.log", "closed loop, AFIR, logging on", "ticks/s", ticks / log,
            f"run_loop with RunLogger (MCAP, temp dir; writer process), the loop alone (the log's start "
            f"and close: closed_loop.end_to_end), in fused chunks (srarm_twin.plant.fused); {run}"),
        Row("closed_loop.log_ratio", "  ratio to bare mj_step loop", "×", bare / log,
            f"same compiled model, {steps} mj_step calls ({integ}), interleaved; the log's writer process "
            "needs a core of its own", target=(">=", 0.6)),
        Row("closed_loop.nolog", "closed loop, AFIR, no log", "ticks/s", ticks / nolog,
            f"run_loop without a recorder (so no ground truth either), in fused chunks; {run}"),
        Row("closed_loop.nolog_ratio", "  ratio to bare mj_step loop", "×", bare / nolog,
            "same as above, without the log", target=(">=", 0.8)),
        Row("closed_loop.log_per_tick_ratio", "  logged, every tick in Python, ratio", "×", bare / log_py,
            "closed_loop.log with the fused chunks off (fused.per_tick): the per-tick path hardware runs take"),
        Row("closed_loop.nolog_per_tick_ratio", "  unlogged, every tick in Python, ratio", "×", bare / nolog_py,
            "closed_loop.nolog with the fused chunks off"),
        Row("closed_loop.bare", "bare mujoco.mj_step loop", "steps/s", steps / bare,
            f"for _ in range(n): mj_step(m, d); {integ}"),
        Row("logging.overhead", "logging overhead", "×", log / nolog,
            "wall with the log / without (the log's cost includes twin.truth() each tick)"),
    ]


def end_to_end_rows(settings: BenchSettings, progress: Callable[[str], None] = lambda _: None) -> list[Row]:
    """`srarm-twin run` (AFIR, logged, --no-plots) as a user runs it, in this process, against a
    bare mj_step loop over the model its log attaches, interleaved. Full runs only: its start
    and close do not shrink with the run, so a quick form would be different work."""
    from srarm_twin.experiments.experiment import RunConfig, run_experiment
    from srarm_twin.logs.reader import load_run

    seconds = settings.end_to_end_duration
    run_s, bare_s, model = [], [], None
    with tempfile.TemporaryDirectory(prefix="srarm-bench-") as tmp:
        progress("srarm-twin run, an untimed 5 s warm-up (imports, the compiled tick's cache)")
        run_experiment(RunConfig(scenario=settings.scenario, params=settings.preset, duration=5.0, seed=0,
                                 plots=False, out=Path(tmp) / "warm-up", command_line="srarm-twin bench"))
        for i in range(settings.repeats):
            progress(f"srarm-twin run {seconds:g} s, repeat {i + 1}/{settings.repeats}")
            for name in (("run", "bare") if i % 2 == 0 else ("bare", "run")):
                if name == "run":
                    # what `srarm-twin run --no-plots` calls (the CLI only parses and prints around it)
                    config = RunConfig(scenario=settings.scenario, params=settings.preset, duration=seconds, seed=0,
                                       plots=False, out=Path(tmp) / f"run{i}", command_line="srarm-twin bench")
                    t0 = time.perf_counter()
                    outcome = run_experiment(config)
                    if not outcome.result.completed:
                        raise RuntimeError(f"the benchmark's run stopped early: {outcome.result.detail}")
                    run_s.append(time.perf_counter() - t0)
                    if model is None:
                        xml = load_run(outcome.log_path, topics=[]).attachments["srarm.xml"]
                        model = mujoco.MjModel.from_xml_string(xml.decode() if isinstance(xml, bytes) else xml)
                if name == "bare" and model is not None:
                    bare_s.append(bare_mj_step(model, round(seconds / model.opt.timestep)))
        if len(bare_s) < len(run_s):  # the first repeat ran bare before the model was known
            bare_s.append(bare_mj_step(model, round(seconds / model.opt.timestep)))
    pairs = list(zip(bare_s, run_s))
    return [Row("closed_loop.end_to_end", f"srarm-twin run {seconds:g} s, logged, --no-plots", "×",
                [b / r for b, r in pairs],
                f"wall of the whole command in this process (set-up, the run, the log's close, the summary) "
                f"vs a bare mj_step loop over the model the log attaches, {seconds / model.opt.timestep:.0f} steps; "
                f"{len(pairs)} interleaved repeats (median run {statistics.median(run_s):.1f} s)",
                target=(">=", 0.5))]


def _profiled_logged_run(settings: BenchSettings) -> tuple[pstats.Stats, dict[str, Any]]:
    """One logged closed-loop run (as `closed_loop_run`) under cProfile; (its stats, the objects
    whose functions the breakdown looks up: daq, twin, controller, safety, logger)."""
    from hardware import SafetyStage

    from srarm_twin.experiments.experiment import RunConfig, run_metadata
    from srarm_twin.experiments.loop import run_loop
    from srarm_twin.plant.model import build_spec
    from srarm_twin.logs.runlog import RunLogger
    from srarm_twin.plant.daq import open_twin_daq
    from srarm_twin.plant.fused import per_tick

    prep = _prepared(settings)
    daq = open_twin_daq(prep.params, prep.period)
    profile = cProfile.Profile()
    with daq, tempfile.TemporaryDirectory(prefix="srarm-bench-") as tmp:
        config = RunConfig(scenario=settings.scenario, params=settings.preset, duration=settings.duration,
                           seed=0, command_line="srarm-twin bench", out=Path(tmp))
        logger = RunLogger(Path(tmp) / "run.mcap", period=prep.period, metadata=run_metadata(prep, daq, config),
                           attachments={"srarm.xml": build_spec(prep.params).to_xml()})
        logger.ready()
        safety = SafetyStage(daq.output_range)
        clock = daq.native_clock(prep.period)
        with logger, per_tick():  # the stages are the per-tick path's (a fused chunk has no Python stages)
            profile.enable()
            try:
                run_loop(prep.controller, daq, clock, prep.references, safety=safety, recorder=logger)
            finally:
                profile.disable()
    return pstats.Stats(profile), {"daq": daq, "twin": daq.twin, "controller": prep.controller,
                                   "safety": safety, "logger": logger, "run_loop": run_loop}


def _cumulative(stats: pstats.Stats, *functions: Any) -> float:
    """Cumulative seconds of these functions (methods, properties' getters) in a profile."""
    total = 0.0
    for fn in functions:
        fn = getattr(fn, "fget", fn)
        code = getattr(fn, "__code__", None) or fn.__func__.__code__
        entry = stats.stats.get((code.co_filename, code.co_firstlineno, code.co_name))  # type: ignore[attr-defined]
        if entry is not None:
            total += entry[3]
    return total


def breakdown_rows(settings: BenchSettings, progress: Callable[[str], None] = lambda _: None) -> list[Row]:
    """Where a logged closed-loop tick of the per-tick Python path goes (fused chunks off: the
    path hardware runs take), by profiling: each stage's share of run_loop's cumulative time in
    a cProfile'd run, times the tick of an unprofiled logged run measured just before it (µs
    per tick; the shares of one profile add up to the whole tick)."""
    stages = [
        ("physics", "physics (Twin.advance)", "the lockstep clock's physics call",
         lambda o: [type(o["twin"]).advance]),
        ("read", "DAQ read", "TwinDAQ.read: the twin's angle through the sensor chain and ADC",
         lambda o: [type(o["daq"]).read]),
        ("write", "DAQ write", "TwinDAQ.write: DAC, amplifier, the model's control",
         lambda o: [type(o["daq"]).write]),
        ("controller", "controller step", "controller.step(r, y)", lambda o: [type(o["controller"]).step]),
        ("safety", "safety stage", "SafetyStage.check_measurement and filter_command",
         lambda o: [type(o["safety"]).check_measurement, type(o["safety"]).filter_command]),
        ("truth", "ground truth", "TwinDAQ.ground_truth: twin.truth() (its forward dynamics are reused by "
         "the next step)", lambda o: [type(o["daq"]).ground_truth]),
        ("state", "controller state", "controller.state for the log", lambda o: [type(o["controller"]).state]),
        ("record", "log record", "RunLogger.record: the tick into the buffers, the chunk hand-off",
         lambda o: [type(o["logger"]).record]),
    ]
    ticks = len(_prepared(settings).references)
    shares: dict[str, list[float]] = {key: [] for key, *_ in stages}
    shares["loop"] = []
    tick_us = []
    for i in range(settings.repeats):
        progress(f"tick breakdown, repeat {i + 1}/{settings.repeats}")
        tick_us.append(closed_loop_run(settings, log=True, compiled=False)[0] / ticks * 1e6)
        stats, objects = _profiled_logged_run(settings)
        whole = _cumulative(stats, objects["run_loop"])
        for key, _, _, functions in stages:
            shares[key].append(_cumulative(stats, *functions(objects)) / whole)
        shares["loop"].append(1.0 - sum(shares[key][-1] for key, *_ in stages))
    stages.append(("loop", "loop and the rest", "run_loop's own time and what no stage above covers "
                   "(clock bookkeeping, the close's wait is outside)", None))
    tick = np.array(tick_us)
    rows = [Row("breakdown.tick", "logged tick, unprofiled", "µs/tick", tick,
                f"closed_loop_run(log=True, compiled=False) / ticks; {ticks} ticks × {settings.repeats} repeats")]
    for key, label, what, _ in stages:
        share = np.array(shares[key])
        rows.append(Row(f"breakdown.{key}", f"tick: {label}", "µs/tick", share * tick,
                        f"{what}; {np.median(share):.0%} of run_loop's cumulative time under cProfile "
                        "(which slows Python calls more than MuJoCo's), × the unprofiled tick"))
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

    from srarm_twin.experiments.loop import run_loop
    from srarm_twin.core.params import load_params
    from srarm_twin.core.scenarios import scenario
    from srarm_twin.plant.model import compile_model
    from srarm_twin.plant.twin import BatchTwin
    from srarm_twin.plant.daq import TwinDAQ

    b, n = settings.batch, settings.batch_ticks
    progress(f"batched closed loop: {b} copies of {settings.preset}")
    params = load_params(settings.preset)
    model = compile_model(params)  # B copies of one parameter set: one compiled model, B datas
    bt = BatchTwin([params] * b, control_period=1e-3, nthread=settings.nthread, models=[model] * b)
    refs = np.repeat(scenario(settings.scenario).reference(np.arange(n) * 1e-3)[:, None], b, axis=1)
    loop_t, bare_t = [], []
    warm = TwinDAQ(bt)  # untimed: the first run's first calls (a few ticks), and the threads started
    run_loop(make_controller("afir", None, dt=1e-3, batch=b), warm, warm.native_clock(1e-3), refs[:min(n, 10)])
    bt.batch.step(nstep=bt.substeps)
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
    def closed_loop(settings: BenchSettings, progress: Callable[[str], None]) -> list[Row]:
        rows = closed_loop_rows(settings, progress)
        return rows if settings.quick else rows + end_to_end_rows(settings, progress)

    from benchmarks.peer import peer_rows

    measured = {"closed_loop": closed_loop, "peer": peer_rows, "breakdown": breakdown_rows, "afir": afir_rows,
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
