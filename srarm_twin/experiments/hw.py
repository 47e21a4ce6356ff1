"""A run on the bench: `srarm-twin run`'s experiment, through a hardware DAQ, supervised.

  outcome = run_hardware(RunConfig(scenario="square", duration=30, out=Path("runs/hw1")),
                         HardwareOptions(daq="serial:///dev/ttyACM0", validation=Path("val/validation.json")))

The same pieces and the same log contract as a twin run (`experiment.prepare`,
`run_metadata`, `RunLogger`, `run_loop`), plus what a bench needs: the validation interlock
(`interlock.require_validation`, or a loud, logged override), the full `SafetySupervisor`
with an e-stop (a key and signals), the device's clock or a `RealTimeClock` as the watchdog
of timing, optional real-time tuning, a live terminal line, and every trip, missed tick and
link count written to the log's /srarm/event topic.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import signal
import sys
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from hardware import (DAQ, HARDWARE_DEFAULTS, SOFT_LIMITS_FROM_PARAMS, DeviceClock, EStop, OverrunPolicy,
                      RealTimeClock, SafetyLimits, SafetySupervisor, TuningRequest, open_daq, parse_daq_url,
                      realtime_tuning, soft_limits_volts)
from hardware.estop import isatty

from srarm_twin.experiments.experiment import RunConfig, RunOutcome, prepare, run_metadata, stop_summary, summarize_log
from srarm_twin.experiments.loop import describe_error, run_loop
from srarm_twin.plant.model import build_spec
from srarm_twin.logs.outputs import refuse_hardware_log
from srarm_twin.logs.runlog import RunLogger

if TYPE_CHECKING:
    from srarm_twin.live import LiveOptions

OVERRIDE_WARNING = """\
!!! WARNING: --override-interlock: this controller and parameter set have NOT been shown to
!!! pass `srarm-twin validate`. The run goes ahead on real hardware at your own risk, and the
!!! override is recorded in the run's log metadata (srarm.hardware.interlock)."""

ALL_LIMITS_OFF_WARNING = """\
!!! WARNING: every safety supervisor limit is off (slew, soft limits, stuck sensor, sensor
!!! jumps, watchdog, missed ticks): only the clamp into the DAQ's range and the 0 V at the stop
!!! remain. Recorded in the run's log metadata (srarm.hardware.warnings)."""

#: the supervisor's limits as `limits_off` names them (the missed-tick policy is one)
SUPERVISOR_LIMITS = ("slew", "soft_limits", "stuck_ticks", "max_rate", "watchdog", "max_loss_rate", "missed_ticks")


@dataclass(frozen=True)
class HardwareOptions:
    """How a hardware run is guarded. Volts at the seam, seconds, ticks.

    daq: the DAQ URL. validation: the validation.json the interlock checks; override_interlock
    skips the check (loudly, and logged). slew (V/s), soft_limits (sensor volts), stuck_ticks,
    max_rate (V/s), watchdog (s), max_loss_rate (a fraction of the link's frames, serial://) over
    loss_window (ticks): the supervisor's limits (see hardware.SafetyLimits; None turns
    one off; defaults hardware.HARDWARE_DEFAULTS; soft limits SOFT_LIMITS_FROM_PARAMS, see
    `hardware.soft_limits_volts`). policy: when missed ticks stop the run. tuning: real-time tuning to try.
    estop_keys: keys that trigger the e-stop in a terminal (None: none); estop_signals: signals
    that do. spin: the real-time clock's busy-wait before each deadline, s. live: draw the
    live line on `stream` when it is a terminal.
    """

    daq: str
    validation: Path | None = None
    override_interlock: bool = False
    slew: float | None = float(HARDWARE_DEFAULTS["slew"])
    soft_limits: tuple[float, float] | str | None = SOFT_LIMITS_FROM_PARAMS
    stuck_ticks: int | None = int(HARDWARE_DEFAULTS["stuck_ticks"])
    max_rate: float | None = float(HARDWARE_DEFAULTS["max_rate"])
    watchdog: float | None = float(HARDWARE_DEFAULTS["watchdog"])
    max_loss_rate: float | None = float(HARDWARE_DEFAULTS["max_loss_rate"])
    loss_window: int = int(HARDWARE_DEFAULTS["loss_window"])
    policy: OverrunPolicy = field(default_factory=OverrunPolicy)
    tuning: TuningRequest = field(default_factory=TuningRequest)
    estop_keys: str | None = "e"
    estop_signals: tuple[int, ...] = (signal.SIGUSR1, signal.SIGQUIT)
    spin: float = 2e-4
    live: bool = True


@dataclass
class HardwareOutcome(RunOutcome):
    """A RunOutcome plus what the hardware side counted (also in summary.json's "hardware")."""

    hardware: dict[str, Any] = field(default_factory=dict)


class LiveLine:
    """A loop Recorder drawing one refreshed terminal line: angle, error, command, overruns."""

    def __init__(self, stream: TextIO, *, period: float, volts_per_rad: float, clock: Any, daq: DAQ,
                 interval: float = 0.25) -> None:
        self.stream, self.period, self.vpr = stream, period, volts_per_rad
        self.clock, self.daq, self.interval = clock, daq, interval
        self._next = 0.0
        self._drawn = False

    def record(self, tick: int, reference: Any, measurement: Any, command: Any,
               controller_state: Mapping[str, Any], truth: Mapping[str, Any] | None) -> None:
        if tick % 50:
            return
        now = time.monotonic()
        if now < self._next:
            return
        self._next = now + self.interval
        y, r, u = float(measurement), float(reference), float(command)
        line = (f"t {tick * self.period:7.2f} s  angle {y:+7.3f} V ({y / self.vpr:+6.3f} rad)  "
                f"error {r - y:+7.3f} V  command {u:+6.2f} V  overruns {self.clock.stats.missed}")
        link = getattr(self.daq, "link", None)
        if link is not None:
            line += f"  lost frames {link.stats.lost}"
        self.stream.write("\r" + line + "\x1b[K")
        self.stream.flush()
        self._drawn = True

    def stopped(self, tick: int, reason: str, detail: str) -> None:
        if self._drawn:
            self.stream.write("\n")
            self.stream.flush()


class Tee:
    """Several Recorders as one."""

    def __init__(self, *recorders: Any) -> None:
        self.recorders = [r for r in recorders if r is not None]

    def record(self, *args: Any) -> None:
        for r in self.recorders:
            r.record(*args)

    def stopped(self, tick: int, reason: str, detail: str) -> None:
        for r in self.recorders:
            r.stopped(tick, reason, detail)


def check_interlock(options: HardwareOptions, controller_toml: str, params_toml: str, *,
                    controller_name: str, rate_hz: float, scenario: dict[str, Any] | None = None,
                    duration: float | None = None, stream: TextIO | None = None) -> dict[str, Any]:
    """The interlock's verdict for the log metadata; InterlockError (a RuntimeError) when refused.
    controller_name and rate_hz: the controller ("afir", "module:Class", ...) and control rate the
    run uses, checked against the validation record with the config and parameter hashes;
    scenario (a `Scenario.to_mapping()`) and duration (s): what it runs, which the validation
    must have covered.
    (The override's warning is printed by run_hardware once the DAQ is open, before anything moves.)"""
    stream = sys.stderr if stream is None else stream
    if options.override_interlock:
        return {"status": "OVERRIDDEN", "validation": str(options.validation) if options.validation else None}
    from srarm_twin.validate.interlock import InterlockError, require_validation

    if options.validation is None:
        raise InterlockError("a hardware run needs --validation FILE (the validation.json written by "
                             "`srarm-twin validate` for this controller and parameter set) or --override-interlock")
    record = require_validation(options.validation, controller_name=controller_name, rate_hz=rate_hz,
                                controller_config_toml=controller_toml, params_toml=params_toml,
                                scenario=scenario, duration=duration)
    return {"status": "passed", "validation": str(options.validation), "hashes": record.get("hashes", {}),
            "controller": controller_name, "rate_hz": rate_hz}


def limits_off(options: HardwareOptions) -> list[str]:
    """The supervisor limits `options` turn off (the missed-tick policy counts as one)."""
    off = [name for name in SUPERVISOR_LIMITS[:-1] if getattr(options, name) is None]
    p = options.policy
    if p.max_consecutive is None and (p.window is None or p.max_rate is None):
        off.append("missed_ticks")
    return off


def hardware_params(config: RunConfig, daq_url: str) -> str:
    """The parameter set (preset or TOML file) of the plant a hardware run drives.

    config.params when given; for a `twin://PRESET` DAQ that preset (the twin it runs);
    otherwise ValueError: the scenario's default preset is a twin, not the rig on the bench,
    and the log, its attached model and the interlock would all name the wrong plant."""
    if config.params:
        return config.params
    url = parse_daq_url(daq_url)
    if url.scheme == "twin" and url.target != "mystery":   # a mystery bench's plant is unknown
        return url.target or "lab-arm"   # what twin:// opens without a target
    raise ValueError(f"a hardware run on {daq_url!r} needs --params FILE or --preset NAME: the parameter set "
                     "of the plant on this bench (logged, attached as its model, and checked by the interlock); "
                     "the scenario's default preset is not your rig")


def run_hardware(config: RunConfig, options: HardwareOptions, *, stream: TextIO | None = None,
                 live: LiveOptions | None = None,
                 progress: Callable[[int, int], None] | None = None) -> HardwareOutcome:
    """Run config's experiment on options.daq and write run.mcap, summary.json and plots under config.out.

    config.params names the plant on the bench (required unless options.daq is twin://PRESET;
    see `hardware_params`). stream: where the warnings and the live line go (default stderr).
    live: also publish the run on a Foxglove WebSocket server (srarm_twin.live; started just
    before the logger, so before the e-stop and the tuning; a twin:// DAQ then goes at
    wall-clock pace); its counts go in the summary's "live".
    progress: the loop's progress(k, n) callback (every 1000 ticks), as `run_experiment`'s.

    Order: interlock, DAQ open, logger (its writer and the writer's child process start
    here), supervisor, e-stop; the real-time tuning (SCHED_FIFO, CPU pinning, ...) comes last,
    right before the loop, so nothing started for the run inherits it but the loop's thread."""
    stream = sys.stderr if stream is None else stream
    config = dataclasses.replace(config, daq=options.daq, params=hardware_params(config, options.daq))
    prep = prepare(config)
    interlock = check_interlock(options, prep.controller.config_toml(), prep.params.to_toml(),
                                controller_name=prep.controller_name, rate_hz=config.rate,
                                scenario=prep.scenario.to_mapping(), duration=len(prep.references) * prep.period,
                                stream=stream)
    sensor = prep.params.sensor
    soft_limits = soft_limits_volts(options.soft_limits, prep.params.joint.range, sensor.volts_per_rad,
                                    sensor.offset, plant=prep.params.name)
    off = limits_off(options)
    all_off = off == list(SUPERVISOR_LIMITS)
    limit_warnings = ["every safety supervisor limit is off: " + ", ".join(off)] if all_off else []
    out = Path(config.out)
    log_path = out / "run.mcap"
    refuse_hardware_log(log_path)
    out.mkdir(parents=True, exist_ok=True)
    estop = EStop()
    close_errors: list[str] = []
    with _closed_quietly(open_daq(options.daq), close_errors) as daq:
        if options.override_interlock:
            stream.write(OVERRIDE_WARNING + "\n")
            stream.flush()
        if limit_warnings:
            stream.write(ALL_LIMITS_OFF_WARNING + "\n")
            stream.flush()
        clock = daq.native_clock(prep.period)
        paced = isinstance(clock, DeviceClock)
        if clock is None:
            clock = RealTimeClock(prep.period, policy=options.policy, spin=options.spin)
        elif paced:
            clock.policy = options.policy
        realtime = isinstance(clock, (RealTimeClock, DeviceClock))
        limits = SafetyLimits.for_hardware(
            daq.output_range, daq.input_range, slew=options.slew, soft_limits=soft_limits,
            stuck_ticks=options.stuck_ticks, max_rate=options.max_rate,
            watchdog=options.watchdog if realtime else None, max_loss_rate=options.max_loss_rate,
            loss_window=options.loss_window)
        if hasattr(daq, "supervise_link"):  # a DAQ with a link (serial://) enforces its loss rate
            daq.supervise_link(limits.max_loss_rate, limits.loss_window)
        hardware_meta = {"interlock": interlock, "limits": limits.to_dict(), "limits_off": off,
                         "warnings": limit_warnings, "clock": type(clock).__name__,
                         "policy": dataclasses.asdict(options.policy), "estop_keys": options.estop_keys,
                         "estop_signals": [signal.Signals(s).name for s in options.estop_signals],
                         "tuning_requested": dataclasses.asdict(options.tuning)}
        meta = run_metadata(prep, daq, config)
        meta["interlock"] = interlock["status"]
        meta["hardware"] = json.dumps(hardware_meta, default=str)
        with contextlib.ExitStack() as stack:
            view = None
            if live is not None:  # listening (or refused) before the log is opened
                from srarm_twin.live import LiveView, wall_clock_paced

                view = stack.enter_context(LiveView(live, period=prep.period, params=prep.params, stream=stream,
                                                    state=prep.controller.state, truth=daq.ground_truth()))
                clock = wall_clock_paced(clock)
            log = stack.enter_context(RunLogger(log_path, period=prep.period, metadata=meta,
                                                attachments={"srarm.xml": build_spec(prep.params).to_xml()}))
            if hasattr(clock, "on_event"):
                clock.on_event = log.event
            supervisor = SafetySupervisor(limits, period=prep.period, on_event=log.event, estop=estop)
            live_line = (LiveLine(stream, period=prep.period, volts_per_rad=prep.params.sensor.volts_per_rad,
                                  clock=clock, daq=daq) if options.live and isatty(stream) else None)
            log.event(0, "hardware", "start", json.dumps(hardware_meta, default=str))
            with estop.armed(signals=options.estop_signals, keys=options.estop_keys):
                if options.estop_keys and isatty(sys.stdin):
                    stream.write(f"e-stop: press {' or '.join(repr(k) for k in options.estop_keys.split())} "
                                 f"(or send {', '.join(signal.Signals(s).name for s in options.estop_signals)})\n")
                # last: the logger's writer (and its child process), the e-stop's key reader and
                # the DAQ exist already, so they keep the normal scheduler and every CPU
                with realtime_tuning(options.tuning) as tuning:
                    hardware_meta["tuning"] = tuning.results
                    if not options.tuning.empty:
                        for line in tuning.lines():
                            stream.write(f"tuning: {line}\n")
                        log.event(0, "hardware", "tuning", json.dumps(tuning.results, default=str))
                    try:
                        result = run_loop(prep.controller, daq, clock, prep.references, safety=supervisor,
                                          recorder=Tee(log, live_line, view), catch=True, progress=progress)
                    finally:
                        report = _hardware_report(clock, supervisor, daq)
                        log.event(min(clock.index, len(prep.references)), "hardware", "counts",
                                  json.dumps(report, default=str))
    summary, plots = summarize_log(log_path, prep, title=f"{prep.scenario.name} on {options.daq}", plots=config.plots)
    summary["stop"] = stop_summary(result)
    summary["safety"] = supervisor.counts()
    summary["wall_time"] = result.wall_time
    summary["hardware"] = {"interlock": interlock["status"], "tuning": hardware_meta.get("tuning", {}), **report,
                           "close_errors": close_errors}
    if view is not None:
        summary["live"] = view.report()
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    return HardwareOutcome(out, log_path, summary, result, plots, hardware=report)


@contextlib.contextmanager
def _closed_quietly(daq: DAQ, errors: list[str]) -> Iterator[DAQ]:
    """The DAQ, closed (0 V again, then released) when the block ends; an error closing it
    (a device that does not confirm the 0 V once more) goes into errors, so it never hides
    how the run itself ended (the loop already reported its own 0 V)."""
    try:
        yield daq
    finally:
        try:
            daq.close()
        except Exception as exc:  # noqa: BLE001 - reported in summary.json
            errors.append(describe_error(exc))


def _hardware_report(clock: Any, supervisor: SafetySupervisor, daq: DAQ) -> dict[str, Any]:
    stats = clock.stats
    report: dict[str, Any] = {"clock": stats.to_dict() if hasattr(stats, "to_dict") else vars(stats).copy(),
                              "supervisor": supervisor.counts(),
                              "trips": [str(t) for t in supervisor.trips]}
    if hasattr(daq, "link_report"):
        report["link"] = daq.link_report()
    return report
