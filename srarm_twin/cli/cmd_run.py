"""`srarm-twin run`: one experiment on the twin, with its log, summary and plots."""

from __future__ import annotations

import argparse
import dataclasses
import sys
import traceback
from pathlib import Path

from controllers.afir import MAX_TAPS
from hardware import SafetyLimits

from srarm_twin.experiments.experiment import RunConfig, run_experiment
from srarm_twin.experiments.results import RunOutcome
from srarm_twin.live import LiveOptions, add_live_options, live_from_args, live_summary_line
from srarm_twin.logs.outputs import add_force_option, claim_folder, claimed
from srarm_twin.core.scenarios import LIMITS_HELP, scenario, tick_count
from srarm_twin.cli import EXIT_CODES, EXIT_OK, EXIT_SIGNAL, EXIT_STOPPED, command_parser
from srarm_twin.cli.progress import Progress, tick_progress

#: the end of `run`'s and `hw run`'s --help: input limits, what becomes of a bad command, exit statuses
RUN_LIMITS = (f"Limits: {LIMITS_HELP};\na reference within the sensor's and the DAQ's range; AFIR at most "
              f"{MAX_TAPS} taps.\nCommands (twin and hardware alike): a NaN, infinite or absurd command (beyond "
              f"±{SafetyLimits.command_bound:g} V)\nstops the run at 0 V (exit 3); a finite one beyond the DAQ's "
              "range is clamped, counted in\nsummary.json (\"safety\") and warned about.\n\n" + EXIT_CODES)

DESCRIPTION = """\
Run one experiment: the scenario's reference drives the controller around the twin
through the same DAQ seam as the bench, at --rate Hz in lockstep (no wall time).
Writes DIR/run.mcap (the log: open it in Foxglove or with srarm_twin.load_run),
DIR/summary.json (RMS and max tracking error over the whole run and over the last 40 %,
steady-state error at the end of each constant segment, max |u|, max slew, final weights
and their spread) and PNG plots of the thesis figures (tracking, error, control input,
weights, and all four stacked in overview.png).

Scenarios: square, sine, sampled-sine, time-varying, step, chirp, prbs, or a TOML file;
`srarm-twin scenarios` describes each, with its default preset, duration and controller.

""" + RUN_LIMITS


def add_run_options(p: argparse.ArgumentParser, *, preset_help: str = "parameter preset (default: the scenario's)",
                    params_help: str = "parameter TOML file instead of a preset") -> None:
    """The options `run` shares with commands that run experiments (`hw run`)."""
    p.add_argument("--scenario", default="square", metavar="S",
                   help="scenario name or TOML file (default: square)")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--preset", metavar="P", help=preset_help)
    src.add_argument("--params", metavar="FILE", help=params_help)
    p.add_argument("--controller", metavar="NAME",
                   help="afir | pid | none | module:Class | path/file.py:Class (default: the scenario's, usually afir)")
    p.add_argument("--config", metavar="FILE",
                   help="controller config TOML (fields of the law; default: the thesis values)")
    p.add_argument("--duration", type=float, metavar="T", help="seconds to run (default: the scenario's)")
    p.add_argument("--rate", type=float, default=1000.0, metavar="HZ", help="control rate (default: 1000)")
    p.add_argument("--seed", type=int, metavar="N", help="seed for AFIR's randn θ(0) and the sensor noise")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="folder for the log, summary and plots")
    add_force_option(p)
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")


def config_from_args(args: argparse.Namespace) -> RunConfig:
    """The run's config, its out --out as `outputs.claim_folder` allows (checked first, then claimed)."""
    config = RunConfig(scenario=args.scenario, params=args.params or args.preset, controller=args.controller,
                       controller_config=args.config, duration=args.duration, rate=args.rate, seed=args.seed,
                       out=args.out, plots=not args.no_plots)
    return dataclasses.replace(config, out=claimed(claim_folder(args.out, force=args.force)))


def register(sub: argparse._SubParsersAction) -> None:
    p = command_parser(sub, "run", DESCRIPTION)
    add_run_options(p)
    p.add_argument("--video", action="store_true",
                   help="also render the log to DIR/run.mp4 after the run (as `srarm-twin render`, offscreen)")
    add_live_options(p)


def execute(config: RunConfig, *, command: str = "run", debug: bool = False, live: LiveOptions | None = None) -> int:
    """Run with a progress bar (and a live view when asked), print the headline figures; the exit
    status (`finish`; `command` names the CLI command in its messages)."""
    sc = scenario(config.scenario)
    period = 1.0 / config.rate
    n = tick_count(config.duration or sc.duration, period)
    with tick_progress(n, f"{sc.name}", period=period) as progress:
        outcome = run_experiment(config, progress=progress, live=live)
        progress(outcome.result.ticks, n)   # the loop reports every 1000 ticks: the last few
    s = outcome.summary
    f = s.figures
    print(f"{sc.name} on {s.preset} with {s.controller}: {outcome.result.ticks} ticks "
          f"in {outcome.result.wall_time:.2f} s wall ({outcome.result.reason})")
    print(f"  RMS error {f.rms_error:.4f} V (last 40 %: {f.rms_error_last40:.4f} V), "
          f"max |e| {f.max_abs_error:.3f} V")
    if f.steady_state:
        ss = [abs(seg.error) for seg in f.steady_state]
        print(f"  steady-state |e| at the {len(ss)} segment ends: first {ss[0]:.4f} V, last {ss[-1]:.4f} V "
              f"({100 * ss[-1] / f.full_scale:.2f} % of full scale), "
              f"max over the last 60 % {f.max_abs_steady_state_late:.4f} V")
    print(f"  max |u| {f.max_abs_command:.2f} V, max slew {f.max_slew:.1f} V/s")
    if f.weight_mean is not None:
        print(f"  final weights: mean {f.weight_mean:.4f}, spread (std/mean) {100 * f.weight_spread:.2f} %")
    return finish(command, outcome, debug=debug)


def finish(command: str, outcome: RunOutcome, *, debug: bool = False) -> int:
    """A run's last lines (`run`, `hw run`): live view, files written, a stderr warning when commands
    were clamped; unless completed, one stderr line on why and the 0 V. Returns the exit status."""
    s, result = outcome.summary, outcome.result
    if s.live is not None:
        print(f"  {live_summary_line(s.live)}")
    print(f"  wrote {outcome.log_path}, {outcome.out / 'summary.json'}"
          + (f", {len(outcome.plots)} plots" if outcome.plots else ""))
    if s.safety.clamped:
        print(f"srarm-twin {command}: warning: the controller's command was beyond the DAQ's output range "
              f"on {s.safety.clamped} ticks and was clamped (summary.json \"safety\"; the log's first \"command "
              "clamped\" event says when)", file=sys.stderr)
    if result.completed:
        return EXIT_OK
    if debug and result.error is not None:
        traceback.print_exception(result.error, file=sys.stderr)
    if result.reason == "interrupted" and result.signum:
        status, why = EXIT_SIGNAL + result.signum, f"{result.detail} at tick {result.ticks}"
    else:
        status = EXIT_STOPPED
        why = {"safety": "stopped by the safety layer: ", "error": "stopped by a fault: "}.get(result.reason, "")
        why += result.detail
    print(f"srarm-twin {command}: {why}; {result.zero_volts()} (exit {status})", file=sys.stderr)
    return status


def run(args: argparse.Namespace) -> int:
    if args.video:
        from srarm_twin.render.gl import backend

        backend()  # no usable GL backend: say so before the run, not after it
    live = live_from_args(args)   # a bad --live-rate is refused before the output folder is claimed
    config = config_from_args(args)
    status = execute(config, debug=args.debug, live=live)
    if args.video:
        from srarm_twin.render.run import render_run

        with Progress(None, "render run.mp4", unit="frames") as frames:
            video = render_run(config.out / "run.mcap", config.out / "run.mp4", progress=frames.update)
        print(f"  wrote {video}")
    return status
