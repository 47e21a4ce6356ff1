"""One experiment, end to end: scenario → controller → DAQ → loop → MCAP log → summary → plots.

  outcome = run_experiment(RunConfig(scenario="square", out=Path("runs/sq")))
  outcome.summary.figures.rms_error_last40, outcome.log_path
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as dt
import json
import platform
import shlex
import socket
import sys
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

import mujoco
import numpy as np

from controllers import controller_class, make_controller
from hardware import DAQ, SafetyStage, open_daq, parse_daq_url

from srarm_twin import __version__
from srarm_twin.core.jsonout import dumps, write_json
from srarm_twin.experiments.loop import run_loop
from srarm_twin.experiments.results import HardwareReport, RunOutcome, RunSummary, SafetyCounts, StopSummary
from srarm_twin.plant.model import build_spec
from srarm_twin.logs.outputs import refuse_hardware_log
from srarm_twin.core.params import TwinParams, load_params
from srarm_twin.logs.reader import count_messages, load_run, read_parts
from srarm_twin.logs.runlog import RunLogger
from srarm_twin.core.scenarios import Scenario, check_duration, check_rate, check_reference_range, scenario, tick_count
from srarm_twin.logs.summary import SERIES_TOPICS, Accumulator, ChunkTap, Figures, tick_series
from srarm_twin.plant.daq import open_twin_daq

if TYPE_CHECKING:
    from srarm_twin.live import LiveOptions


@dataclass(frozen=True)
class RunConfig:
    """What to run. None picks the scenario's default (preset, controller, duration).

    scenario: a name or a TOML file. params: a preset name or TOML file (twin runs).
    controller: "afir" | "pid" | "none" | "module:Class". controller_config: a TOML file/text or
    a mapping. rate: control rate, Hz. seed: overrides the controller's seed and the embedded
    twin's sensor noise seed (a twin:// DAQ's noise is its own). daq: None (the twin of `params`),
    a twin:// URL, or (set by `hw.run_hardware`) a bench's. out: the run's folder."""

    scenario: str = "square"
    params: str | None = None
    controller: str | None = None
    controller_config: str | Mapping[str, Any] | None = None
    duration: float | None = None
    rate: float = 1000.0
    seed: int | None = None
    daq: str | None = None
    out: Path = Path("runs/run")
    plots: bool = True
    command_line: str = field(default_factory=lambda: shlex.join(sys.argv))

    def __post_init__(self) -> None:
        check_rate(self.rate, what="--rate")
        if self.duration is not None:
            check_duration(self.duration, what="--duration")


class References(Sequence):
    """r(k) = scenario.reference(k · period) for k < n, V, computed a block at a time on demand.

    refs[k]: a float; refs[a:b]: (m,); np.asarray(refs): (n,). Same float64 values either way."""

    def __init__(self, scenario: Scenario, n: int, period: float) -> None:
        self.scenario, self.n, self.period = scenario, int(n), float(period)
        self.block = max(1, round(1.0 / period))   # ticks: a second's worth
        self._start, self._values = -1, []

    def __len__(self) -> int:
        return self.n

    def _at(self, start: int, stop: int) -> np.ndarray:
        return self.scenario.reference(np.arange(start, stop) * self.period)

    def __getitem__(self, k):  # type: ignore[override]
        if isinstance(k, slice):
            start, stop, step = k.indices(self.n)
            return self._at(start, stop)[::step] if start < stop else np.empty(0)
        if k < 0:
            k += self.n
        if not 0 <= k < self.n:
            raise IndexError(f"reference tick {k} outside 0..{self.n - 1}")
        if not self._start <= k < self._start + len(self._values):
            self._start = k - k % self.block
            self._values = self._at(self._start, min(self._start + self.block, self.n)).tolist()
        return self._values[k - self._start]

    def blocks(self) -> Iterator[np.ndarray]:
        """All n values, a block at a time (arrays of up to `block` values)."""
        for start in range(0, self.n, self.block):
            yield self._at(start, min(start + self.block, self.n))

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        values = self._at(0, self.n)
        return values if dtype is None else values.astype(dtype)


@dataclass
class Prepared:
    """Everything built for a run, before it runs (used by run and by validation)."""

    scenario: Scenario
    params: TwinParams | None
    controller: Any
    controller_name: str
    period: float
    references: References


def prepare(config: RunConfig) -> Prepared:
    """Resolve the scenario, parameters and controller of a run config."""
    sc = scenario(config.scenario)
    params = load_params(config.params or sc.preset) if config.daq is None or config.params else None
    if params is not None and config.seed is not None:
        params = params.with_values({"sensor.seed": config.seed})
    period = 1.0 / config.rate
    name = config.controller or sc.controller
    controller = make_controller(name, config.controller_config, dt=period)
    if config.seed is not None and hasattr(controller.config, "seed"):
        controller = controller_class(name)(dataclasses.replace(controller.config, seed=config.seed), period)
    n = tick_count(config.duration or sc.duration, period)
    refs = References(sc, n, period)
    if params is not None:
        peak = max((float(np.max(np.abs(block), initial=0.0)) for block in refs.blocks()), default=0.0)
        check_reference_range(sc.name, np.array([peak]), min(params.sensor.range, params.daq.adc_full_scale),
                              plant=params.name)
    return Prepared(sc, params, controller, name, period, refs)


def run_metadata(prep: Prepared, daq: DAQ, config: RunConfig) -> dict[str, str]:
    """The "srarm" metadata record: enough to rerun the experiment from the log alone."""
    meta = {
        "scenario": json.dumps(prep.scenario.to_mapping()),
        "controller": prep.controller_name,
        "controller_config": prep.controller.config_toml(),
        "rate": repr(1.0 / prep.period),
        "period": repr(prep.period),
        "ticks": str(len(prep.references)),
        "daq": daq.url,
        "daq_info": json.dumps(dict(daq.metadata()), default=str),
        "version": __version__,
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "command_line": config.command_line,
        "start_time": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "host": socket.gethostname(),
        "run_config": dumps(config, indent=None),   # core.jsonout's rule: paths as text
    }
    if prep.params is not None:
        meta.update(params=prep.params.to_toml(), preset=prep.params.name)
    return meta


class TwinGuard:
    """`run_pipeline`'s steps that differ by where a run runs, in call order; this base is the
    twin's, `hw.BenchGuard` the bench's."""

    #: where the live view's "listening" line goes (None: stderr)
    stream: TextIO | None = None

    def check(self, prep: Prepared) -> None:
        """Refuse the run (raise) before anything opens; the twin has nothing to check."""

    def open(self, prep: Prepared, config: RunConfig) -> contextlib.AbstractContextManager[DAQ]:
        """The DAQ: the twin of prep.params, or config.daq (a twin:// URL)."""
        return open_twin_daq(prep.params, prep.period) if config.daq is None else open_daq(config.daq)

    def clock(self, daq: DAQ, prep: Prepared) -> Any:
        """The loop's clock: the DAQ's own (the twin's lockstep clock)."""
        clock = daq.native_clock(prep.period)
        if clock is None:
            raise ValueError(f"{daq.url} has no clock of its own; hardware runs use `srarm-twin hw run`")
        return clock

    def metadata(self, meta: dict[str, str], daq: DAQ, clock: Any) -> dict[str, str]:
        return meta

    def safety(self, daq: DAQ, log: RunLogger, clock: Any) -> SafetyStage:
        """The command policy and the clamp into the DAQ's output range (`hardware.SafetyStage`)."""
        return SafetyStage(daq.output_range, on_event=log.event)

    def recorders(self, daq: DAQ, prep: Prepared, clock: Any) -> list[Any]:
        return []

    def running(self, log: RunLogger) -> contextlib.AbstractContextManager[Any]:
        return contextlib.nullcontext()

    def finished(self, log: RunLogger, clock: Any, daq: DAQ, ticks: int) -> None:
        """Right after the loop, however it ended (ticks: the planned count); nothing to count on the twin."""

    def plant(self, prep: Prepared, daq: DAQ) -> str:
        """What the plots' titles say the run drove."""
        return prep.params.name if prep.params is not None else daq.url

    def report(self) -> HardwareReport | None:
        return None


class Tee:
    """Several Recorders as one (None ones left out)."""

    def __init__(self, *recorders: Any) -> None:
        self.recorders = [r for r in recorders if r is not None]

    def record(self, *args: Any) -> None:
        for r in self.recorders:
            r.record(*args)

    def stopped(self, tick: int, reason: str, detail: str) -> None:
        for r in self.recorders:
            r.stopped(tick, reason, detail)


def run_pipeline(config: RunConfig, guard: TwinGuard, *, progress: Callable[[int, int], None] | None = None,
                 live: LiveOptions | None = None) -> RunOutcome:
    """The one experiment pipeline (`run` and `hw run`); guard supplies the steps that differ. live:
    also publish on a Foxglove WebSocket at wall-clock pace. progress: progress(k, n), every 1000 ticks."""
    prep = prepare(config)
    guard.check(prep)
    out = Path(config.out)
    log_path = out / "run.mcap"
    refuse_hardware_log(log_path)
    out.mkdir(parents=True, exist_ok=True)
    with guard.open(prep, config) as daq:
        clock = guard.clock(daq, prep)
        meta = guard.metadata(run_metadata(prep, daq, config), daq, clock)
        attachments = {"srarm.xml": build_spec(prep.params).to_xml()} if prep.params is not None else {}
        with contextlib.ExitStack() as stack:
            view = paced = None
            if live is not None:  # listening (or refused) before the log is opened
                from srarm_twin.live import LiveView, wall_clock_paced

                view = stack.enter_context(LiveView(live, period=prep.period, params=prep.params, stream=guard.stream,
                                                    state=prep.controller.state, truth=daq.ground_truth()))
                clock, unpaced = wall_clock_paced(clock), clock   # a lockstep clock wrapped; any other as it is
                paced = clock if clock is not unpaced else None
            # the figures from the chunks as logged, so the log is not read back for them
            tap = ChunkTap(prep.period, prep.scenario.segment_ends, len(prep.references))
            log = stack.enter_context(RunLogger(log_path, period=prep.period, metadata=meta, attachments=attachments,
                                                on_chunk=tap))
            stage = guard.safety(daq, log, clock)
            beside = [r for r in (*guard.recorders(daq, prep, clock), view) if r is not None]
            recorder = Tee(log, *beside) if beside else log   # no Tee on the twin's hot path without one
            with guard.running(log):
                try:
                    result = run_loop(prep.controller, daq, clock, prep.references, safety=stage,
                                      recorder=recorder, progress=progress, catch=True)
                finally:
                    guard.finished(log, clock, daq, len(prep.references))
    figures, plots = summarize_log(log_path, prep, title=f"{prep.scenario.name} on {guard.plant(prep, daq)}",
                                   plots=config.plots, tap=tap)
    live_report = None
    if view is not None:   # and a lockstep clock paced to the wall clock: how well it kept pace
        live_report = {**view.report(), **({"pacing": paced.stats.to_dict()} if paced is not None else {})}
    summary = RunSummary(figures, prep.scenario.name, prep.controller_name, prep.params.name if prep.params else None,
                         StopSummary.of(result), SafetyCounts.of(stage.counts()), result.wall_time,
                         hardware=guard.report(), live=live_report)
    write_json(out / "summary.json", summary)
    return RunOutcome(out, log_path, summary, result, plots)


def run_experiment(config: RunConfig, *, progress: Callable[[int, int], None] | None = None,
                   live: LiveOptions | None = None) -> RunOutcome:
    """Run config's experiment on the twin: run.mcap, summary.json and plots under config.out.
    ValueError for a config.daq other than None or twin:// (`hw.run_hardware`). live: as `run_pipeline`."""
    if config.daq is not None and parse_daq_url(config.daq).scheme != "twin":
        raise ValueError(f"run_experiment runs the twin only (daq None or 'twin://PRESET'), got daq={config.daq!r}: "
                         "real hardware needs the validation interlock, the safety supervisor and the e-stop; "
                         "use `srarm-twin hw run` or srarm_twin.experiments.hw.run_hardware")
    return run_pipeline(config, TwinGuard(), progress=progress, live=live)


def summarize_log(log_path: Path, prep: Prepared, *, title: str, plots: bool = True,
                  tap: ChunkTap | None = None) -> tuple[Figures, list[Path]]:
    """The figures (and plots) of a logged run: from tap (`ChunkTap`) where complete, else from the log."""
    from_tap = tap is not None and tap.complete
    if from_tap and not plots:
        return tap.figures(), []
    n = tap.ticks if from_tap else count_messages(log_path, ["/srarm/measurement"])["/srarm/measurement"]
    acc = None if from_tap else Accumulator(n, period=prep.period, segment_ends=prep.scenario.segment_ends(n * prep.period))
    if plots:
        from srarm_twin.logs.plots import PlotSeries, write_plots   # matplotlib: only when plots are drawn

        series = PlotSeries(n)
    for part in read_parts(log_path, SERIES_TOPICS, if_present=True):
        if acc is not None:
            s = tick_series(part)
            acc.add(s["t"], s["r"], s["y"], s["u"], s.get("w"))
        if plots:
            series.add(part)
    paths = write_plots(series.result(), log_path.parent, title=title) if plots else []
    return (tap if acc is None else acc).figures(), paths


def rerun_config(log_path: str | Path, out: str | Path, *, plots: bool = True,
                 params: str | None = None) -> RunConfig:
    """The RunConfig that reruns a logged experiment: scenario.toml, params.toml, controller.toml
    written into out (seeds inside). params: a preset or TOML file instead of the logged one (needed
    for a hardware log). Raises LogError (a ValueError) when the log lacks what it needs."""
    import tomli_w

    from srarm_twin.logs.reader import LogError

    log_path, out = Path(log_path), Path(out)
    run = load_run(log_path, topics=[])
    meta = run.metadata.get("srarm")
    if meta is None:
        raise LogError(f"{log_path}: no 'srarm' metadata record, so the experiment cannot be rerun")
    missing = [k for k in ("scenario", "controller", "controller_config", "ticks") if k not in meta]
    if missing:
        raise LogError(f"{log_path}: metadata 'srarm' lacks {', '.join(missing)}, so the experiment cannot be rerun")
    if params is None and "params" not in meta:
        raise LogError(f"{log_path}: the log has no parameter set (a hardware run?); give the twin's "
                       "parameters to rerun it on the twin")
    rate = float(json.loads(meta.get("run_config", "{}") or "{}").get("rate") or meta["rate"])
    out.mkdir(parents=True, exist_ok=True)
    scenario_file, controller_file, params_file = out / "scenario.toml", out / "controller.toml", out / "params.toml"
    scenario_file.write_text(tomli_w.dumps(json.loads(meta["scenario"])))
    controller_file.write_text(meta["controller_config"])
    if params is None:
        params_file.write_text(meta["params"])
        params = str(params_file)
    return RunConfig(scenario=str(scenario_file), params=params, controller=meta["controller"],
                     controller_config=str(controller_file), duration=int(meta["ticks"]) / rate, rate=rate, seed=None,
                     out=out, plots=plots)
