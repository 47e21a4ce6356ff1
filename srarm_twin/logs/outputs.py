"""Where a command writes its results: never over earlier ones unless asked, never over a hardware log.

  claim = claim_folder(args.out, force=args.force)     # raises OutputExists (one line, exit 2)
  out = claim.path                                      # args.out, or OUT-2, OUT-3, ... (claim.note says why)
  claim_file(args.output, force=args.force)

A non-empty folder or an existing file is refused unless `force` (files are then written over,
nothing deleted). A hardware log (`hardware_logs`) is never overwritten: the output goes to the
first free OUT-2, OUT-3, ... Nothing is created here."""

from __future__ import annotations

import argparse
import warnings
from dataclasses import dataclass
from pathlib import Path


class OutputExists(ValueError):
    """The output folder or file exists and the command may not overwrite it."""


@dataclass(frozen=True)
class Claim:
    """Where to write (path) and, when that is not where the user asked, why (note, one line)."""

    path: Path
    note: str = ""


def add_force_option(parser: argparse.ArgumentParser, what: str = "the output folder") -> None:
    """The `--force` option of every command that writes results."""
    parser.add_argument("--force", action="store_true",
                        help=f"write into {what} even if it exists and is not empty (files of the same name are "
                             "overwritten; a hardware log never is: the output then goes to OUT-2, OUT-3, ...)")


def is_hardware_log(path: Path) -> bool:
    """Whether the .mcap at `path` was recorded on hardware (the DAQ URL in its "srarm" metadata
    not twin://) or cannot be told."""
    from srarm_twin.logs.reader import TruncatedLogWarning, load_run

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", TruncatedLogWarning)
            daq = str(load_run(path, topics=[]).metadata.get("srarm", {}).get("daq", ""))
    except Exception:  # noqa: BLE001 - any unreadable log is kept, whatever the reason
        return True
    return not daq.startswith("twin://")


def hardware_logs(path: Path) -> list[Path]:
    """The hardware logs at `path`: the file itself, or .mcap files in the folder and one level down."""
    if path.is_file():
        return [path] if path.suffix == ".mcap" and is_hardware_log(path) else []
    found = [*path.glob("*.mcap"), *path.glob("*/*.mcap")]
    return [p for p in sorted(found) if p.is_file() and is_hardware_log(p)]


def _next_free(path: Path, option: str) -> Path:
    """The first of path-2, path-3, ... that does not exist (a file: stem-2.suffix, ...)."""
    path = path if path.name else path.resolve()   # "." or ".." have no name to number
    stem, suffix = (path.stem, path.suffix) if path.is_file() else (path.name, "")
    for n in range(2, 1000):
        candidate = path.with_name(f"{stem}-{n}{suffix}")
        if not candidate.exists():
            return candidate
    raise OutputExists(f"{stem}-2{suffix} ... {stem}-999{suffix} all exist beside {path}; choose another {option}")


def claim_folder(path: str | Path, *, force: bool = False, option: str = "--out") -> Claim:
    """The folder a command may write into for `path` (see the module docstring)."""
    path = Path(path)
    if not path.exists():
        return Claim(path)
    if not path.is_dir():
        raise OutputExists(f"{option} {path} is a file, not a folder; choose another {option}")
    if not any(path.iterdir()):
        return Claim(path)
    if not force:
        raise OutputExists(f"{option} {path} exists and is not empty; pass --force to overwrite it "
                           f"or choose another {option}")
    logs = hardware_logs(path)
    if logs:
        new = _next_free(path, option)
        return Claim(new, f"{path} holds a hardware log ({logs[0].name}), which is never overwritten; "
                          f"writing to {new} instead")
    return Claim(path)


def claim_file(path: str | Path, *, force: bool = False, option: str = "--out") -> Claim:
    """The file a command may write for `path`: refused if it exists unless force; never over a hardware log."""
    path = Path(path)
    if path.is_dir():
        raise OutputExists(f"{option} {path} is a folder, not a file; choose another {option}")
    if not path.exists():
        return Claim(path)
    if not force:
        raise OutputExists(f"{option} {path} exists; pass --force to overwrite it or choose another {option}")
    if hardware_logs(path):
        new = _next_free(path, option)
        return Claim(new, f"{path} is a hardware log, which is never overwritten; writing to {new} instead")
    return Claim(path)


def refuse_hardware_log(path: str | Path) -> None:
    """OutputExists when writing the log at `path` would replace a hardware log (any caller)."""
    path = Path(path)
    if path.is_file() and is_hardware_log(path):
        raise OutputExists(f"{path} is a hardware log, which is never overwritten; choose another output folder")


def claimed(claim: Claim) -> Path:
    """claim.path, after printing claim.note (if any) as one line on stdout."""
    if claim.note:
        print(f"note: {claim.note}")
    return claim.path
