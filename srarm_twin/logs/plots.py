"""The thesis's figures of a run, as PNG files: tracking, error, control input, weights.

  series = PlotSeries(n_ticks)
  for part in read_parts("runs/sq/run.mcap", SERIES_TOPICS, if_present=True): series.add(part)
  paths = write_plots(series.result(), out_dir, title="square on thesis-square")

Plus one stacked `overview.png`. Volts on every axis (10 V = π rad), time in s. A run longer
than MAX_POINTS ticks is drawn as bins of whole ticks, each a min..max band."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from srarm_twin.logs.reader import Run  # noqa: E402
from srarm_twin.logs.summary import tick_series  # noqa: E402

MAX_POINTS = 4000  #: samples drawn per series at most (then min/max per bin of ticks)


class PlotSeries:
    """What the figures draw, fed a run of n ticks in consecutive parts (`add`: a Run of a chunk,
    or of the whole run), kept as bins of `width` samples: each bin's first time and, per series,
    its minimum and maximum as a (low, high) pair (width 1: the samples)."""

    def __init__(self, n: int) -> None:
        self.width = max(1, -(-n // MAX_POINTS))
        self.carry: dict[str, np.ndarray] = {}
        self.bins: dict[str, list[Any]] = {}

    def add(self, part: Run) -> None:
        self.add_series(tick_series(part))

    def add_series(self, series: dict[str, np.ndarray], final: bool = False) -> None:
        # each series binned on its own: a part may lack one (a last chunk without /srarm/controller)
        joined = {**self.carry, **{k: np.concatenate([self.carry[k], v]) if k in self.carry else v
                                   for k, v in series.items()}}
        self.carry = {}
        for key, v in joined.items():
            whole = len(v) if final else len(v) - len(v) % self.width
            self.carry[key] = v[whole:]
            if not whole:
                continue
            starts = np.arange(0, whole, self.width)
            v = v[:whole]
            if self.width == 1:
                binned = v
            elif key == "t":
                binned = v[starts]
            else:
                binned = (np.minimum.reduceat(v, starts, axis=0), np.maximum.reduceat(v, starts, axis=0))
            self.bins.setdefault(key, []).append(binned)

    def result(self) -> dict[str, Any]:
        """"t" (m,) s and per series its values, or (low, high) per bin once binned."""
        self.add_series({k: v[:0] for k, v in self.carry.items()}, final=True)
        return {key: tuple(np.concatenate(side) for side in zip(*pieces)) if isinstance(pieces[0], tuple)
                else np.concatenate(pieces) for key, pieces in self.bins.items()}


def _draw(ax, t: np.ndarray, v: Any, **style: Any) -> None:
    """A series as a line, or, binned ((low, high) per bin), as the band between the two."""
    if not isinstance(v, tuple):
        ax.plot(t, v, **style)
        return
    low, high = v
    color, label = style.get("color"), style.get("label")
    for j in range(1 if low.ndim == 1 else low.shape[1]):
        lo, hi = (low, high) if low.ndim == 1 else (low[:, j], high[:, j])
        ax.fill_between(t, lo, hi, step="post", lw=0.5 * style.get("lw", 1.0), color=color or f"C{j}",
                        label=label if j == 0 else None)  # the edge: a narrow band still shows as a line


def _tracking(ax, s):
    _draw(ax, s["t"], s["r"], color="0.35", lw=1.2, ls="--", label="reference r")
    _draw(ax, s["t"], s["y"], color="tab:blue", lw=1.0, label="output y")
    ax.set_ylabel("position (V)")
    ax.legend(loc="upper right", fontsize=8)


def _error(ax, s):
    _draw(ax, s["t"], s["e"], color="tab:red", lw=0.8)
    ax.axhline(0.0, color="0.6", lw=0.5)
    ax.set_ylabel("error r − y (V)")


def _command(ax, s):
    _draw(ax, s["t"], s["u"], color="tab:green", lw=0.8)
    ax.set_ylabel("control input u (V)")


def _weights(ax, s):
    _draw(ax, s["t"], s["w"], lw=0.8)
    ax.set_ylabel("weights θ")


PANELS = {"tracking": _tracking, "error": _error, "command": _command, "weights": _weights}


def write_plots(s: dict[str, Any], out_dir: str | Path, *, title: str = "") -> list[Path]:
    """Write tracking.png, error.png, command.png, weights.png (AFIR) and overview.png of the
    series of PlotSeries.result()."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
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
