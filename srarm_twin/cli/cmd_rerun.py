"""`srarm-twin rerun`: run a logged experiment again from its log alone."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from srarm_twin.experiments.experiment import rerun_config
from srarm_twin.live import add_live_options, live_from_args
from srarm_twin.logs.outputs import add_force_option, claim_folder, claimed
from srarm_twin.logs.reader import load_run
from srarm_twin.cli import EXIT_FAILED, command_parser
from srarm_twin.cli.cmd_run import execute

DESCRIPTION = """\
Run the experiment a log records again, on the twin, from the log alone: its metadata
holds the scenario, the full parameter set, the controller and its full configuration
(seed included), the rate and the tick count. They are written to DIR as scenario.toml,
params.toml and controller.toml, then the run goes as `srarm-twin run` would, writing
DIR/run.mcap, summary.json and the plots. With --check, the rerun's command sequence is
compared with the original's, bit for bit (exit status 1 if they differ)."""


def register(sub: argparse._SubParsersAction) -> None:
    p = command_parser(sub, "rerun", DESCRIPTION)
    p.add_argument("log", type=Path, metavar="RUN.mcap", help="the original run's log")
    p.add_argument("--out", type=Path, metavar="DIR", help="folder for the rerun (default: beside the log, "
                   "in <log folder>-rerun)")
    add_force_option(p)
    src = p.add_mutually_exclusive_group()
    src.add_argument("--preset", metavar="P", help="use this parameter preset instead of the logged parameters")
    src.add_argument("--params", metavar="FILE", help="use this parameter TOML file instead of the logged one")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--check", action="store_true", help="compare the rerun's commands with the original's")
    add_live_options(p)


def run(args: argparse.Namespace) -> int:
    out = args.out or args.log.resolve().parent.with_name(args.log.resolve().parent.name + "-rerun")
    if out.resolve() == args.log.resolve().parent:
        raise ValueError(f"--out {out} is the original run's folder; choose another")
    live = live_from_args(args)
    out = claimed(claim_folder(out, force=args.force))
    config = rerun_config(args.log, out, plots=not args.no_plots, params=args.params or args.preset)
    status = execute(config, command="rerun", live=live)
    if args.check:
        before = load_run(args.log, topics=["/srarm/command"])["/srarm/command"]["volts"]
        after = load_run(out / "run.mcap", topics=["/srarm/command"])["/srarm/command"]["volts"]
        if before.shape == after.shape and before.tobytes() == after.tobytes():
            print(f"  check: the {len(after)} commands are identical to the original's, bit for bit")
        else:
            n = min(len(before), len(after))
            diff = np.flatnonzero(before[:n].view(np.int64) != after[:n].view(np.int64))
            where = f"first at tick {diff[0]} ({before[diff[0]]!r} V vs {after[diff[0]]!r} V)" if len(diff) else \
                f"in length ({len(before)} vs {len(after)})"
            print(f"  check: the commands differ from the original's, {where}")
            return EXIT_FAILED
    return status
