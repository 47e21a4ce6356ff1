"""Draw what a live viewer receives: foxglove/live-view.png (the README's picture of the stream).

  .venv/bin/python foxglove/live_snapshot.py [--out foxglove/live-view.png] [--duration 20]

Runs `srarm-twin run --live 0` (the thesis square wave, AFIR, at wall-clock pace), connects
benchmarks.live_client to it as Foxglove would, and draws from the messages alone: the arm at
the last FrameTransforms (measured, and the twin's true angle translucent) as the 3D panel's
side view, and the reference, measurement, error and weights as the layout's plots. No
Foxglove app is needed (none can run offline here); the picture shows the stream, not the app.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.live_client import LiveClient  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def collect(duration: float) -> tuple[dict[str, list[tuple[float, dict]]], str]:
    """topic -> [(t s, message)] as received from a live run, and the server's URL."""
    with tempfile.TemporaryDirectory() as tmp:
        proc = subprocess.Popen([sys.executable, "-m", "srarm_twin", "run", "--scenario", "square", "--preset",
                                 "thesis-square", "--duration", str(duration), "--seed", "3", "--no-plots",
                                 "--out", tmp, "--live", "0"], cwd=ROOT, stderr=subprocess.PIPE, text=True)
        url = ""
        for line in proc.stderr:
            if line.startswith("live view: ws://"):
                url = line.split()[2]
                break
        if not url:
            raise SystemExit(f"the run printed no live view address (exit {proc.wait()})")
        client = LiveClient(url)
        proc.stderr.read()
        proc.wait()
        client.join()
    by_topic: dict[str, list[tuple[float, dict]]] = {}
    for topic, stamp, payload in client.messages:
        by_topic.setdefault(topic, []).append((stamp / 1e9, json.loads(payload)))
    return by_topic, url


def angle(transform: dict) -> float:
    return 2.0 * math.atan2(transform["rotation"]["y"], transform["rotation"]["w"])


def draw(by_topic: dict[str, list[tuple[float, dict]]], url: str, out: Path) -> None:
    fig = plt.figure(figsize=(11, 5.2), dpi=80)
    grid = fig.add_gridspec(3, 2, width_ratios=(1, 1.6))
    arm = fig.add_subplot(grid[:, 0])
    scene = by_topic["/srarm/scene"][-1][1]
    link = next(e for e in scene["entities"] if e["id"] == "link")
    length = link["cubes"][0]["size"]["z"]
    for topic, style in (("/srarm/transform_true", dict(color="tab:blue", alpha=0.35, lw=8)),
                         ("/srarm/transform", dict(color="tab:orange", lw=8))):
        t, tf = by_topic[topic][-1]
        q, hinge = angle(tf), tf["translation"]
        # the link hangs along -z of its frame, turned by q about +y: the tip at x = -L sin q, z = -L cos q
        arm.plot([hinge["x"], hinge["x"] - length * math.sin(q)], [hinge["z"], hinge["z"] - length * math.cos(q)],
                 solid_capstyle="round", label=f"{topic} ({math.degrees(q):+.1f}°)", **style)
    arm.plot([0, 0], [0, hinge["z"]], color="0.3", lw=6)
    arm.set(xlim=(-0.4, 0.4), ylim=(0, 0.9), aspect="equal", xlabel="x, m", ylabel="z, m",
            title=f"3D panel, side view at t = {t:.2f} s")
    arm.legend(loc="upper center", fontsize=8)
    plots = [("volts, V", [("/srarm/reference", "volts"), ("/srarm/measurement", "volts")]),
             ("error, V", [("/srarm/controller", "error")]),
             ("weights", [("/srarm/controller", "weights")])]
    for row, (ylabel, series) in enumerate(plots):
        ax = fig.add_subplot(grid[row, 1])
        for topic, field in series:
            t = np.array([m[0] for m in by_topic[topic]])
            y = np.array([m[1][field] for m in by_topic[topic]])
            ax.plot(t, y, lw=1, label=f"{topic}.{field}" if y.ndim == 1 else None)
        ax.set_ylabel(ylabel)
        if row < 2:
            ax.legend(loc="lower right", fontsize=7)
            ax.tick_params(labelbottom=False)
    ax.set_xlabel("run time, s")
    count = sum(len(v) for v in by_topic.values())
    fig.suptitle(f"What a viewer on {url} received: {count} messages on {len(by_topic)} channels, "
                 f"{len(by_topic['/srarm/measurement'])} frames at 50 Hz", fontsize=10)
    fig.tight_layout()
    fig.savefig(out)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=ROOT / "foxglove" / "live-view.png")
    p.add_argument("--duration", type=float, default=20.0, help="seconds of the run (default 20)")
    args = p.parse_args()
    by_topic, url = collect(args.duration)
    draw(by_topic, url, args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
