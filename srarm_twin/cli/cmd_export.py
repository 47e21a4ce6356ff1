"""`srarm-twin export`: a run's topics as CSV files."""

from __future__ import annotations

import argparse
from pathlib import Path

from srarm_twin.logs.csvexport import export_csv
from srarm_twin.logs.outputs import add_force_option, claim_folder, claimed
from srarm_twin.cli import command_parser

DESCRIPTION = """\
Write each topic of a run's MCAP log as a CSV file in DIR: srarm_reference.csv,
srarm_measurement.csv, ... One header row; the first column is the log time in seconds,
then one column per field (lists as one column per element: weights[0], weights[1], ...;
nested fields by dotted name: rotation.y). The log is read a chunk at a time. A truncated
log (a killed run) exports what was recovered, and a damaged chunk costs only itself: each is
named in a warning."""


def register(sub: argparse._SubParsersAction) -> None:
    p = command_parser(sub, "export", DESCRIPTION)
    p.add_argument("log", type=Path, metavar="RUN.mcap", help="the run's log")
    p.add_argument("--csv", type=Path, required=True, metavar="DIR", help="folder for the CSV files (created)")
    add_force_option(p)
    p.add_argument("--topic", action="append", metavar="T",
                   help="export only this topic (repeatable; default: every topic)")


def run(args: argparse.Namespace) -> int:
    out = claimed(claim_folder(args.csv, force=args.force, option="--csv"))
    paths = export_csv(args.log, out, topics=args.topic)  # a chunk at a time; lost chunks warned of
    for path in paths:
        print(f"wrote {path}")
    return 0
