"""A run on the bench: `experiment.run_pipeline` through a hardware DAQ with the bench's steps (`BenchGuard`).

  outcome = run_hardware(RunConfig(scenario="square", duration=30, out=Path("runs/hw1")),
                         HardwareOptions(daq="serial:///dev/ttyACM0", validation=Path("val/validation.json")))
"""

from __future__ import annotations

import contextlib
import dataclasses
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

from srarm_twin.core.jsonout import dumps
from srarm_twin.experiments.experiment import Prepared, RunConfig, TwinGuard, run_pipeline
from srarm_twin.experiments.loop import describe_error
from srarm_twin.experiments.results import HardwareReport, RunOutcome, SafetyCounts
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

    daq: the DAQ URL. validation: the validation.json checked; override_interlock skips it (loudly,
    logged). slew (V/s), soft_limits (sensor V), stuck_ticks, max_rate (V/s), watchdog (s),
    max_loss_rate (fraction of frames, serial://) over loss_window (ticks): hardware.SafetyLimits
    (None: off; defaults hardware.HARDWARE_DEFAULTS, soft limits SOFT_LIMITS_FROM_PARAMS). policy:
    when missed ticks stop the run. tuning: real-time tuning to try. estop_keys, estop_signals:
    e-stop triggers. spin: busy-wait before each deadline, s. live: the live line on `stream`."""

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


class LiveLine:
    """A loop Recorder drawing one refreshed terminal line: angle, error, command, overruns."""

    interval = 0.25  # s between redraws

    def __init__(self, stream: TextIO, *, period: float, volts_per_rad: float, clock: Any, daq: DAQ) -> None:
        self.stream, self.period, self.vpr, self.clock, self.daq = stream, period, volts_per_rad, clock, daq
        self._next, self._drawn = 0.0, False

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


def check_interlock(options: HardwareOptions, prep: Prepared) -> dict[str, Any]:
    """The interlock's verdict for the log metadata; InterlockError (a RuntimeError) unless the validation
    record covers prep's controller, rate, scenario, duration, config and parameters (their hashes)."""
    if options.override_interlock:
        return {"status": "OVERRIDDEN", "validation": str(options.validation) if options.validation else None}
    from srarm_twin.validate.interlock import InterlockError, require_validation

    if options.validation is None:
        raise InterlockError("a hardware run needs --validation FILE (the validation.json written by "
                             "`srarm-twin validate` for this controller and parameter set) or --override-interlock")
    rate_hz = 1.0 / prep.period
    record = require_validation(options.validation, controller_name=prep.controller_name, rate_hz=rate_hz,
                                controller_config_toml=prep.controller.config_toml(), params_toml=prep.params.to_toml(),
                                scenario=prep.scenario.to_mapping(), duration=len(prep.references) * prep.period)
    return {"status": "passed", "validation": str(options.validation), "hashes": record.get("hashes", {}),
            "controller": prep.controller_name, "rate_hz": rate_hz}


def limits_off(options: HardwareOptions) -> list[str]:
    """The supervisor limits `options` turn off (the missed-tick policy counts as one)."""
    off = [name for name in SUPERVISOR_LIMITS[:-1] if getattr(options, name) is None]
    p = options.policy
    if p.max_consecutive is None and (p.window is None or p.max_rate is None):
        off.append("missed_ticks")
    return off


def hardware_params(config: RunConfig, daq_url: str) -> str:
    """The parameter set of the plant a hardware run drives: config.params, or twin://PRESET's
    preset; otherwise ValueError (the scenario's default preset is not the rig)."""
    if config.params:
        return config.params
    url = parse_daq_url(daq_url)
    if url.scheme == "twin" and url.target != "mystery":   # a mystery bench's plant is unknown
        return url.target or "lab-arm"   # what twin:// opens without a target
    raise ValueError(f"a hardware run on {daq_url!r} needs --params FILE or --preset NAME: the parameter set "
                     "of the plant on this bench (logged, attached as its model, and checked by the interlock); "
                     "the scenario's default preset is not your rig")


class BenchGuard(TwinGuard):
    """`run_pipeline`'s steps for a bench (order: `TwinGuard`): interlock first; device clock or
    `RealTimeClock`; supervisor and e-stop; live line; real-time tuning last, right before the
    loop; the clock's, supervisor's and link's counts logged after it."""

    def __init__(self, options: HardwareOptions, stream: TextIO) -> None:
        self.options, self.stream = options, stream
        self.estop = EStop()
        self.close_errors: list[str] = []
        self.tuning: dict[str, Any] = {}

    def check(self, prep: Prepared) -> None:
        o = self.options
        self.interlock = check_interlock(o, prep)
        sensor = prep.params.sensor
        self.soft_limits = soft_limits_volts(o.soft_limits, prep.params.joint.range, sensor.volts_per_rad,
                                             sensor.offset, plant=prep.params.name)
        self.off = limits_off(o)
        self.limit_warnings = (["every safety supervisor limit is off: " + ", ".join(self.off)]
                               if self.off == list(SUPERVISOR_LIMITS) else [])

    @contextlib.contextmanager
    def open(self, prep: Prepared, config: RunConfig) -> Iterator[DAQ]:
        """options.daq, after the warnings; closed when the block ends (an error closing it: close_errors)."""
        daq = open_daq(self.options.daq)
        try:
            for warning, shown in ((OVERRIDE_WARNING, self.options.override_interlock),
                                   (ALL_LIMITS_OFF_WARNING, self.limit_warnings)):
                if shown:
                    self.stream.write(warning + "\n")
            self.stream.flush()
            yield daq
        finally:
            try:
                daq.close()
            except Exception as exc:  # noqa: BLE001 - reported in summary.json
                self.close_errors.append(describe_error(exc))

    def clock(self, daq: DAQ, prep: Prepared) -> Any:
        """The device's own sample clock (with the missed-tick policy) or a `RealTimeClock`."""
        o, self.period = self.options, prep.period
        clock = daq.native_clock(prep.period)
        if clock is None:
            clock = RealTimeClock(prep.period, policy=o.policy, spin=o.spin)
        elif isinstance(clock, DeviceClock):
            clock.policy = o.policy
        realtime = isinstance(clock, (RealTimeClock, DeviceClock))
        self.limits = SafetyLimits.for_hardware(
            daq.output_range, daq.input_range, slew=o.slew, soft_limits=self.soft_limits,
            stuck_ticks=o.stuck_ticks, max_rate=o.max_rate, watchdog=o.watchdog if realtime else None,
            max_loss_rate=o.max_loss_rate, loss_window=o.loss_window)
        if hasattr(daq, "supervise_link"):  # a DAQ with a link (serial://) enforces its loss rate
            daq.supervise_link(self.limits.max_loss_rate, self.limits.loss_window)
        return clock

    def metadata(self, meta: dict[str, str], daq: DAQ, clock: Any) -> dict[str, str]:
        """srarm.interlock and srarm.hardware: the interlock's verdict, the limits, what is off."""
        o = self.options
        self.hardware_meta = {"interlock": self.interlock, "limits": self.limits.to_dict(), "limits_off": self.off,
                              "warnings": self.limit_warnings, "clock": type(clock).__name__,
                              "policy": dataclasses.asdict(o.policy), "estop_keys": o.estop_keys,
                              "estop_signals": [signal.Signals(s).name for s in o.estop_signals],
                              "tuning_requested": dataclasses.asdict(o.tuning)}
        return {**meta, "interlock": self.interlock["status"], "hardware": dumps(self.hardware_meta, indent=None)}

    def safety(self, daq: DAQ, log: RunLogger, clock: Any) -> SafetySupervisor:
        if hasattr(clock, "on_event"):
            clock.on_event = log.event
        self.supervisor = SafetySupervisor(self.limits, period=self.period, on_event=log.event, estop=self.estop)
        return self.supervisor

    def recorders(self, daq: DAQ, prep: Prepared, clock: Any) -> list[Any]:
        return [LiveLine(self.stream, period=prep.period, volts_per_rad=prep.params.sensor.volts_per_rad, clock=clock,
                         daq=daq)] if self.options.live and isatty(self.stream) else []

    @contextlib.contextmanager
    def running(self, log: RunLogger) -> Iterator[None]:
        o, stream = self.options, self.stream
        log.event(0, "hardware", "start", dumps(self.hardware_meta, indent=None))
        with self.estop.armed(signals=o.estop_signals, keys=o.estop_keys):
            if o.estop_keys and isatty(sys.stdin):
                stream.write(f"e-stop: press {' or '.join(repr(k) for k in o.estop_keys.split())} "
                             f"(or send {', '.join(signal.Signals(s).name for s in o.estop_signals)})\n")
            # last: the logger's writer (and its child process), the e-stop's key reader and
            # the DAQ exist already, so they keep the normal scheduler and every CPU
            with realtime_tuning(o.tuning) as tuning:
                self.tuning = tuning.results
                if not o.tuning.empty:
                    for line in tuning.lines():
                        stream.write(f"tuning: {line}\n")
                    log.event(0, "hardware", "tuning", dumps(tuning.results, indent=None))
                yield

    def finished(self, log: RunLogger, clock: Any, daq: DAQ, ticks: int) -> None:
        self.clock_stats = clock.stats
        self.link = daq.link_report() if hasattr(daq, "link_report") else None
        self.supervisor_counts = SafetyCounts.of(self.supervisor.counts())
        self.trips = tuple(str(t) for t in self.supervisor.trips)
        log.event(min(clock.index, ticks), "hardware", "counts", dumps(self.report().counts(), indent=None))

    def report(self) -> HardwareReport:
        """The hardware's counts (taken right after the loop) and the errors closing the DAQ so far."""
        return HardwareReport(self.interlock["status"], self.tuning, self.clock_stats, self.supervisor_counts,
                              self.trips, self.link, tuple(self.close_errors))

    def plant(self, prep: Prepared, daq: DAQ) -> str:
        return self.options.daq


def run_hardware(config: RunConfig, options: HardwareOptions, *, stream: TextIO | None = None,
                 live: LiveOptions | None = None, progress: Callable[[int, int], None] | None = None) -> RunOutcome:
    """Run config's experiment on options.daq: run.mcap, summary.json and plots under config.out;
    config.params names the plant (`hardware_params`). stream: warnings and the live line (default
    stderr). live, progress: as `run_pipeline`. The outcome's `hardware` holds the counts."""
    stream = sys.stderr if stream is None else stream
    config = dataclasses.replace(config, daq=options.daq, params=hardware_params(config, options.daq))
    return run_pipeline(config, BenchGuard(options, stream), progress=progress, live=live)
