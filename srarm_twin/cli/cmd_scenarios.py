"""`srarm-twin scenarios`: the named reference scenarios with their defaults."""

from __future__ import annotations

import argparse

from srarm_twin.core.scenarios import SCENARIOS
from srarm_twin.cli import command_parser


def register(sub: argparse._SubParsersAction) -> None:
    p = command_parser(sub, "scenarios", """\
List the named scenarios: the reference (volts at the potentiometer scale, ±10 V = ±π
rad), and the preset, duration and controller each runs with by default. A TOML file with
`kind = ...` and the signal's fields defines your own (pass its path to --scenario).""")


def run(args: argparse.Namespace) -> int:
    width = max(map(len, SCENARIOS))
    for s in SCENARIOS.values():
        thesis = f"  [thesis {s.thesis}]" if s.thesis else ""
        print(f"{s.name:<{width}}  {s.description}; default {s.preset}, {s.duration:g} s, "
              f"controller {s.controller}{thesis}")
    return 0
