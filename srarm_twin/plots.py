"""The thesis's figures of a run, as PNG files: tracking, error, control input, weights.

  paths = plot_run("runs/sq/run.mcap", out_dir, title="square on thesis-square")   # or a loaded Run

Each figure is also drawn into one stacked `overview.png`. Volts on every axis (the
thesis's convention; 10 V = π rad), time in seconds. A log is read a chunk at a time; a run
longer than MAX_POINTS ticks is drawn as bins of whole ticks, each as its minimum and its
maximum (so a one-tick spike still shows), keeping memory bounded by a chunk and the bins.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .reader import Run, count_messages, read_parts  # noqa: E402

MAX_POINTS = 4000  #: samples drawn per series at most (then min/max per bin of ticks)
TOPICS = ("/srarm/reference", "/srarm/measurement", "/srarm/command", "/srarm/controller")


def _part_series(run: Run) -> dict[str, np.ndarray]:
    """t, r, y, e = r − y, u (and the weights w (m, N) of AFIR) of a run or a part of it."""
    n = len(run["/srarm/measurement"]["volts"])
    out = {
        "t": run.time("/srarm/measurement"),
        "r": run["/srarm/reference"]["volts"][:n],
        "y": run["/srarm/measurement"]["volts"],
        "u": run["/srarm/command"]["volts"][:n],
    }
    out["e"] = out["r"] - out["y"]
    ctl = run.topics.get("/srarm/controller", {})
    if "weights" in ctl and ctl["weights"].ndim == 2:
        out["w"] = ctl["weights"][:n]
    return out


class _Envelope:
    """Series fed in consecutive parts, kept as bins of `width` samples: each bin's first time
    twice and its minimum and maximum (width 1: the samples themselves)."""

    def __init__(self, width: int) -> None:
        self.width = width
        self.carry: dict[str, np.ndarray] = {}
        self.bins: dict[str, list[np.ndarray]] = {}

    def add(self, series: dict[str, np.ndarray], final: bool = False) -> None:
        joined = {k: np.concatenate([self.carry[k], v]) if k in self.carry else v for k, v in series.items()}
        m = len(joined["t"])
        whole = m if final else m - m % self.width
        self.carry = {k: v[whole:] for k, v in joined.items()}
        if not whole:
            return
        for key, v in joined.items():
            v = v[:whole]
            if self.width == 1:
                binned = v
            else:
                starts = np.arange(0, whole, self.width)
                if key == "t":
                    binned = np.repeat(v[starts], 2)
                else:
                    low, high = np.minimum.reduceat(v, starts, axis=0), np.maximum.reduceat(v, starts, axis=0)
                    binned = np.stack([low, high], axis=1).reshape((-1,) + v.shape[1:])
            self.bins.setdefault(key, []).append(binned)

    def result(self) -> dict[str, np.ndarray]:
        self.add({k: v[:0] for k, v in self.carry.items()}, final=True)
        return {k: np.concatenate(v) for k, v in self.bins.items()}


def _series(source: Run | str | Path) -> dict[str, np.ndarray]:
    """The plotted series of a run (a Run, or a log read a chunk at a time), binned as needed."""
    if isinstance(source, Run):
        n, parts = len(source["/srarm/measurement"]["volts"]), [source]
    else:
        n = count_messages(source, ["/srarm/measurement"])["/srarm/measurement"]
        parts = read_parts(source, TOPICS, if_present=True)
    envelope = _Envelope(max(1, -(-n // MAX_POINTS)))
    for part in parts:
        envelope.add(_part_series(part))
    return envelope.result()


def _tracking(ax, s):
    ax.plot(s["t"], s["r"], color="0.35", lw=1.2, ls="--", label="reference r")
    ax.plot(s["t"], s["y"], color="tab:blue", lw=1.0, label="output y")
    ax.set_ylabel("position (V)")
    ax.legend(loc="upper right", fontsize=8)


def _error(ax, s):
    ax.plot(s["t"], s["e"], color="tab:red", lw=0.8)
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


def plot_run(run: Run | str | Path, out_dir: str | Path, *, title: str = "") -> list[Path]:
    """Write tracking.png, error.png, command.png, weights.png (AFIR) and overview.png of a run
    (a loaded Run, or the path of its log)."""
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
