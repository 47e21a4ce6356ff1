"""The `srarm-twin` command line: thin wrappers over library functions that tests also call.

A command is `cmd_<name>.py` with ``register(subparsers)`` (through `command_parser`) and
``run(args) -> exit status``, and one line in `COMMANDS`; only the command being run is imported."""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import sys
import traceback
import warnings

from srarm_twin import __version__
from srarm_twin.core.stopsignals import RunInterrupted, stop_signals_raise

#: Exit statuses, the same for every command (documented in --help and the README).
EXIT_OK = 0          # done (a run: every tick ran)
EXIT_FAILED = 1      # a check came out negative: validation FAILED, `rerun --check` differs
EXIT_BAD_INPUT = 2   # bad input, refused before anything moved (one line on stderr)
EXIT_STOPPED = 3     # a run was stopped by a fault (the controller's SystemExit too)
EXIT_SIGNAL = 128    # + N: stopped by signal N

EXIT_CODES = """\
Exit status: 0 done; 1 a check failed (validate, rerun --check); 2 bad input, refused
before anything moved; 3 a run was stopped by a fault (safety stop, e-stop, controller
exception, device or link failure); 128+N stopped by signal N (129 SIGHUP, 130 SIGINT,
143 SIGTERM). A run stopped either way has commanded 0 V first and says whether the device
confirmed it; its log and summary.json say why it stopped."""

EPILOG = """\
Typical day: `srarm-twin presets`, `srarm-twin run --scenario square --out runs/sq`,
look at runs/sq/*.png and open runs/sq/run.mcap in Foxglove. `srarm-twin COMMAND --help`
explains each command.

""" + EXIT_CODES


#: name -> one-line help; the command lives in cmd_<name>.py (tests check the two agree)
COMMANDS: dict[str, str] = {
    "demo": "the thesis square wave on the twin, with plots and log (make demo)",
    "run": "run one experiment on the twin",
    "thesis": "reproduce the thesis's figures and write a report",
    "presets": "list the shipped parameter presets",
    "scenarios": "list the reference scenarios",
    "info": "show what a run's log or a CSV recording holds",
    "export": "export a run's topics as CSV files",
    "rerun": "rerun a logged experiment from its log",
    "render": "render a run's log to an MP4 video (offscreen, EGL)",
    "compare": "compare the twin with a real recording",
    "calibrate": "fit twin parameters to recordings",
    "validate": "validate a controller on the twin (suite + Monte-Carlo sweep)",
    "hw": "run on hardware; measure the real-time clock",
    "emulate": "the twin behind a pty, speaking the serial bridge protocol",
    "bench": "benchmark the twin against bare MuJoCo",
}


def command_parser(sub: argparse._SubParsersAction, name: str, description: str) -> argparse.ArgumentParser:
    """The parser of command `name`: its one-line help from COMMANDS, `description` as written, and
    cmd_<name>.run as its func(args) -> exit status (a sub-command may set its own)."""
    p = sub.add_parser(name, help=COMMANDS[name], description=description,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.set_defaults(func=importlib.import_module(f"{__name__}.cmd_{name}").run)
    return p


def build_parser(argv: list[str]) -> argparse.ArgumentParser:
    """The parser; the full sub-parser only of the command in argv (the first word that is one)."""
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
    chosen = next((a for a in argv if a in COMMANDS), None)
    for name, help_text in COMMANDS.items():
        if name == chosen:
            importlib.import_module(f"{__name__}.cmd_{name}").register(sub)
        else:
            sub.add_parser(name, help=help_text)
    return parser


#: a user's own choice of BLAS threads, which the CLI then leaves alone
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def blas_threads():
    """One BLAS thread for the command (the matrices are tiny), unless the user set one of
    BLAS_THREAD_VARIABLES."""
    if any(name in os.environ for name in BLAS_THREAD_VARIABLES):
        return contextlib.nullcontext()
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1, user_api="blas")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    with warnings.catch_warnings(), blas_threads():
        warnings.filterwarnings("always", category=UserWarning, module=r"srarm_twin\.")  # a lost chunk: a line each
        warnings.showwarning = lambda message, *_: print(f"srarm-twin {args.command}: warning: {message}",
                                                         file=sys.stderr)
        try:
            with stop_signals_raise():  # a signal outside a run's loop unwinds: DAQs close at 0 V
                return int(args.func(args) or 0)
        except RunInterrupted as stop:
            status = EXIT_SIGNAL + stop.signum
            print(f"srarm-twin {args.command}: stopped by {stop} (exit {status})", file=sys.stderr)
            return status
        except BrokenPipeError:  # the output was piped into a command that stopped reading (head)
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            return 0
        except (ValueError, OSError, RuntimeError, LookupError, ImportError, TypeError) as exc:
            if args.debug:
                traceback.print_exc()
            message = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            print(f"srarm-twin {args.command}: error: {message}", file=sys.stderr)
            return EXIT_BAD_INPUT
        except KeyboardInterrupt:
            print(f"srarm-twin {args.command}: interrupted", file=sys.stderr)
            return EXIT_SIGNAL + 2
