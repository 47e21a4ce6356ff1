"""`srarm-twin emulate`: the twin behind a pseudo-terminal, speaking the bridge protocol."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hardware.faults import FaultSpec
from hardware.protocol import WATCHDOG_MS_MAX

from srarm_twin.core.jsonout import dumps
from srarm_twin.plant.emulator import Emulator
from srarm_twin.live import LiveView, add_live_options, live_from_args, live_summary_line
from srarm_twin.core.params import load_params
from srarm_twin.core.stopsignals import signal_name, stop_signals_caught
from srarm_twin.cli import EXIT_SIGNAL, command_parser

DESCRIPTION = """\
Emulate the microcontroller bridge with the twin as its arm: open a pseudo-terminal, print
its path, and answer on it exactly as the firmware in hardware/firmware/ does (COBS +
CRC-16 frames, the device's own 1 kHz clock, its watchdog), paced in real time. Connect a
hardware run to it:

  srarm-twin emulate --preset lab-arm &            # prints e.g. /dev/pts/7
  srarm-twin hw run --daq serial:///dev/pts/7 --preset lab-arm --scenario square --duration 10 --out runs/emu ...

--faults injects faults, comma-separated. Times are seconds from the host's Start (the run's
tick 0), however long the host took to connect; before it no timed fault fires:
  drop=P, flip=P, truncate=P     per device->host frame: drop it, flip one bit, cut it short
  rx_drop=P, rx_flip=P           the same on what the host sends
  burst=T:N                      drop the N frames sent from T s on
  stall=T:D                      the device hangs for D s from T (sends and hears nothing)
  disconnect=T[:V]               the sensor reads V volts (default the positive rail) from T on
  unplug=T                       close the device's end at T (the host sees the port vanish)
Runs until --duration, an unplug, or a signal that would end the process (SIGINT, SIGTERM,
SIGHUP, ...); then puts its output at 0 V and prints its counts as one JSON line. Exit
status 0, or 128+N when signal N stopped it (143 for SIGTERM); 2 for bad input."""


def register(sub: argparse._SubParsersAction) -> None:
    p = command_parser(sub, "emulate", DESCRIPTION)
    src = p.add_mutually_exclusive_group()
    src.add_argument("--preset", default="lab-arm", metavar="P", help="parameter preset (default: lab-arm)")
    src.add_argument("--params", metavar="FILE", help="parameter TOML file instead of a preset")
    src.add_argument("--mystery", type=int, nargs="?", const=0, metavar="SEED",
                     help="the mystery bench of twin://mystery?seed=SEED (default 0) instead of a preset")
    p.add_argument("--faults", default="", metavar="SPEC", help="faults to inject (see above; default none)")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="seed of the fault injector (default 0)")
    p.add_argument("--rate", type=float, default=1000.0, metavar="HZ", help="the device's clock (default 1000)")
    p.add_argument("--duration", type=float, metavar="T", help="stop after T s of device time (default: never)")
    p.add_argument("--watchdog-ms", type=int, default=50, metavar="MS",
                   help=f"device watchdog until the host's Hello sets its own (default 50; at most "
                        f"{WATCHDOG_MS_MAX}, hardware.daq.MAX_SILENCE_S)")
    p.add_argument("--link", metavar="PATH", help="also make a symlink PATH to the pty (e.g. /tmp/srarm-tty)")
    p.add_argument("--stats", type=Path, metavar="FILE", help="also write the final counts as JSON to FILE")
    p.add_argument("--fifo", type=int, metavar="PRIO",
                   help="serve under SCHED_FIFO at this priority where permitted (reported, never fatal)")
    add_live_options(p, stop=False)


def run(args: argparse.Namespace) -> int:
    faults = FaultSpec.parse(args.faults)
    if args.mystery is not None:
        from srarm_twin.experiments.mystery import mystery_params

        params = mystery_params(args.mystery)
    else:
        params = load_params(args.params or args.preset)
    emu = Emulator(params, rate=args.rate, faults=faults, seed=args.seed, watchdog_ms=args.watchdog_ms,
                   link=args.link, fifo=args.fifo)
    live = live_from_args(args)
    view = emu.live = (LiveView(live, period=emu.period, params=params, reference=False, truth=emu.twin.truth())
                       if live is not None else None)

    stopped_by: list[int] = []

    def stop(signum: int, _frame: object) -> None:
        stopped_by.append(signum)
        emu._stop.set()

    try:
        with stop_signals_caught(stop):
            print(emu.path, flush=True)
            print(f"srarm-twin emulate: {params.name} at {args.rate:g} Hz on {emu.path}"
                  + (f" (link {args.link})" if args.link else "") + f", faults: {faults.describe()} "
                  f"(times from the host's Start); connect with --daq serial://{emu.path}", file=sys.stderr, flush=True)
            emu.serve(args.duration)
    finally:
        report = emu.report()
        emu.close()
        if view is not None:
            view.close()
            report["live"] = view.report()
            print(live_summary_line(report["live"]), file=sys.stderr, flush=True)
    line = dumps(report, indent=None)
    print(line, flush=True)
    if args.stats:
        args.stats.write_text(line + "\n")
    if stopped_by:
        print(f"srarm-twin emulate: stopped by {signal_name(stopped_by[0])}; output at 0 V "
              f"(exit {EXIT_SIGNAL + stopped_by[0]})", file=sys.stderr)
        return EXIT_SIGNAL + stopped_by[0]
    return 0
