"""The `srarm-twin` command line: thin wrappers over library functions that tests also call.

Each subcommand lives in a module `cmd_<name>.py` of this package defining
``register(subparsers)``, which adds its parser and sets ``func`` to a function taking
the parsed arguments and returning an exit status. Modules are discovered, so a new
command is one new file.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
import traceback

from .. import __version__

EPILOG = """\
Typical day: `srarm-twin presets`, `srarm-twin run --scenario square --out runs/sq`,
look at runs/sq/*.png and open runs/sq/run.mcap in Foxglove. `srarm-twin COMMAND --help`
explains each command."""


class CLIError(Exception):
    """A user error the CLI reports as one line (exit status 2)."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="srarm-twin",
        description="MuJoCo digital twin of the SR-ARM single-link robot arm and its adaptive "
                    "FIR / leaky-NLMS controller.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"srarm-twin {__version__}")
    parser.add_argument("--debug", action="store_true", help="show full tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("cmd_"):
            importlib.import_module(f"{__name__}.{info.name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (CLIError, ValueError, OSError, RuntimeError, LookupError, ImportError, TypeError) as exc:
        if args.debug:
            traceback.print_exc()
        message = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        print(f"srarm-twin {args.command}: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"srarm-twin {args.command}: interrupted", file=sys.stderr)
        return 130
