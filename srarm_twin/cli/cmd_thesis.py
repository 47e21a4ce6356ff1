"""`srarm-twin thesis`: reproduce the thesis's experiments and write the report."""

from __future__ import annotations

import argparse
from pathlib import Path

from srarm_twin.logs.outputs import add_force_option, claim_folder, claimed
from srarm_twin.experiments.thesis import EXPERIMENTS, reproduce_thesis
from srarm_twin.cli.progress import stage_printer
from srarm_twin.cli import command_parser


def register(sub: argparse._SubParsersAction) -> None:
    keys = ", ".join(e.key for e in EXPERIMENTS)
    p = command_parser(sub, "thesis", f"""\
Run the thesis's experiments on the twin — figs. 5.2–5.7 on the thesis presets (square on
thesis-square, sine on thesis-sine) and the chapter-6 bench experiments on lab-arm (sine,
sampled sine, square, time-varying) — each with its log, summary and plots under
DIR/<key>/, and write DIR/report.md with every figure beside the thesis's stated result.
About a minute or two on a laptop core.
Keys (--only): {keys}.""")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="folder for the runs and report.md")
    add_force_option(p)
    p.add_argument("--seed", type=int, default=0, help="seed of AFIR's randn θ(0) (default 0)")
    p.add_argument("--only", metavar="KEY", action="append", choices=[e.key for e in EXPERIMENTS],
                   help="run only this experiment (repeatable)")
    p.add_argument("--bench", metavar="PRESET|TOML", default=None,
                   help="parameters for the chapter-6 runs instead of lab-arm (e.g. a calibrated bench)")
    p.add_argument("--no-frames", action="store_true", help="skip the rendered key frames")


def run(args: argparse.Namespace) -> int:
    chosen = tuple(e for e in EXPERIMENTS if not args.only or e.key in args.only)
    out = claimed(claim_folder(args.out, force=args.force))
    say, started = stage_printer("thesis"), iter(range(1, len(chosen) + 1))
    report = reproduce_thesis(out, seed=args.seed, experiments=chosen, frames=not args.no_frames, bench=args.bench,
                              progress=lambda message: say(f"[{next(started, len(chosen))}/{len(chosen)}] {message}"))
    print(f"wrote {report}")
    return 0
