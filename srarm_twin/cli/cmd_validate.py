"""`srarm-twin validate`: a controller proves itself on the twin before it may touch hardware."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from srarm_twin.validate.interlock import MIN_VARIANTS
from srarm_twin.logs.outputs import add_force_option, claim_folder, claimed
from srarm_twin.core.scenarios import LIMITS_HELP
from srarm_twin.validate.core import MAX_VARIANTS
from srarm_twin.validate import SUITE, ValidationConfig, validate, write_outputs
from srarm_twin.cli import EXIT_FAILED, EXIT_OK, command_parser
from srarm_twin.cli.progress import Progress

DESCRIPTION = f"""\
Validate a controller on the twin before a hardware run.

1. The scenario suite ({', '.join(SUITE)},
   plus any from --scenarios) runs on the nominal twin (--preset/--params, default
   lab-arm), each for its default duration (or --duration).
2. A Monte-Carlo robustness set of --variants twins (default 256) runs --sweep-scenario for
   --sweep-duration s, all variants together (one BatchTwin per chunk, the controller's
   batched step, the same loop as every run), on a local process pool (--workers) or on a
   Dask cluster (--dask). Spread by default: link mass and centre of mass, Coulomb and
   viscous friction, motor resistance and constants, amplifier gain, gear backlash, sensor
   scale, offset and noise, ADC quantisation, and a loop delay of 0-2 ticks; every spread is
   stated in the report and overridable with --spread FILE.
3. Checks, each pass/fail with its worst variant: command within the DAQ range and slew
   limit; angle inside the soft limits and off the hard stops; steady-state error at the end
   of constant segments (<= 0.15 V = 1.5 % FS, after the 40 s adaptation) or RMS error over
   the last 40 % (sine-like references, <= 0.15 V); settling time; no sustained
   oscillation; no divergence; and the converged controller's gain and phase margins on
   MuJoCo's linearisation of the twin, with the loop delay (nominal >= 6 dB / 30 deg, each
   variant >= 3 dB / 20 deg). Thresholds: --thresholds FILE (TOML, fields at top level).

Writes DIR/validation.json (every check, value, threshold, worst variant and its parameters,
sha256 of the controller's full config TOML and of the parameter TOML, spreads, seed,
versions), DIR/validation.md and PNG plots (error envelopes over all variants, the worst
variant's run, the nominal runs, margins). `srarm-twin hw run` refuses to start unless a
passing validation.json matches its controller (name or module:Class), its full config, its
control rate and its parameters (sensor.seed and the documentation fields aside).

Limits: {LIMITS_HELP} (each of --duration and --sweep-duration with --rate), at most
{MAX_VARIANTS} variants.

Exit status: 0 passed, 1 failed, 2 bad input."""


def register(sub: argparse._SubParsersAction) -> None:
    p = command_parser(sub, "validate", DESCRIPTION)
    p.add_argument("--controller", default="afir", metavar="NAME",
                   help="afir | pid | none | module:Class | path/file.py:Class (default: afir)")
    p.add_argument("--config", metavar="FILE", help="controller config TOML (default: the law's defaults)")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--preset", metavar="P", help="parameter preset of the nominal twin (default: lab-arm)")
    src.add_argument("--params", metavar="FILE", help="parameter TOML file instead of a preset")
    p.add_argument("--variants", type=int, default=256, metavar="N",
                   help="size of the Monte-Carlo robustness set (default: 256; 0 skips the sweep)")
    p.add_argument("--seed", type=int, default=0, metavar="S",
                   help="seed of the variant draw and of their sensor noise (default: 0); the controller's "
                        "own seed (AFIR θ(0)) comes from its config")
    p.add_argument("--spread", metavar="FILE",
                   help='TOML overriding spreads: [spread."link.mass"] kind="relative" width=0.2; kind="off" '
                        "drops one; defaults=false starts from none")
    p.add_argument("--scenarios", metavar="FILE",
                   help="TOML of extra scenarios for the nominal suite ([[scenario]] tables with kind = ...)")
    p.add_argument("--suite", default=",".join(SUITE), metavar="LIST",
                   help=f"comma-separated named scenarios of the nominal suite, or 'none' (default: {','.join(SUITE)})")
    p.add_argument("--duration", type=float, metavar="T", help="seconds for every suite scenario (default: each one's)")
    p.add_argument("--sweep-scenario", default="square", metavar="S",
                   help="scenario the variants run (name or TOML file; default: square)")
    p.add_argument("--sweep-duration", type=float, default=60.0, metavar="T",
                   help="seconds the variants run (default: 60)")
    p.add_argument("--thresholds", metavar="FILE", help="TOML overriding thresholds (fields at top level)")
    p.add_argument("--rate", type=float, default=1000.0, metavar="HZ", help="control rate (default: 1000)")
    p.add_argument("--dask", metavar="ADDRESS",
                   help="run on the Dask distributed scheduler at ADDRESS (e.g. tcp://host:8786) instead of locally")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, metavar="N",
                   help=f"local worker processes (default: {os.cpu_count() or 1}, the CPU count; 1 runs in this "
                        "process)")
    p.add_argument("--chunks", type=int, metavar="N",
                   help="split the sweep into N tasks, one BatchTwin each (default: one per worker, at least "
                        "~32 variants each)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="folder for validation.json, report, plots")
    add_force_option(p)
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")


def run(args: argparse.Namespace) -> int:
    suite = () if args.suite.strip().lower() == "none" else tuple(s.strip() for s in args.suite.split(",") if s.strip())
    config = ValidationConfig(
        controller=args.controller, controller_config=args.config, params=args.params or args.preset or "lab-arm",
        suite=suite, user_scenarios=args.scenarios, duration=args.duration, variants=args.variants, seed=args.seed,
        spreads=args.spread, thresholds=args.thresholds, sweep_scenario=args.sweep_scenario,
        sweep_duration=args.sweep_duration, rate=args.rate, workers=args.workers, chunks=args.chunks,
        dask=args.dask)
    out = claimed(claim_folder(args.out, force=args.force))
    with Progress(None, "validate", unit="tasks") as bar:
        result = validate(config, progress=bar.update)   # update(done, total, scope as the note)
    paths = write_outputs(result, out, plots=not args.no_plots)
    verdict = "PASSED" if result.passed else "FAILED"
    print(f"validate {result.controller_name} on {result.params.name}: {verdict} "
          f"({sum(c.passed for c in result.checks)}/{len(result.checks)} checks; "
          f"{len(result.variants)} variants × {config.sweep_duration:g} s; {result.wall_time:.1f} s wall)")
    for scope in dict.fromkeys(c.scope for c in result.checks):   # in order of first appearance
        bad = [c.name for c in result.checks if c.scope == scope and not c.passed]
        print(f"  {scope}: {'ok' if not bad else 'FAIL ' + ', '.join(bad)}")
    for c in result.checks:
        if not c.passed:
            who = "nominal" if c.worst_variant == -1 else f"variant #{c.worst_variant}"
            print(f"  FAIL {c.key}: {c.value:.4g} {c.unit} (needs {c.relation} {c.threshold:.4g}); worst {who}; "
                  f"{c.detail}")
    if not result.checks:
        print("  no checks ran (empty suite and no variants): this shows nothing and unlocks no hardware")
    elif len(result.variants) < MIN_VARIANTS:
        print(f"  {len(result.variants)} variants: `hw run` needs a validation of at least {MIN_VARIANTS}")
    print(f"  wrote {paths.json}, {paths.report}" + (f", {len(paths.plots)} plots" if paths.plots else ""))
    return EXIT_OK if result.passed else EXIT_FAILED
