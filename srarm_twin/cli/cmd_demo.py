"""`srarm-twin demo`: the main job on the twin, what `make demo` runs."""

from __future__ import annotations

import argparse
from pathlib import Path

from srarm_twin.experiments.experiment import RunConfig
from srarm_twin.logs.outputs import add_force_option, claim_folder, claimed
from srarm_twin.cli.cmd_run import execute
from srarm_twin.cli import command_parser


def register(sub: argparse._SubParsersAction) -> None:
    p = command_parser(sub, "demo", """\
Run the thesis's square-wave experiment (±4 V, 20 s period, 100 s) with the AFIR / leaky-NLMS
controller on the thesis-square twin, and leave the MCAP log, summary.json and the thesis
figures (tracking, error, control input, weights) in DIR.""")
    p.add_argument("--out", type=Path, default=Path("runs/demo"), metavar="DIR", help="default: runs/demo")
    add_force_option(p)
    p.add_argument("--seed", type=int, default=0, help="seed of AFIR's randn θ(0) (default 0)")


def run(args: argparse.Namespace) -> int:
    out = claimed(claim_folder(args.out, force=args.force))
    status = execute(RunConfig(scenario="square", params="thesis-square", controller="afir", seed=args.seed,
                               out=out), command="demo")
    print(f"open {out}/overview.png for the thesis figures 5.2-5.5; {out}/run.mcap opens in Foxglove")
    return status
