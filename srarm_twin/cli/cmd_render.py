"""`srarm-twin render`: a video (or key frames) of a run, replayed in the MuJoCo scene."""

from __future__ import annotations

import argparse
from pathlib import Path

from srarm_twin.logs.outputs import add_force_option, claim_file, claim_folder, claimed
from srarm_twin.cli.progress import Progress
from srarm_twin.cli import command_parser

DESCRIPTION = """\
Replay a run log in the MuJoCo scene (models/scene.xml, built from the run's own parameters)
and encode it as an H.264 MP4 (yuv420p, plays in a browser). The link is drawn at the logged
angle (the twin's true angle, or the measured volts through the sensor scale for a hardware
run), a translucent blue ghost at the reference; --compare adds a green ghost for another
trajectory (the real rig against the twin), time-aligned by interpolation at each frame's
time. A heads-up box shows time, reference, angle, error and command; --strip-chart adds a
chart of reference and angle under the 3D view (within the requested size).

Rendering is offscreen through MUJOCO_GL (egl when unset: Mesa on a CPU, the driver on a GPU;
osmesa and glfw also work). On a software renderer (Mesa llvmpipe) videos leave out shadows
and multisampling to keep at least real time (--shadows brings the shadows back); key frames
(--keyframes) have both. Without a working backend the command stops with one line saying
what to install; no video is written then, nor on any other failure (the file is written
under a temporary name and renamed when complete).

A CSV for --compare needs a time column (time/t/timestamp, s) and an angle column
(angle/q/theta/position, rad), or a --mapping TOML file:
  time = "time"          # column name or 0-based index (or leave out and give rate = HZ)
  time_scale = 1.0       # s per unit of the time column
  angle = "position"     # column name or 0-based index
  angle_scale = 1.0      # rad per unit (0.0174533 for degrees; negative flips the sign)
  angle_offset = 0.0     # rad added after scaling
  label = "real rig"     # legend text
A column mapping of the recording import (examples/mappings/*.toml, with a command column)
works as well."""


def register(sub: argparse._SubParsersAction) -> None:
    p = command_parser(sub, "render", DESCRIPTION)
    p.add_argument("run", type=Path, nargs="?", metavar="RUN.mcap", help="the run log to replay")
    p.add_argument("-o", "--output", type=Path, metavar="VIDEO.mp4",
                   help="the video to write (default: the log's path with .mp4)")
    p.add_argument("--fps", type=float, default=30.0, metavar="N", help="video frames per second (default: 30)")
    p.add_argument("--width", type=int, default=640, metavar="PX", help="frame width, even (default: 640)")
    p.add_argument("--height", type=int, default=480, metavar="PX", help="frame height, even (default: 480)")
    p.add_argument("--camera", default="front", metavar="NAME",
                   help="scene camera: front (looks along the hinge axis), oblique, close (default: front)")
    p.add_argument("--start", type=float, metavar="T", help="first run time to show, s (default: the log's start)")
    p.add_argument("--end", type=float, metavar="T", help="last run time to show, s (default: the log's end)")
    p.add_argument("--speed", type=float, default=1.0, metavar="X",
                   help="run seconds per video second: 2 plays twice as fast, 0.25 in slow motion (default: 1)")
    p.add_argument("--compare", metavar="OTHER", help="a second ghost: another run (.mcap) or a recording (.csv)")
    p.add_argument("--mapping", type=Path, metavar="FILE", help="TOML column mapping for a --compare CSV (see above)")
    p.add_argument("--strip-chart", action="store_true", help="a chart of reference and angle under the 3D view")
    p.add_argument("--no-hud", action="store_true", help="leave out the heads-up text box")
    p.add_argument("--no-ghost", action="store_true", help="leave out the reference ghost")
    p.add_argument("--shadows", action="store_true",
                   help="draw the key light's shadows even on a CPU renderer (about half the frame rate "
                        "there; on a GPU they are always on)")
    p.add_argument("--into-mcap", action="store_true",
                   help="also write the frames into RUN.mcap as foxglove.CompressedImage (JPEG) on "
                        "/srarm/camera, for Foxglove's Image panel (the log is rewritten atomically)")
    p.add_argument("--keyframes", type=Path, metavar="DIR",
                   help="write PNG frames to DIR instead of a video (at --at times; default 6 where the arm "
                        "is farthest from rest)")
    p.add_argument("--at", metavar="T,T,...", help="run times of the --keyframes PNGs, s, comma-separated")
    add_force_option(p, "the video (or the --keyframes folder)")
    p.add_argument("--benchmark", action="store_true",
                   help="print the speed of rendering a 10 s twin run's log at --width × --height on this "
                        "machine, against a bare mujoco.Renderer of the same scene (no RUN needed; about a minute)")


def _times(text: str | None) -> list[float] | None:
    if text is None:
        return None
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"--at takes run times in s separated by commas (e.g. 1,5.5,10), got {text!r}") from None


def run(args: argparse.Namespace) -> int:
    from benchmarks.render import measure_render
    from srarm_twin.render.run import render_keyframes, render_run

    if args.benchmark:
        b = measure_render(width=args.width, height=args.height, camera=args.camera)
        print(f"render of a {b.run_seconds:g} s twin run's log at {b.width}×{b.height} ({b.camera} camera, "
              f"{b.renderer or 'unknown GL renderer'}), end to end: {b.fps:.1f} fps; a bare mujoco.Renderer "
              f"of the same scene {b.bare_fps:.1f} fps; ratio {b.ratio:.2f} (median of {len(b.ratios)} "
              f"interleaved repeats, {b.frames} frames each)")
        return 0
    if args.run is None:
        raise ValueError("give the run log to render (RUN.mcap), or --benchmark")
    if args.mapping is not None and args.compare is None:
        raise ValueError("--mapping reads the --compare CSV; give --compare too")
    if args.at is not None and args.keyframes is None:
        raise ValueError("--at sets the --keyframes times; give --keyframes DIR too")
    scene = dict(width=args.width, height=args.height, camera=args.camera, compare=args.compare, mapping=args.mapping,
                 strip_chart=args.strip_chart, hud=not args.no_hud)   # what key frames and videos share
    if args.keyframes is not None:
        keyframes = claimed(claim_folder(args.keyframes, force=args.force, option="--keyframes"))
        paths = render_keyframes(args.run, keyframes, _times(args.at), **scene)
        print(f"wrote {len(paths)} PNG frame(s) to {keyframes}")
        return 0
    output = claimed(claim_file(args.output or args.run.with_suffix(".mp4"), force=args.force, option="--output"))
    with Progress(None, f"render {output.name}", unit="frames") as frames:
        out = render_run(args.run, output, fps=args.fps, start=args.start, end=args.end, speed=args.speed,
                         reference_ghost=not args.no_ghost, shadows=True if args.shadows else None,
                         into_mcap=args.into_mcap, progress=frames.update, **scene)
    print(f"wrote {out}" + (f" and the frames into {args.run} (/srarm/camera)" if args.into_mcap else ""))
    return 0
