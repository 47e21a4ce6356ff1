"""`srarm-twin calibrate`: fit twin parameters to recordings through mujoco.sysid."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from srarm_twin.fit.calibrate import CalibrationConfig, calibrate, fittable_names, parse_fit, write_calibration
from srarm_twin.fit.campaign import calibrate_campaign, is_campaign, load_campaign
from srarm_twin.fit.compare import INITIAL, MODES, time_span
from srarm_twin.logs.outputs import add_force_option, claim_file, claim_folder, claimed
from srarm_twin.core.params import load_params
from srarm_twin.fit.recording import add_mapping_arguments, load_recording, mapping_from_args
from srarm_twin.cli.cmd_compare import refuse_per_entry
from srarm_twin.cli.progress import stage_printer
from srarm_twin.cli import command_parser

DESCRIPTION = """\
Fit the named parameters of a start parameter file to one or more recordings: box-constrained
least squares through mujoco.sysid (docs/ARCHITECTURE.md), the twin driven by the commands
held at the recorded instants (the rig's controller in the loop for rerun); a global stage
(Latin-hypercube samples of the box) and local fits from the start and the best samples.

--fit NAME[=lo:hi],...  dotted TwinParams names (srarm-twin calibrate --list shows them all;
  motor.lugre.coulomb etc. for LuGre elements), each with optional bounds. Without bounds a
  positive start value gets [start/10, 10·start]; a start of 0 needs bounds (amplifier.delay
  defaults to 0:0.05). Bounds that exclude the start value are an error.

Writes OUT.toml (the start parameters with the fitted values; [sources] says how each was
found) and OUT.report/ (report.json, report.md: values with 95 % confidence intervals from
the Jacobian at the optimum, which parameters the data cannot tell apart — e.g. amplifier
gain, resistance and inertia scale together without a current measurement — fit % before
and after per recording, residual plots, wall time).

  srarm-twin calibrate ../shared/data/gkeiel_dc_servo/dc_motor_position_control_pid_step/data.csv \\
      --mapping examples/mappings/gkeiel_dc_servo.toml --params models/presets/gkeiel-servo.toml \\
      --fit amplifier.gain=0.3:5,amplifier.gain_negative=0.3:5,joint.frictionloss=0.05:5 \\
      --mode windows --out runs/gkeiel.toml

A campaign (one CAMPAIGN.toml listing recordings, each with its own mapping, mode, controller,
span and weight, some held out; see srarm_twin.fit.campaign) fits one parameter set to all of
them; the report says, per recording and parameter, which recordings pin which parameter:

  srarm-twin calibrate rig.campaign.toml --out runs/rig.toml    # params and fit from the file"""


def register(sub: argparse._SubParsersAction) -> None:
    p = command_parser(sub, "calibrate", DESCRIPTION)
    p.add_argument("recordings", type=Path, nargs="*", metavar="DATA",
                   help="run logs (.mcap), CSV or MATLAB .mat recordings, or one CAMPAIGN.toml")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--params", metavar="START.toml", help="start parameters: a TOML file (or a preset name)")
    src.add_argument("--preset", metavar="P", help="start parameters: a preset")
    p.add_argument("--fit", action="append", metavar="NAME[=lo:hi],...", help="parameters to fit (repeatable)")
    p.add_argument("--list", action="store_true", help="list the names --fit accepts and exit")
    p.add_argument("--mode", choices=MODES, help="windows (default), replay or rerun")
    p.add_argument("--window", type=float, metavar="S", help="windows' length, s (default 1.0)")
    p.add_argument("--controller", metavar="NAME", help="rerun's controller (default: the recording's)")
    p.add_argument("--config", metavar="FILE", help="the controller's config TOML")
    p.add_argument("--rate", type=float, metavar="HZ", help="rerun's control rate (default: the recording's)")
    p.add_argument("--from", dest="t_from", type=float, metavar="T0", help="use each recording from T0 s (own time)")
    p.add_argument("--to", dest="t_to", type=float, metavar="T1", help="use each recording up to T1 s")
    p.add_argument("--global-samples", type=int, metavar="N",
                   help="samples of the box in the global stage (default 12; 0: none)")
    p.add_argument("--starts", type=int, metavar="N", help="local fits at most (default 3)")
    p.add_argument("--max-iters", type=int, metavar="N", help="iterations per local fit (default 25)")
    p.add_argument("--loss", choices=("linear", "soft_l1"),
                   help="least squares (default), or soft_l1 (pseudo-Huber) for data with events the twin can't follow")
    p.add_argument("--initial", choices=INITIAL,
                   help="replay/windows initial states: angle offset estimated (default), 'state', or 'measured'")
    p.add_argument("--seed", type=int, metavar="N", help="seed of the global stage's samples (default 0)")
    p.add_argument("--out", type=Path, metavar="FILE.toml", help="calibrated parameters (report in FILE.report/)")
    add_force_option(p, "FILE.toml and FILE.report/")
    p.add_argument("--no-plots", action="store_true", help="skip the residual plots")
    add_mapping_arguments(p)


#: per-recording options, which a campaign sets per entry instead
_PER_ENTRY = {"mode": "--mode", "window": "--window", "controller": "--controller", "config": "--config",
              "rate": "--rate", "t_from": "--from", "t_to": "--to", "initial": "--initial", "mapping": "--mapping"}
#: CalibrationConfig fields set by the option of the same name when given (else the config's defaults)
_OPTIONS = ("global_samples", "starts", "max_iters", "seed", "loss", "mode", "window", "initial")


def run(args: argparse.Namespace) -> int:
    if args.list:
        print("\n".join(fittable_names()))
        return 0
    if not args.recordings:
        raise ValueError("give one or more recordings (DATA...) or a CAMPAIGN.toml")
    if args.out is None:
        raise ValueError("give --out FILE.toml for the calibrated parameters")
    campaign = load_campaign(args.recordings[0]) if len(args.recordings) == 1 and is_campaign(args.recordings[0]) \
        else None
    if campaign is None:
        if not (args.params or args.preset):
            raise ValueError("give the start parameters: --params START.toml (or --preset P)")
        if not args.fit:
            raise ValueError("give the parameters to fit: --fit NAME[=lo:hi],...")
    else:
        refuse_per_entry(args, args.recordings[0], _PER_ENTRY)
    out = claimed(claim_file(args.out, force=args.force))
    claim_folder(out.with_suffix(".report"), force=args.force, option="report folder")  # beside out, refused alike
    options = {name: getattr(args, name) for name in _OPTIONS if getattr(args, name) is not None}
    say = stage_printer("calibrate")
    start = load_params(args.params or args.preset) if (args.params or args.preset) else None
    if campaign is not None:
        result = calibrate_campaign(campaign, params=start, fit=args.fit, progress=say, **options)
        fit, recs = result.fit, campaign.entries
    else:
        fit = parse_fit(args.fit, start)
        mapping = mapping_from_args(args)
        recs = [time_span(load_recording(path, mapping if path.suffix.lower() != ".mcap" else None), args.t_from,
                          args.t_to) for path in args.recordings]   # calibrate() refuses two of the same name
        config = CalibrationConfig(controller=args.controller, controller_config=args.config, rate=args.rate, **options)
        result = calibrate(recs, start, fit, config, progress=say)
    paths = write_calibration(result, out, plots=not args.no_plots)
    print(f"calibrated {len(fit)} parameter(s) on {len(recs)} recording(s), {result.mode} mode, "
          f"in {result.wall_time:.1f} s wall ({result.evaluations} rollouts)")
    for f in fit:
        v, ci = result.values[f.name], result.intervals[f.name]
        ci_text = "± inf" if not math.isfinite(ci) else f"± {ci:.3g}"
        flag = "" if result.identifiable[f.name] else "   NOT identifiable"
        print(f"  {f.name:28s} {f.start:12.6g} -> {v:12.6g} {ci_text} (95 %){flag}")
    for group in result.not_separable:
        print(f"  not separable from these data: {', '.join(group)}")
    for r in result.recordings:
        print(f"  {r.name}{' (held out)' if r.held_out else ''}: fit {r.fit_before:.2f} % -> {r.fit_after:.2f} %")
    print("  wrote " + ", ".join(map(str, paths[:3])) + (f" and {len(paths) - 3} plots" if len(paths) > 3 else ""))
    return 0
