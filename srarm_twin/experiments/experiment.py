"""One experiment, end to end: scenario → controller → DAQ → loop → MCAP log → summary → plots.

  outcome = run_experiment(RunConfig(scenario="square", out=Path("runs/sq")))
  outcome.summary["rms_error_last40"], outcome.log_path

The CLI's `run`, `demo` and `thesis` commands and the tests all come through here.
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
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np

from controllers import controller_class, make_controller
from hardware import DAQ, SafetyStage, open_daq, parse_daq_url

from srarm_twin import __version__
from srarm_twin.experiments.loop import LoopResult, run_loop, signal_name
from srarm_twin.plant.model import build_spec
from srarm_twin.logs.outputs import refuse_hardware_log
from srarm_twin.core.params import TwinParams, load_params
from srarm_twin.logs.reader import count_messages, load_run, read_parts
from srarm_twin.logs.runlog import RunLogger
from srarm_twin.core.scenarios import Scenario, check_duration, check_rate, check_reference_range, scenario, tick_count
from srarm_twin.logs.summary import SERIES_TOPICS, Accumulator, tick_series
from srarm_twin.plant.daq import open_twin_daq

if TYPE_CHECKING:
    from srarm_twin.live import LiveOptions


@dataclass(frozen=True)
class RunConfig:
    """What to run. None picks the scenario's default (preset, controller, duration).

    scenario: a name or a TOML file. params: a preset name or TOML file (twin runs).
    controller: "afir" | "pid" | "none" | "module:Class". controller_config: a TOML
    file/text or a mapping of the controller's fields. rate: control rate, Hz.
    seed: overrides the controller's seed (AFIR θ(0)) and the sensor noise seed.
    daq: None runs the twin of `params`; `run_experiment` takes only a twin:// URL here
    (hardware runs go through `srarm_twin.experiments.hw.run_hardware`, which sets it). out: the run's folder.
    """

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
        check_rate(self.rate, what="--rate")        # limits: scenarios.LIMITS_HELP
        if self.duration is not None:
            check_duration(self.duration, what="--duration")


@dataclass
class RunOutcome:
    """What a run left behind: the log, summary.json, plots, and how the loop ended."""

    out: Path
    log_path: Path
    summary: dict[str, Any]
    result: LoopResult
    plots: list[Path]


class References(Sequence):
    """r(k) = scenario.reference(k · period) for k < n, V, made a block of ticks at a time when
    the loop asks for them, so a run's memory does not grow with its length.

    refs[k]: a float (the block holding k is computed once); refs[a:b]: an (m,) array;
    np.asarray(refs): all n, (n,) (for short runs and analyses). Values are the scenario's
    at the same float64 instants k · period, whichever way they are asked for."""

    def __init__(self, scenario: Scenario, n: int, period: float, block: int | None = None) -> None:
        self.scenario, self.n, self.period = scenario, int(n), float(period)
        self.block = block or max(1, round(1.0 / period))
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
        i = k - self._start
        if self._start < 0 or not 0 <= i < len(self._values):
            self._start = k - k % self.block
            self._values = self._at(self._start, min(self._start + self.block, self.n)).tolist()
            i = k - self._start
        return self._values[i]

    def blocks(self) -> Iterator[np.ndarray]:
        """All n values, a block at a time (arrays of up to `block` values)."""
        for start in range(0, self.n, self.block):
            yield self._at(start, min(start + self.block, self.n))

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        values = self._at(0, self.n)
        return values if dtype is None else values.astype(dtype)

    def tolist(self) -> list[float]:
        return self._at(0, self.n).tolist()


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
        seeded = dataclasses.replace(controller.config, seed=config.seed)
        controller = controller_class(name)(seeded, period)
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
        "run_config": json.dumps({k: (str(v) if isinstance(v, Path) else v)
                                  for k, v in dataclasses.asdict(config).items()}, default=str),
    }
    if prep.params is not None:
        meta["params"] = prep.params.to_toml()
        meta["preset"] = prep.params.name
    return meta


def run_experiment(config: RunConfig, *, progress: Callable[[int, int], None] | None = None,
                   live: LiveOptions | None = None) -> RunOutcome:
    """Run config's experiment on the twin and write run.mcap, summary.json and the plots under config.out.

    config.daq must be None or a twin:// URL: this runs with a clamp as its only safety, so any
    other DAQ is refused (ValueError) in favour of `srarm-twin hw run` /
    `srarm_twin.experiments.hw.run_hardware` (interlock, supervisor, e-stop). live: also publish the run on
    a Foxglove WebSocket server (srarm_twin.live), at wall-clock pace; its counts go in the
    summary's "live" (the results are those of the run without it)."""
    if config.daq is not None and parse_daq_url(config.daq).scheme != "twin":
        raise ValueError(f"run_experiment runs the twin only (daq None or 'twin://PRESET'), got daq={config.daq!r}: "
                         "real hardware needs the validation interlock, the safety supervisor and the e-stop; "
                         "use `srarm-twin hw run` or srarm_twin.experiments.hw.run_hardware")
    prep = prepare(config)
    out = Path(config.out)
    refuse_hardware_log(out / "run.mcap")
    out.mkdir(parents=True, exist_ok=True)
    if config.daq is None:
        daq: DAQ = open_twin_daq(prep.params, prep.period)
    else:
        daq = open_daq(config.daq)
    with daq:
        clock = daq.native_clock(prep.period)
        if clock is None:
            raise ValueError(f"{daq.url} has no clock of its own; hardware runs use `srarm-twin hw run`")
        attachments = {"srarm.xml": build_spec(prep.params).to_xml()} if prep.params is not None else {}
        log_path = out / "run.mcap"
        with contextlib.ExitStack() as stack:
            view = None
            if live is not None:  # listening (or refused) before the log is opened
                from srarm_twin.experiments.hw import Tee
                from srarm_twin.live import LiveView, wall_clock_paced

                view = stack.enter_context(LiveView(live, period=prep.period, params=prep.params,
                                                    state=prep.controller.state, truth=daq.ground_truth()))
                clock = wall_clock_paced(clock)
            log = stack.enter_context(RunLogger(log_path, period=prep.period, metadata=run_metadata(prep, daq, config),
                                                attachments=attachments))
            stage = SafetyStage(daq.output_range, on_event=log.event)
            result = run_loop(prep.controller, daq, clock, prep.references, safety=stage,
                              recorder=log if view is None else Tee(log, view), progress=progress, catch=True)
    summary, plots = summarize_log(log_path, prep, title=f"{prep.scenario.name} on "
                                   f"{prep.params.name if prep.params else daq.url}", plots=config.plots)
    summary["stop"] = stop_summary(result)
    summary["safety"] = stage.counts()
    summary["wall_time"] = result.wall_time
    if live is not None:
        summary["live"] = {**view.report(), "pacing": clock.stats.to_dict() if hasattr(clock.stats, "to_dict") else {}}
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return RunOutcome(out, log_path, summary, result, plots)


def stop_summary(result: LoopResult) -> dict[str, Any]:
    """summary.json's "stop": how the loop ended (reason, detail, ticks, the signal if one
    stopped it) and what is known of the 0 V commanded at the stop (`loop.SAFE_STATES`)."""
    return {"reason": result.reason, "detail": result.detail, "ticks": result.ticks,
            "signal": signal_name(result.signum) if result.signum else None,
            "zero_volts": result.safe_state, "zero_volts_detail": result.safe_state_detail}


def summarize_log(log_path: Path, prep: Prepared, *, title: str, plots: bool = True) -> tuple[dict[str, Any], list[Path]]:
    """The summary figures of a logged run (and its plots), computed from the log itself, read
    a chunk at a time in one pass for both (memory bounded by a chunk, whatever the run's length)."""
    n = count_messages(log_path, ["/srarm/measurement"])["/srarm/measurement"]
    acc = Accumulator(n, period=prep.period, segment_ends=prep.scenario.segment_ends(n * prep.period))
    series = None
    if plots:
        from srarm_twin.logs.plots import PlotSeries   # matplotlib: only when plots are drawn

        series = PlotSeries(n)
    for part in read_parts(log_path, SERIES_TOPICS, if_present=True):
        s = tick_series(part)
        acc.add(s["t"], s["r"], s["y"], s["u"], s.get("w"))
        if series is not None:
            series.add(part)
    summary = acc.result()
    summary.update({"scenario": prep.scenario.name, "controller": prep.controller_name,
                    "preset": prep.params.name if prep.params else None})
    paths = []
    if series is not None:
        from srarm_twin.logs.plots import write_plots

        paths = write_plots(series.result(), log_path.parent, title=title)
    return summary, paths


def rerun_config(log_path: str | Path, out: str | Path, *, plots: bool = True,
                 params: str | None = None) -> RunConfig:
    """The RunConfig that runs a logged experiment again, built from the log alone.

    Writes the logged scenario, parameter set and controller config as TOML files into out
    (scenario.toml, params.toml, controller.toml) and points the config at them, with the
    logged controller, rate and tick count; seeds are inside those files. params: a preset or
    TOML file to use instead of the logged parameters (needed for a hardware log, which has
    none). Raises ValueError (LogError) when the log lacks what a rerun needs.
    """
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
    original = json.loads(meta.get("run_config", "{}") or "{}")
    rate = float(original.get("rate") or meta["rate"])
    out.mkdir(parents=True, exist_ok=True)
    scenario_file = out / "scenario.toml"
    scenario_file.write_text(tomli_w.dumps(json.loads(meta["scenario"])))
    controller_file = out / "controller.toml"
    controller_file.write_text(meta["controller_config"])
    if params is None:
        params_file = out / "params.toml"
        params_file.write_text(meta["params"])
        params = str(params_file)
    ticks = int(meta["ticks"])
    return RunConfig(scenario=str(scenario_file), params=params, controller=meta["controller"],
                     controller_config=str(controller_file), duration=ticks / rate, rate=rate, seed=None,
                     out=out, plots=plots)
