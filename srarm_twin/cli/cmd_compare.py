"""`srarm-twin compare`: the twin against a real recording (rerun, replay or windows)."""

from __future__ import annotations

import argparse
from pathlib import Path

from srarm_twin.core.jsonout import dumps, write_json
from srarm_twin.fit.compare import (INITIAL, MODES, CompareConfig, compare, recording_params, render_comparison_video,
                                   time_span, write_comparison)
from srarm_twin.fit.campaign import compare_campaign, is_campaign, load_campaign
from srarm_twin.logs.outputs import add_force_option, claim_folder, claimed
from srarm_twin.core.params import load_params
from srarm_twin.fit.recording import add_mapping_arguments, load_recording, mapping_from_args
from srarm_twin.cli import command_parser

DESCRIPTION = """\
Drive the twin the way a recording was made and measure how well it follows.

  rerun    (default) closed loop: the recorded reference drives the rig's controller around
           the twin at the recording's rate (or --rate); angle and command are compared.
           The controller is the one the run's log names (MCAP runs of this project), a
           documented rig law (the gkeiel recordings: examples/rigs/gkeiel.py RUNS), or
           --controller NAME|module:Class with --config FILE.
  replay   open loop: the recorded command, held from each recorded instant to the next
           (never interpolated), drives the twin from the recorded initial state; physics
           at the parameters' own step.
  windows  replays of --window s each, restarted from the measured state (angle, and the
           recorded velocity or a smoothed derivative): robust where free runs drift.

Writes DIR/compare.json (NRMSE fit %, RMSE, max error and lag per signal, the command also
low-passed at --command-cutoff; with --after T the same from T on; rise time, overshoot,
settling time, steady-state error and hold command per reference step, real and twin side
by side; per-window fits), DIR/compare.npz (the arrays compared) and DIR/compare.png
(overlay, residual, commands). A CSV or .mat needs a column mapping (--mapping FILE, see
examples/mappings/, or the column options); a controller that reads recorded inputs gets
them from the mapping (--input NAME=COLUMN).

  srarm-twin compare ../shared/data/gkeiel_dc_servo/dc_motor_position_control_pid/data.csv \\
      --mapping examples/mappings/gkeiel_dc_servo.toml --preset gkeiel-servo --out runs/cmp

A campaign (CAMPAIGN.toml, see srarm_twin.fit.campaign) compares every entry its own way (mode,
controller, span) and writes DIR/NAME/ per entry and DIR/campaign.json (per entry: held out
or fitted, angle and command fit); the twin is --params/--preset, else the campaign's own:

  srarm-twin compare rig.campaign.toml --params runs/rig.toml --out runs/rig-cmp"""


def register(sub: argparse._SubParsersAction) -> None:
    p = command_parser(sub, "compare", DESCRIPTION)
    p.add_argument("recording", type=Path, metavar="REAL",
                   help="a run log (.mcap), a CSV or MATLAB .mat recording (with a mapping), or a CAMPAIGN.toml")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--preset", metavar="P", help="parameter preset of the twin (e.g. gkeiel-servo, dfki-pendulum)")
    src.add_argument("--params", metavar="FILE", help="parameter TOML file (e.g. the output of `srarm-twin calibrate`)")
    p.add_argument("--mode", choices=MODES, help="rerun (closed loop, default), replay or windows")
    p.add_argument("--controller", metavar="NAME", help="rerun's controller: afir | pid | none | module:Class | "
                   "path/file.py:Class (default: the one the recording names)")
    p.add_argument("--config", metavar="FILE", help="the controller's config TOML (fields of its law)")
    p.add_argument("--window", type=float, metavar="S", help="windows' length, s (default 1.0)")
    p.add_argument("--rate", type=float, metavar="HZ", help="rerun's control rate (default: the recording's)")
    p.add_argument("--delay", type=float, metavar="S", help="input delay, s, instead of the params' amplifier.delay")
    p.add_argument("--velocity-window", type=float, metavar="S",
                   help="smoothing span of the velocity (and angle) estimate at window starts, s (default 0.1)")
    p.add_argument("--initial", choices=INITIAL,
                   help="replay/windows start: the measured state with its angle (or, 'state', angle and velocity) "
                        "corrected by the offset that best explains the segment (default 'angle'), or 'measured'")
    p.add_argument("--from", dest="t_from", type=float, metavar="T0", help="compare from T0 s of the recording's time")
    p.add_argument("--to", dest="t_to", type=float, metavar="T1", help="compare up to T1 s")
    p.add_argument("--after", type=float, metavar="T", help="also report every figure from T s of the recording's "
                   "time on (e.g. after a step), the twin still run from the start")
    p.add_argument("--restart", type=float, metavar="S",
                   help="rerun: also closed-loop windows of S s restarted from the measured (smoothed) state and "
                        "from the state fitted to each window, the controller warmed up on the recorded history")
    p.add_argument("--command-cutoff", type=float, metavar="HZ",
                   help="low-pass of the command_lowpass fit, Hz (default 10)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="folder for compare.json and compare.png")
    add_force_option(p)
    p.add_argument("--video", action="store_true", help="also render the ghost-arm video (needs srarm_twin.render.run)")
    p.add_argument("--no-plots", action="store_true", help="skip compare.png")
    add_mapping_arguments(p)


#: CompareConfig fields set by the option of the same name when given (else the config's defaults)
_CONFIG = ("mode", "controller", "window", "rate", "delay", "velocity_window", "initial", "after", "command_cutoff",
           "restart")


def run(args: argparse.Namespace) -> int:
    if is_campaign(args.recording):
        return _run_campaign(args)
    out = claimed(claim_folder(args.out, force=args.force))
    rec = time_span(load_recording(args.recording, mapping_from_args(args)), args.t_from, args.t_to)
    params = load_params(args.params or args.preset) if (args.params or args.preset) else recording_params(rec)
    if params is None:
        raise ValueError(f"{args.recording}: give the twin's parameters (--preset P or --params FILE); "
                         "only a run log of this project carries its own")
    config = CompareConfig(controller_config=args.config, **{name: getattr(args, name) for name in _CONFIG
                                                             if getattr(args, name) is not None})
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
    if result.after is not None:
        fits = ", ".join(f"{k} {m.fit:.2f} %" for k, m in result.after.metrics.items())
        print(f"  after {config.after:g} s: fit {fits}")
    if result.restarted is not None:
        r = result.restarted
        print(f"  {len(r.measured_start.windows)} closed-loop windows of {r.window:g} s: median angle fit "
              f"{r.measured_start.fit_median:.2f} % from the measured start, "
              f"{r.fitted_start.fit_median:.2f} % from the fitted start")
    if result.windows:
        print(f"  {len(result.windows)} windows of {config.window:g} s, median fit {result.window_fit_median:.2f} %")
    if result.steps:
        print(f"  {len(result.steps)} reference steps (rise, overshoot, settling, steady-state error in compare.json)")
    print("  wrote " + ", ".join(str(p) for p in paths))
    if args.debug:
        print(dumps({k: m.to_dict() for k, m in result.metrics.items()}))
    return 0


#: per-recording options (dest -> flag), which a campaign sets per entry instead
_PER_ENTRY = {"controller": "--controller", "config": "--config", "rate": "--rate", "t_from": "--from",
              "t_to": "--to", "delay": "--delay", "after": "--after", "restart": "--restart", "mode": "--mode",
              "window": "--window", "velocity_window": "--velocity-window", "initial": "--initial"}


def refuse_per_entry(args: argparse.Namespace, campaign: Path, per_entry: dict[str, str]) -> None:
    """ValueError when options a campaign sets per entry (per_entry: dest -> flag; the column mapping)
    were given on the command line."""
    given = [flag for dest, flag in per_entry.items() if getattr(args, dest, None) is not None]
    if given or mapping_from_args(args) is not None:
        raise ValueError(f"{campaign} is a campaign: set {', '.join(given) or 'the column mapping'} per "
                         "[[recording]] entry there, not on the command line")


def _run_campaign(args: argparse.Namespace) -> int:
    campaign = load_campaign(args.recording)
    refuse_per_entry(args, args.recording, _PER_ENTRY)
    if args.command_cutoff is not None:
        raise ValueError(f"{args.recording} is a campaign: --command-cutoff applies to one recording's compare only")
    out = claimed(claim_folder(args.out, force=args.force))
    override = load_params(args.params or args.preset) if (args.params or args.preset) else None
    rows, paths = [], []
    print(f"{campaign.path}: {len(campaign.entries)} recordings ({len(campaign.held_out)} held out)")
    for entry, result in compare_campaign(campaign, override):
        paths += write_comparison(result, out / entry.name, plots=not args.no_plots)
        fits = {k: m.fit for k, m in result.metrics.items()}
        rows.append({"name": entry.name, "held_out": entry.held_out, "mode": result.mode, "weight": entry.setup.weight,
                     "span": entry.span, "fit": fits})
        figures = "   ".join(f"{k} fit {v:6.2f} %" for k, v in fits.items())
        print(f"  {entry.name:24s} {'held out' if entry.held_out else 'fitted  '} {result.mode:8s} {figures}")
    write_json(out / "campaign.json", {"campaign": str(campaign.path), "recordings": rows})
    print(f"  wrote {out / 'campaign.json'} and {len(paths)} files under {out}/")
    return 0
