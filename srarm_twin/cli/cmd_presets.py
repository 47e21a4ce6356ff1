"""`srarm-twin presets`: the shipped parameter presets, one line each."""

from __future__ import annotations

import argparse

from srarm_twin.core.params import load_params, preset_names
from srarm_twin.cli import command_parser


def register(sub: argparse._SubParsersAction) -> None:
    p = command_parser(sub, "presets", """\
List the shipped parameter presets (models/presets/*.toml), one line each; --show NAME
prints one in full as TOML, a start for your own file.""")
    p.add_argument("--show", metavar="NAME", help="print the preset NAME as TOML")


def run(args: argparse.Namespace) -> int:
    if args.show:
        print(load_params(args.show).to_toml(), end="")
        return 0
    names = preset_names()
    width = max(map(len, names))
    for name in names:
        print(f"{name:<{width}}  {load_params(name).description}")
    return 0
