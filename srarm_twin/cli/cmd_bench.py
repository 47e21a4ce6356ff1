"""`srarm-twin bench`: the project's speed, as ratios against baselines measured beside it."""

from __future__ import annotations

import argparse

from benchmarks.suite import GROUPS, BenchSettings, format_table, run_benchmarks
from srarm_twin.core.jsonout import dumps
from srarm_twin.cli.progress import stage_printer
from srarm_twin.cli import command_parser

DESCRIPTION = """\
Measure the twin and print one table: medians over repeats with min–max beside, each row a
ratio against a baseline measured interleaved with it in this process (so machine noise hits
both), saying what was measured, its goal and whether the median meets it, and the command
that measures it again. Groups (--only) and their goals:
  closed_loop  the twin's run (AFIR; fused and per-tick) over a bare mj_step loop on the same
               model: logged >= 0.6, unlogged >= 0.8; `srarm-twin run` end to end >= 0.5
  peer         the unlogged run over a 40-line pure-float AFIR + mj_step peer: >= 1
  breakdown    where a logged per-tick tick goes (cProfile cumulative shares)
  afir, batch  the AFIR step alone; BatchTwin on mujoco.batch over bare Batch.step: >= 0.8
  render       `srarm-twin render` of a real log, end to end: >= 30 fps, >= 0.8 of a bare Renderer
  validate     the sweep's floor (bare Batch.step, same work) over its wall: >= 0.8
  clock        the real-time clock's lateness at 1 kHz against each tick's own deadline
  calibrate    rerun over replay calibration of the same recordings: <= 3; the rig case
               (two 5 s closed-loop logs at 200 Hz, 5 parameters, Python firmware): <= 60 s
  live         the loop with a live viewer connected and without
  logs         the mcap library's Writer over our chunk encoder on the same messages: >= 1
  memory       peak RSS of a 600 s run over a 60 s run: <= 1.5
The full run takes a while (validate alone is 256 variants × 60 s); --quick runs the same
work shorter (a smoke test: ratios close to the full run's, not figures to quote)."""


def register(sub: argparse._SubParsersAction) -> None:
    p = command_parser(sub, "bench", DESCRIPTION)
    p.add_argument("--quick", action="store_true",
                   help="the same work, shorter, with fewer repeats (a smoke test, not figures)")
    p.add_argument("--json", action="store_true", help="print the results as JSON instead of the table")
    p.add_argument("--only", metavar="GROUPS",
                   help=f"comma-separated groups to run (default: all): {', '.join(GROUPS)}")
    p.add_argument("--preset", default="thesis-square", metavar="P",
                   help="parameter preset the twin rows use (default: thesis-square)")
    p.add_argument("--repeats", type=int, metavar="N", help="repeats of each closed-loop and AFIR row "
                   "(default: 5, or 3 with --quick)")
    p.add_argument("--batch", type=int, metavar="B", help="copies in the batched rows (default: 1024)")
    p.add_argument("--threads", type=int, default=0, metavar="N",
                   help="mujoco.batch threads for the batched rows (default: 0 = all CPUs)")


def settings_from_args(args: argparse.Namespace) -> BenchSettings:
    overrides = {"preset": args.preset, "nthread": args.threads,
                 **{name: getattr(args, name) for name in ("repeats", "batch") if getattr(args, name) is not None}}
    if args.only:
        overrides["groups"] = tuple(g.strip() for g in args.only.split(",") if g.strip())
    return BenchSettings.quick_settings(**overrides) if args.quick else BenchSettings(**overrides)


def run(args: argparse.Namespace) -> int:
    settings = settings_from_args(args)
    say = stage_printer("bench", transient=True)
    report = run_benchmarks(settings, progress=say)
    say("")
    print(dumps(report.to_dict()) if args.json else format_table(report))
    return 0
