"""`srarm-twin compare`: the twin against a real recording (rerun, replay or windows)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ..compare import INITIAL, MODES, CompareConfig, time_span, compare, recording_params, render_comparison_video, write_comparison
from ..outputs import add_force_option, claim_folder, claimed
from ..params import load_params
from ..recording import add_mapping_arguments, load_recording, mapping_from_args

DESCRIPTION = """\
Drive the twin the way a recording was made and measure how well it follows.

  rerun    (default) closed loop: the recorded reference drives the rig's controller around
           the twin at the recording's rate (or --rate); angle and command are compared.
           The controller is the one the run's log names (MCAP runs of this project), a
           documented rig law (the gkeiel recordings: srarm_twin.rigs.gkeiel.RUNS), or
           --controller NAME|module:Class with --config FILE.
  replay   open loop: the recorded command, held from each recorded instant to the next
           (never interpolated), drives the twin from the recorded initial state; physics
           at the parameters' own step.
  windows  replays of --window s each, restarted from the measured state (angle, and the
           recorded velocity or a smoothed derivative): robust where free runs drift.

Writes DIR/compare.json (NRMSE fit %, RMSE, max error and lag per signal; rise time,
overshoot, settling time and steady-state error per reference step, real and twin side
by side; per-window fits) and DIR/compare.png (overlay, residual, commands). A CSV or .mat
needs a column mapping (--mapping FILE, see examples/mappings/, or the column options); a
controller that reads recorded inputs gets them from the mapping (--input NAME=COLUMN).

  srarm-twin compare ../shared/data/gkeiel_dc_servo/dc_motor_position_control_pid/data.csv \\
      --mapping examples/mappings/gkeiel_dc_servo.toml --preset gkeiel-servo --out runs/cmp"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("compare", help="compare the twin with a real recording", description=DESCRIPTION,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("recording", type=Path, metavar="REAL", help="a run log (.mcap), or a CSV or MATLAB .mat recording (with a mapping)")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--preset", metavar="P", help="parameter preset of the twin (e.g. gkeiel-servo, dfki-pendulum)")
    src.add_argument("--params", metavar="FILE", help="parameter TOML file (e.g. the output of `srarm-twin calibrate`)")
    p.add_argument("--mode", choices=MODES, default="rerun", help="rerun (closed loop, default), replay or windows")
    p.add_argument("--controller", metavar="NAME", help="rerun's controller: afir | pid | none | module:Class | "
                   "path/file.py:Class (default: the one the recording names)")
    p.add_argument("--config", metavar="FILE", help="the controller's config TOML (fields of its law)")
    p.add_argument("--window", type=float, default=1.0, metavar="S", help="windows' length, s (default 1.0)")
    p.add_argument("--rate", type=float, metavar="HZ", help="rerun's control rate (default: the recording's)")
    p.add_argument("--delay", type=float, metavar="S", help="input delay, s, instead of the parameters' amplifier.delay")
    p.add_argument("--velocity-window", type=float, default=0.1, metavar="S",
                   help="smoothing span of the velocity (and angle) estimate at window starts, s (default 0.1)")
    p.add_argument("--initial", choices=INITIAL, default="angle",
                   help="replay/windows start: the measured state with its angle (or, 'state', angle and velocity) "
                        "corrected by the offset that best explains the segment (default 'angle'), or 'measured'")
    p.add_argument("--from", dest="t_from", type=float, metavar="T0", help="compare from T0 s of the recording's time")
    p.add_argument("--to", dest="t_to", type=float, metavar="T1", help="compare up to T1 s")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="folder for compare.json and compare.png")
    add_force_option(p)
    p.add_argument("--video", action="store_true", help="also render the ghost-arm video (needs srarm_twin.render)")
    p.add_argument("--no-plots", action="store_true", help="skip compare.png")
    add_mapping_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    out = claimed(claim_folder(args.out, force=args.force))
    rec = time_span(load_recording(args.recording, mapping_from_args(args)), args.t_from, args.t_to)
    if args.params or args.preset:
        params = load_params(args.params or args.preset)
    else:
        params = recording_params(rec)
        if params is None:
            raise ValueError(f"{args.recording}: give the twin's parameters (--preset P or --params FILE); "
                             "only a run log of this project carries its own")
    config = CompareConfig(mode=args.mode, controller=args.controller, controller_config=args.config,
                           window=args.window, rate=args.rate, delay=args.delay, velocity_window=args.velocity_window,
                           initial=args.initial)
    result = compare(rec, params, config)
    paths = write_comparison(result, out, plots=not args.no_plots)
    if args.video:
        try:
            paths.append(render_comparison_video(result, out))
        except ValueError as exc:
            print(f"  video: {exc}")
    print(f"{result.name}: {result.mode} on {params.name}, {result.time.size} samples over "
          f"{result.time[-1] - result.time[0]:.2f} s")
    for name, m in result.metrics.items():
        lag = "n/a" if m.lag != m.lag else f"{1e3 * m.lag:+.1f} ms"
        print(f"  {name:8s} fit {m.fit:6.2f} %   RMSE {m.rmse:.4g}   max error {m.max_error:.4g}   lag {lag}")
    if result.windows:
        print(f"  {len(result.windows)} windows of {args.window:g} s, median fit {result.info['window_fit_median']:.2f} %")
    if result.steps:
        print(f"  {len(result.steps)} reference steps (rise, overshoot, settling, steady-state error in compare.json)")
    print("  wrote " + ", ".join(str(p) for p in paths))
    summary = {k: m.to_dict() for k, m in result.metrics.items()}
    if getattr(args, "debug", False):
        print(json.dumps(summary, indent=2))
    return 0
