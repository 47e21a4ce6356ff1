"""`srarm-twin export`: a run's topics as CSV files."""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path

from ..csvexport import export_csv
from ..outputs import add_force_option, claim_folder, claimed
from ..reader import TruncatedLogWarning, load_run

DESCRIPTION = """\
Write each topic of a run's MCAP log as a CSV file in DIR: srarm_reference.csv,
srarm_measurement.csv, ... One header row; the first column is the log time in seconds,
then one column per field (lists as one column per element: weights[0], weights[1], ...;
nested fields by dotted name: rotation.y). A truncated log (a killed run) exports what was
recovered, with a note."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="export a run's topics as CSV files", description=DESCRIPTION,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", type=Path, metavar="RUN.mcap", help="the run's log")
    p.add_argument("--csv", type=Path, required=True, metavar="DIR", help="folder for the CSV files (created)")
    add_force_option(p)
    p.add_argument("--topic", action="append", metavar="T",
                   help="export only this topic (repeatable; default: every topic)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    out = claimed(claim_folder(args.csv, force=args.force, option="--csv"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TruncatedLogWarning)
        log = load_run(args.log, topics=args.topic)
    if log.recovery is not None:
        print(f"note: {log.recovery.note}")
    paths = export_csv(log, out, topics=args.topic)
    for path in paths:
        print(f"wrote {path}")
    return 0
