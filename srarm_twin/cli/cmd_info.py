"""`srarm-twin info`: what a run's log (or a CSV recording) holds."""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path

import numpy as np

from srarm_twin.logs.reader import LostChunkWarning, TruncatedLogWarning, describe, load_run
from srarm_twin.fit.recording import add_mapping_arguments, load_recording, mapping_from_args
from srarm_twin.cli import command_parser

DESCRIPTION = """\
For a run's MCAP log: its topics with message counts, time spans and schemas, the run's
duration, the metadata (scenario, preset, controller, rate, versions, host, start time,
command line), the attachments, how the run stopped, and — for a file cut short by a
crash — what was recovered and what is missing.

For a CSV recording from another rig: give a column mapping (--mapping FILE and/or the
column options) and see the rows, rate, duration and ranges it loads as."""


def register(sub: argparse._SubParsersAction) -> None:
    p = command_parser(sub, "info", DESCRIPTION)
    p.add_argument("file", type=Path, metavar="FILE", help="a run.mcap, or a .csv or .mat with a column mapping")
    add_mapping_arguments(p)


def run(args: argparse.Namespace) -> int:
    if args.file.suffix.lower() == ".mcap":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", TruncatedLogWarning)
            warnings.simplefilter("ignore", LostChunkWarning)  # describe() lists the lost chunks
            log = load_run(args.file)
        for line in describe(log):
            print(line)
        return 0
    rec = load_recording(args.file, mapping_from_args(args))
    dt = np.diff(rec.time)
    print(f"{rec.meta.get('source', args.file)}: recording {rec.name!r}")
    padding = rec.meta.get("padding_rows")
    print(f"  {len(rec)} rows" + (f" (+{padding} padding rows dropped)" if padding else "")
          + f", {rec.duration:.3f} s, median rate {rec.rate:.2f} Hz"
          + (f" (steps {dt.min() * 1e3:.3g}–{dt.max() * 1e3:.3g} ms)" if len(dt) else ""))
    units = rec.meta.get("units", {})
    for name in ("command", "angle", "reference", "velocity"):
        v = getattr(rec, name)
        if v is not None:
            unit = units.get(name, "")
            extra = f" = {np.degrees(v.min()):.3g}…{np.degrees(v.max()):.3g} deg" if unit == "rad" else ""
            print(f"  {name:<9} {v.min():.4g} … {v.max():.4g} {unit}{extra}")
    for note in rec.meta.get("notes", []):
        print(f"  note: {note}")
    return 0
