"""`srarm-twin bench`: the twin's speed, as ratios against bare MuJoCo in the same process."""

from __future__ import annotations

import argparse

from benchmarks.suite import GROUPS, BenchSettings, format_table, run_benchmarks
from srarm_twin.core.jsonout import dumps
from srarm_twin.cli.progress import stage_printer

DESCRIPTION = """\
Measure the twin and print one table: medians over repeats with min–max beside, each row
saying what was measured. Rows: the closed-loop twin run (AFIR, logging on and off) in
ticks/s and its ratio to a bare mujoco.mj_step loop on the same compiled model (interleaved
repeats, so machine noise hits both); the AFIR step alone (one copy, and B copies); the
batched closed loop (B = 1024 through BatchTwin / mujoco.batch) in env-steps/s and its ratio
to bare Batch.step with the same threads; the logging overhead; BatchTwin.truth() per tick;
then rendering fps at 640×480, validation wall time (256 variants × 60 s), the real-time
clock's lateness at 1 kHz and calibration wall time, where those features exist (a row
says "not yet" otherwise). Targets: closed loop >= 0.5× bare mj_step, batched >= 0.8× bare
Batch.step. The full run takes a few minutes; --quick under 20 s (the same rows from 2 s runs, B = 256, the
plug-ins' quick forms: no figures to quote, a smoke test)."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="benchmark the twin against bare MuJoCo", description=DESCRIPTION,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true",
                   help="short runs and few repeats (under 20 s; for smoke tests, not for figures)")
    p.add_argument("--json", action="store_true", help="print the results as JSON instead of the table")
    p.add_argument("--only", metavar="GROUPS",
                   help=f"comma-separated groups to run (default: all): {', '.join(GROUPS)}")
    p.add_argument("--preset", default="thesis-square", metavar="P",
                   help="parameter preset the twin rows use (default: thesis-square)")
    p.add_argument("--repeats", type=int, metavar="N", help="repeats of each closed-loop and AFIR row "
                   "(default: 5, or 3 with --quick)")
    p.add_argument("--batch", type=int, metavar="B", help="copies in the batched rows (default: 1024, "
                   "or 256 with --quick)")
    p.add_argument("--threads", type=int, default=0, metavar="N",
                   help="mujoco.batch threads for the batched rows (default: 0 = all CPUs)")
    p.set_defaults(func=run)


def settings_from_args(args: argparse.Namespace) -> BenchSettings:
    overrides: dict = {"preset": args.preset, "nthread": args.threads}
    if args.only:
        overrides["groups"] = tuple(g.strip() for g in args.only.split(",") if g.strip())
    if args.repeats is not None:
        overrides["repeats"] = args.repeats
    if args.batch is not None:
        overrides["batch"] = args.batch
    return BenchSettings.quick_settings(**overrides) if args.quick else BenchSettings(**overrides)


def run(args: argparse.Namespace) -> int:
    settings = settings_from_args(args)
    say = stage_printer("bench", transient=True)
    report = run_benchmarks(settings, progress=say)
    say("")
    print(dumps(report.to_dict()) if args.json else format_table(report))
    return 0
