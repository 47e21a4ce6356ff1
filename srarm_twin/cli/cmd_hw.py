"""`srarm-twin hw run` (an experiment on the bench) and `srarm-twin hw lateness` (the clock)."""

from __future__ import annotations

import argparse
import math
import re
import sys
from contextlib import nullcontext
from pathlib import Path

from hardware import (HARDWARE_DEFAULTS, SOFT_LIMIT_FRACTION, SOFT_LIMITS_FROM_PARAMS, OverrunPolicy, TuningRequest,
                      measure_lateness, realtime_tuning)
from hardware.estop import isatty

from srarm_twin.core.jsonout import dumps
from srarm_twin.experiments.hw import HardwareOptions, run_hardware
from srarm_twin.live import add_live_options, live_from_args
from srarm_twin.core.scenarios import check_duration, check_rate, scenario, tick_count
from srarm_twin.cli.cmd_run import RUN_LIMITS, add_run_options, config_from_args, finish
from srarm_twin.cli.progress import tick_progress
from srarm_twin.cli import command_parser

POLICY = OverrunPolicy()   # the missed-tick defaults

RUN_DESCRIPTION = """\
Run one experiment on real hardware (or on the emulator, or the twin) through the DAQ at
--daq, with the same options, log (DIR/run.mcap), summary and plots as `srarm-twin run`.

DAQ URLs:
  serial:///dev/ttyACM0?baud=2000000   the microcontroller bridge (hardware/firmware/),
                                       or `srarm-twin emulate`'s pty
  comedi:///dev/comedi0?ai=0&ao=0      the PCI-1711 via comedilib (unipolar output unless a
                                       level shifter is wired: see ao_gain/ao_offset)
  nidaqmx://Dev1/ai0,ao0               NI-DAQmx, hardware-timed single point
  twin://lab-arm                       the twin itself (lockstep, a dry run)
  twin://mystery?seed=N                a bench to practise on: lab-arm with undisclosed parameters
                                       (no ground truth; name the plant: --preset lab-arm)
Options of each are in hardware/README.md.

--params FILE or --preset NAME is required: the parameter set of the plant on this bench
(logged, attached to the log as its model, checked by the interlock); only a twin://PRESET
DAQ defaults to its own preset.

The run refuses to start unless --validation names a passing validation.json (from
`srarm-twin validate`) of the same controller (name or module:Class) at the same --rate,
whose controller config and parameter hashes match this run's; --override-interlock skips
that check, loudly, and the log records it.

The supervisor clamps the command to the DAQ's range and its slew to --slew, and stops the
run with the output at 0 V on: a reading beyond --soft-limits, a reading that is NaN, out of
range, stuck at a rail (--stuck-ticks) or jumps faster than --max-rate, no measurement for
--watchdog s, too many missed ticks (--max-consecutive-misses, --miss-window/--max-miss-rate),
a link losing more than --max-loss-rate of its frames (either way) over --loss-window ticks,
a lost link, the device's watchdog or sensor fault, the e-stop (a key, SIGUSR1, SIGQUIT), or
any other signal that would end the process (SIGHUP: the terminal closed, SIGTERM, SIGINT, ...).
Every trip and missed tick is logged on /srarm/event; summary.json says how the run ended
and whether the device confirmed the 0 V. Each limit takes 'off' (or 'none');
turning every one off is allowed, with a loud warning on stderr and in the log's metadata.
A negative --soft-limits is written --soft-limits=-8,8 or --soft-limits -8,8.

""" + RUN_LIMITS


OFF = ("off", "none")

#: what argparse takes as a value, not an option: -8, -0.5, -8,8, -1e-3,2 (so that
#: `--soft-limits -8,8` parses as `--soft-limits=-8,8` does)
NEGATIVE_VALUE = re.compile(r"^-\.?\d[\d.eE+-]*(,[-+]?\.?\d[\d.eE+-]*)?$")


def _soft_limits(text: str) -> tuple[float, float] | str | None:
    """'LOW,HIGH' sensor volts (finite, LOW < HIGH), 'off', or 'params' (from the plant's parameters)."""
    if text.strip().lower() in OFF:
        return None
    if text.strip().lower() == SOFT_LIMITS_FROM_PARAMS:
        return SOFT_LIMITS_FROM_PARAMS
    try:
        lo, hi = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LOW,HIGH in volts (e.g. -8,8) or 'off', got {text!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise argparse.ArgumentTypeError(f"expected finite LOW < HIGH in volts, got {text!r}")
    return lo, hi


def _off_or(kind: type, what: str):
    """An argparse type: 'off'/'none' -> None, else a finite `kind` (the limit's own checks follow)."""
    def convert(text: str) -> float | int | None:
        if text.strip().lower() in OFF:
            return None
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what} or 'off', got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"expected a finite {what} or 'off', got {text!r}")
        return value
    convert.__name__ = what   # argparse names the type in its messages
    return convert


def add_tuning_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("real-time tuning (each tried only when asked; failures reported, never fatal)")
    g.add_argument("--fifo", type=int, metavar="PRIO", help="run under SCHED_FIFO at this priority (1-99)")
    g.add_argument("--mlock", action="store_true", help="lock all memory (mlockall)")
    g.add_argument("--dma-latency", type=int, metavar="US",
                   help="hold /dev/cpu_dma_latency at US microseconds (0: no deep C-states)")
    g.add_argument("--gc-freeze", action="store_true", help="freeze and disable Python's garbage collector")
    g.add_argument("--cpu", type=int, metavar="N", help="pin the process to CPU N")


def tuning_from_args(args: argparse.Namespace) -> TuningRequest:
    return TuningRequest(fifo=args.fifo, mlock=args.mlock, dma_latency=args.dma_latency,
                         gc_freeze=args.gc_freeze, cpu=args.cpu)


def register(sub: argparse._SubParsersAction) -> None:
    hw = command_parser(sub, "hw", "Hardware runs and the real-time clock. `srarm-twin hw COMMAND --help`.")
    hw_sub = hw.add_subparsers(dest="hw_command", metavar="COMMAND", required=True)

    p = hw_sub.add_parser("run", help="run one experiment through a hardware DAQ", description=RUN_DESCRIPTION,
                          formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--daq", required=True, metavar="URL", help="the DAQ to run on (see above)")
    add_run_options(p, preset_help="parameter preset of the plant on this bench (see above)",
                    params_help="parameter TOML file of the plant on this bench (e.g. from `srarm-twin calibrate`)")
    g = p.add_argument_group("interlock")
    g.add_argument("--validation", type=Path, metavar="FILE",
                   help="validation.json of `srarm-twin validate` for this controller, rate, config and parameters")
    g.add_argument("--override-interlock", action="store_true",
                   help="run without a matching validation (loud warning; recorded in the log)")
    d = HARDWARE_DEFAULTS
    s = p.add_argument_group("safety supervisor (volts at the DAQ seam; 'off' disables a limit)")
    s.add_argument("--slew", type=_off_or(float, "V/s"), default=d["slew"], metavar="V/S",
                   help=f"command slew limit, V/s (default {d['slew']:g}, the thesis bench's)")
    s.add_argument("--soft-limits", type=_soft_limits, default=SOFT_LIMITS_FROM_PARAMS, metavar="LOW,HIGH",
                   help="sensor volts beyond which the output goes to 0 V and the run stops; inside the hard "
                        f"stops (default '{SOFT_LIMITS_FROM_PARAMS}': {SOFT_LIMIT_FRACTION * 100:g} %% of the way "
                        "to each hard stop, joint.range, or to ±π without stops, in sensor volts: the soft limits "
                        "validation checks)")
    s.add_argument("--stuck-ticks", type=_off_or(int, "ticks"), default=d["stuck_ticks"], metavar="M",
                   help=f"stop when the sensor sits at a rail for M ticks (default {d['stuck_ticks']})")
    s.add_argument("--max-rate", type=_off_or(float, "V/s"), default=d["max_rate"], metavar="V/S",
                   help=f"stop on a sensor jump faster than this, V/s (default {d['max_rate']:g} = "
                        f"{d['max_rate'] * 1e-3:g} V per 1 ms tick)")
    s.add_argument("--watchdog", type=_off_or(float, "seconds"), default=d["watchdog"], metavar="S",
                   help=f"stop when two measurements are further apart than S seconds (default {d['watchdog']:g})")
    s.add_argument("--max-consecutive-misses", type=_off_or(int, "ticks"), default=POLICY.max_consecutive,
                   metavar="N", help=f"stop after N missed ticks in a row (default {POLICY.max_consecutive})")
    s.add_argument("--miss-window", type=_off_or(int, "ticks"), default=POLICY.window, metavar="W",
                   help=f"ticks of the sliding window for --max-miss-rate (default {POLICY.window})")
    s.add_argument("--max-miss-rate", type=_off_or(float, "fraction"), default=POLICY.max_rate, metavar="R",
                   help=f"stop when more than R of the window's ticks were missed (default {POLICY.max_rate:g})")
    s.add_argument("--max-loss-rate", type=_off_or(float, "fraction"), default=d["max_loss_rate"], metavar="R",
                   help="stop when more than R of the link's frames (either way) of the last --loss-window "
                        f"ticks were lost (serial://; default {d['max_loss_rate']:g})")
    s.add_argument("--loss-window", type=int, default=d["loss_window"], metavar="W",
                   help=f"ticks of the sliding window for --max-loss-rate (default {d['loss_window']})")
    s.add_argument("--estop-keys", default="e", metavar="KEYS",
                   help="keys that trigger the e-stop in a terminal (default 'e'; '' for none)")
    s.add_argument("--no-live", action="store_true", help="no live status line")
    s.add_argument("--spin", type=float, default=HardwareOptions.spin, metavar="S",
                   help="software clock only: busy-wait this long before each deadline (default 0.0002)")
    add_tuning_options(p)
    add_live_options(p)
    p._negative_number_matcher = NEGATIVE_VALUE   # argparse's own hook (a parser attribute since 2.7)

    lat = hw_sub.add_parser("lateness", help="measure the real-time clock's lateness on this machine",
                            description="Run an empty loop on the real-time clock and print how late each tick "
                                        "returned: p50/p99/max in µs and the ticks missed.")
    lat.add_argument("--seconds", type=float, default=10.0, metavar="T", help="how long (default 10)")
    lat.add_argument("--rate", type=float, default=1000.0, metavar="HZ", help="tick rate (default 1000)")
    lat.add_argument("--spin", type=float, default=HardwareOptions.spin, metavar="S",
                     help="busy-wait before each deadline, s (default 0.0002; 0 = sleep only)")
    lat.add_argument("--json", action="store_true", help="print the figures as JSON")
    add_tuning_options(lat)
    lat.set_defaults(func=lateness)


def run(args: argparse.Namespace) -> int:
    live = live_from_args(args)       # refused before the output folder is claimed
    config = config_from_args(args)   # --out as claimed: a hardware log is never overwritten
    same = ("daq", "validation", "override_interlock", "slew", "soft_limits", "stuck_ticks", "max_rate", "watchdog",
            "max_loss_rate", "loss_window", "spin")   # options named as HardwareOptions' fields
    options = HardwareOptions(
        **{name: getattr(args, name) for name in same}, tuning=tuning_from_args(args),
        policy=OverrunPolicy(max_consecutive=args.max_consecutive_misses, window=args.miss_window,
                             max_rate=args.max_miss_rate), estop_keys=args.estop_keys or None, live=not args.no_live)
    period = 1.0 / config.rate
    ticks = tick_count(config.duration or scenario(config.scenario).duration, period)
    live_line = options.live and isatty(sys.stderr)   # it shows the run's time itself
    with nullcontext() if live_line else tick_progress(ticks, "hw run", period=period, unit="s") as progress:
        outcome = run_hardware(config, options, live=live, progress=progress)
        if progress is not None:
            progress(outcome.result.ticks, ticks)   # the loop reports every 1000 ticks: the last few
    s, hw = outcome.summary, outcome.hardware
    f = s.figures
    print(f"{s.scenario} on {args.daq} with {s.controller}: {outcome.result.ticks} ticks in "
          f"{outcome.result.wall_time:.2f} s wall ({outcome.result.reason}); interlock {hw.interlock}")
    print(f"  RMS error {f.rms_error:.4f} V, max |e| {f.max_abs_error:.3f} V, max |u| "
          f"{f.max_abs_command:.2f} V, max slew {f.max_slew:.1f} V/s")
    print(f"  missed ticks {hw.missed} (longest run {hw.longest_run}); supervisor "
          f"{hw.supervisor.clamped} clamped, {hw.supervisor.slew_limited} slew-limited")
    if hw.link is not None:
        link = hw.link   # the serial DAQ's `link_report()`
        print(f"  link: {link['frames']} frames, {link['lost']} lost, {link['bad_frames']} rejected; the device "
              f"saw {link['device_rx_errors']} bad or lost; command latency (ticks: count) "
              f"{link['command_latency_ticks']}")
    status = finish("hw run", outcome, debug=args.debug)
    if not outcome.result.completed and hw.missed and "ticks missed" in outcome.result.detail:
        print(f"srarm-twin hw run: the clock missed deadlines: this machine did not keep {args.rate:g} Hz (a loaded "
              "CPU, or an emulator sharing it; `srarm-twin hw lateness` measures it, --fifo PRIO and --cpu N help). "
              "A dry run on the emulator tolerates more with a higher --max-miss-rate and --max-consecutive-misses; "
              "twin://PRESET never misses (lockstep)", file=sys.stderr)
    return status


def lateness(args: argparse.Namespace) -> int:
    check_rate(args.rate, what="--rate")
    tick_count(check_duration(args.seconds, what="--seconds"), 1.0 / args.rate)   # limits as a run's
    with realtime_tuning(tuning_from_args(args)) as report:
        result = measure_lateness(args.seconds, args.rate, spin=args.spin)
    result["tuning"] = report.results
    if args.json:
        print(dumps(result))
        return 0
    for line in report.lines():
        print(f"tuning: {line}")
    print(f"{result['ticks']} ticks at {args.rate:g} Hz over {args.seconds:g} s (spin {args.spin * 1e6:g} µs): "
          f"lateness p50 {result['lateness_p50_us']:.1f} µs, p99 {result['lateness_p99_us']:.1f} µs, "
          f"max {result['lateness_max_us']:.1f} µs; missed {result['missed']} "
          f"(longest run {result['longest_run']})")
    return 0
