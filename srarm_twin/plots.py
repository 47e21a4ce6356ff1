"""The thesis's figures of a run, as PNG files: tracking, error, control input, weights.

  paths = plot_run(run, out_dir, title="square on thesis-square")

Each figure is also drawn into one stacked `overview.png`. Volts on every axis (the
thesis's convention; 10 V = π rad), time in seconds.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .reader import Run  # noqa: E402


def _series(run: Run) -> dict[str, np.ndarray]:
    n = len(run["/srarm/measurement"]["volts"])
    t = run.time("/srarm/measurement")
    out = {
        "t": t,
        "r": run["/srarm/reference"]["volts"][:n],
        "y": run["/srarm/measurement"]["volts"],
        "u": run["/srarm/command"]["volts"][:n],
    }
    ctl = run.topics.get("/srarm/controller", {})
    if "weights" in ctl and ctl["weights"].ndim == 2:
        out["w"] = ctl["weights"][:n]
    return out


def _tracking(ax, s):
    ax.plot(s["t"], s["r"], color="0.35", lw=1.2, ls="--", label="reference r")
    ax.plot(s["t"], s["y"], color="tab:blue", lw=1.0, label="output y")
    ax.set_ylabel("position (V)")
    ax.legend(loc="upper right", fontsize=8)


def _error(ax, s):
    ax.plot(s["t"], s["r"] - s["y"], color="tab:red", lw=0.8)
    ax.axhline(0.0, color="0.6", lw=0.5)
    ax.set_ylabel("error r − y (V)")


def _command(ax, s):
    ax.plot(s["t"], s["u"], color="tab:green", lw=0.8)
    ax.set_ylabel("control input u (V)")


def _weights(ax, s):
    w = s["w"]
    ax.plot(s["t"], w, lw=0.8)
    ax.set_ylabel("weights θ")


PANELS = {"tracking": _tracking, "error": _error, "command": _command, "weights": _weights}


def plot_run(run: Run, out_dir: str | Path, *, title: str = "") -> list[Path]:
    """Write tracking.png, error.png, command.png, weights.png (AFIR) and overview.png."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    s = _series(run)
    names = [n for n in PANELS if n != "weights" or "w" in s]
    paths = []
    for name in names:
        fig, ax = plt.subplots(figsize=(8, 3.2), dpi=110)
        PANELS[name](ax, s)
        ax.set_xlabel("time (s)")
        ax.set_title(f"{title} — {name}" if title else name, fontsize=10)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        paths.append(out_dir / f"{name}.png")
        fig.savefig(paths[-1])
        plt.close(fig)
    fig, axes = plt.subplots(len(names), 1, figsize=(9, 2.3 * len(names)), dpi=110, sharex=True)
    for ax, name in zip(np.atleast_1d(axes), names):
        PANELS[name](ax, s)
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[-1].set_xlabel("time (s)")
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    paths.append(out_dir / "overview.png")
    fig.savefig(paths[-1])
    plt.close(fig)
    return paths
