"""A run's figures of merit, from the arrays of its log (or of a recorder).

  acc = Accumulator(n, period=1e-3, segment_ends=ends)    # a run's figures, a chunk at a time
  for t, r, y, u, w in chunks: acc.add(t, r, y, u, w)
  s = acc.figures()                                       # `Figures`: s.rms_error_last40, s.max_slew

  tap = ChunkTap(1e-3, scenario.segment_ends, planned=n)   # RunLogger(..., on_chunk=tap), then
  tap.figures()                                            # the same figures, the log not read back

Errors e = r − y in V (10 V = π rad, full scale 10 V); times are the log's, s. The accumulator
fed in parts equals it fed the whole run up to the rounding of (compensated) sums of squares."""

from __future__ import annotations

from dataclasses import dataclass
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from srarm_twin.core.jsonout import JsonRecord
from srarm_twin.core.metrics import FULL_SCALE, STEADY_WINDOW, last40, max_slew, steady_state_errors

#: the log topics of a run's figures (and plots)
SERIES_TOPICS = ("/srarm/reference", "/srarm/measurement", "/srarm/command", "/srarm/controller")


def tick_series(run: Any) -> dict[str, np.ndarray]:
    """From a loaded Run (whole or a chunk): "t" (n,) s; "r", "y", "u", "e" = r − y, (n,) V, the stop's
    extra 0 V left out; "w" (n, N) AFIR weights where logged."""
    y = run["/srarm/measurement"]["volts"]
    n = len(y)
    out = {"t": run.time("/srarm/measurement"), "r": run["/srarm/reference"]["volts"][:n], "y": y,
           "u": run["/srarm/command"]["volts"][:n]}
    out["e"] = out["r"] - out["y"]
    ctl = run.topics.get("/srarm/controller", {})
    if "weights" in ctl and np.ndim(ctl["weights"]) == 2:
        out["w"] = ctl["weights"][:n]
    return out


@dataclass(frozen=True)
class SteadyState(JsonRecord):
    """The steady-state error e = r − y, V, over the window ending at a constant segment's end t_end, s."""

    t_end: float
    error: float


@dataclass(frozen=True)
class Figures(JsonRecord):
    """A run's figures of merit (`Accumulator`), V and s; NaN where the run has no samples for one.

    steady_state: per segment end with samples (None: no constant segments); max_abs_steady_state,
    and _late over the ends in the last 60 % of the run (all ends where none is);
    final_weights (N,), their mean and std/|mean| (inf for mean 0): None without logged weights."""

    ticks: int
    duration: float
    rms_error: float
    max_abs_error: float
    rms_error_last40: float
    max_abs_error_last40: float
    max_abs_command: float
    max_slew: float
    full_scale: float
    steady_state: tuple[SteadyState, ...] | None = None
    max_abs_steady_state: float | None = None
    max_abs_steady_state_late: float | None = None
    final_weights: tuple[float, ...] | None = None
    weight_mean: float | None = None
    weight_spread: float | None = None


class Accumulator:
    """A run's `Figures`, fed consecutive parts (`add`). n: samples in the whole run;
    None: known only once the run ended (a run that may stop early), at the cost of keeping the
    errors of the samples that may yet be in its last 40 % (from 60 % of those seen, 8 B each);
    segment_ends then are those of the planned run, and `figures(segment_ends=...)` keeps those
    of the run as it ended."""

    def __init__(self, n: int | None, *, period: float, segment_ends: np.ndarray | None = None) -> None:
        self.n, self.period, self.seen = (None if n is None else int(n)), float(period), 0
        self.tail_start = last40(self.n).start if self.n is not None else None
        self._kept: list[tuple[int, np.ndarray]] = []   # (first sample, e): the possible tail, n unknown
        self._sums = {"all": [0.0, 0.0], "tail": [0.0, 0.0]}  # Neumaier: sum, compensation
        self.max_abs_error = self.max_abs_error_tail = self.max_abs_command = self.max_slew = -np.inf
        self._previous: tuple[float, Any] | None = None
        self._ends = [] if segment_ends is None else [float(e) for e in np.asarray(segment_ends)]
        self.has_ends = segment_ends is not None and len(self._ends) > 0
        self._window: dict[float, list[tuple[np.ndarray, np.ndarray]]] = {}
        self.steady_state: list[dict[str, float]] = []
        self.final_weights: np.ndarray | None = None

    def _add_sum(self, key: str, values: np.ndarray) -> None:
        x = float(np.sum(values))
        acc = self._sums[key]
        total = acc[0] + x
        acc[1] += (acc[0] - total) + x if abs(acc[0]) >= abs(x) else (x - total) + acc[0]
        acc[0] = total

    def add(self, t: np.ndarray, r: np.ndarray, y: np.ndarray, u: np.ndarray,
            weights: np.ndarray | None = None) -> None:
        """The next m samples: t (m,) s, r, y, u (m,) V (or (m, B)), weights (m, N) or None."""
        t, r, y, u = (np.asarray(a, dtype=float) for a in (t, r, y, u))
        m = len(t)
        if not m:
            return
        e = r - y
        self._add_sum("all", e**2)
        self.max_abs_error = max(self.max_abs_error, float(np.max(np.abs(e))))
        if self.tail_start is not None:
            self._add_tail(self.seen, e)
        else:   # keep what may be in the last 40 % of the run, whatever its final length
            self._kept.append((self.seen, e))
            first = last40(self.seen + m).start
            while self._kept and self._kept[0][0] + len(self._kept[0][1]) <= first:
                self._kept.pop(0)
        self.max_abs_command = max(self.max_abs_command, float(np.max(np.abs(u))))
        self.max_slew = max(self.max_slew, max_slew(t, u, self.period, self._previous))
        self._previous = (float(t[-1]), u[-1])
        self._steady(t, e)
        if weights is not None and len(weights):
            self.final_weights = np.asarray(weights[-1], dtype=float)
        self.seen += m

    def _add_tail(self, start: int, e: np.ndarray) -> None:
        """The part of e (samples start..) in the last 40 % into its sums."""
        tail = e[max(0, self.tail_start - start):]
        if len(tail):
            self._add_sum("tail", tail**2)
            self.max_abs_error_tail = max(self.max_abs_error_tail, float(np.max(np.abs(tail))))

    def _steady(self, t: np.ndarray, e: np.ndarray, window: float = STEADY_WINDOW) -> None:
        """Collect each segment end's window [end − window, end) for steady_state_errors."""
        last = t[-1]
        for end in self._ends:
            if end - window - 1e-9 > last:
                break  # this and later windows start after these samples
            mask = (t < end - 1e-9) & (t >= end - window - 1e-9)
            if mask.any():
                self._window.setdefault(end, []).append((t[mask], e[mask]))
        while self._ends and last >= self._ends[0] - 1e-9:  # the samples have passed its end
            self._close(self._ends.pop(0))

    def _close(self, end: float) -> None:
        parts = self._window.pop(end, [])
        if parts:
            t, e = (np.concatenate(a) for a in zip(*parts))
            self.steady_state += steady_state_errors(t, e, np.array([end]))

    def figures(self, segment_ends: np.ndarray | None = None) -> Figures:
        """The figures of the samples added (max_slew: `metrics.max_slew`; duration: n × period, s).
        segment_ends (n None only): the run's as it ended, a leading part of those given at the start."""
        for end in list(self._ends):
            self._close(end)
        self._ends = []
        if self.tail_start is None:   # the run's length is known now
            self.n, self.tail_start = self.seen, last40(self.seen).start
            for start, e in self._kept:
                self._add_tail(start, e)
            self._kept = []
            if segment_ends is not None:
                final = {float(e) for e in np.asarray(segment_ends)}
                self.steady_state = [s for s in self.steady_state if s["t_end"] in final]
                self.has_ends = self.has_ends and len(final) > 0
        n, nan = self.seen, float("nan")
        tail_n = n - min(self.tail_start, n)
        steady = None
        if self.has_ends:
            steady = tuple(SteadyState(s["t_end"], s["error"]) for s in self.steady_state)
        late = steady and ([s for s in steady if s.t_end > 0.4 * n * self.period] or steady)
        weights = mean = spread = None
        if self.final_weights is not None:
            mean = float(np.mean(self.final_weights))
            weights = tuple(self.final_weights.tolist())
            spread = float(np.std(self.final_weights) / abs(mean)) if mean != 0 else float("inf")
        return Figures(
            ticks=n,
            duration=n * self.period,
            rms_error=float(np.sqrt(sum(self._sums["all"]) / n)) if n else nan,
            max_abs_error=self.max_abs_error if n else nan,
            rms_error_last40=float(np.sqrt(sum(self._sums["tail"]) / tail_n)) if tail_n else nan,
            max_abs_error_last40=self.max_abs_error_tail if tail_n else nan,
            max_abs_command=self.max_abs_command if n else nan,
            max_slew=self.max_slew if n else nan,
            full_scale=FULL_SCALE,
            steady_state=steady,
            max_abs_steady_state=max(abs(s.error) for s in steady) if steady else None,
            max_abs_steady_state_late=max(abs(s.error) for s in late) if late else None,
            final_weights=weights, weight_mean=mean, weight_spread=spread)


class ChunkTap:
    """A run's figures fed from the chunks its RunLogger hands the writer (`RunLogger(on_chunk=
    tap)`): equal to an `Accumulator` fed the log read back chunk by chunk, without reading it.
    complete is False once a chunk came whose state is text (its weights are not kept here).

    period: s; segment_ends(duration s): the scenario's constant segments' ends; planned: ticks."""

    def __init__(self, period: float, segment_ends: Callable[[float], np.ndarray], planned: int) -> None:
        self.period, self.segment_ends = float(period), segment_ends
        self.accumulator = Accumulator(None, period=period, segment_ends=segment_ends(planned * period))
        self.complete = True

    def __call__(self, period_ns: int, buffers: Mapping[str, Any], n: int) -> None:
        if "json" in buffers:
            self.complete = False
        if not self.complete:
            return
        t = (buffers["tick"][:n].astype(np.int64) * int(period_ns)) / 1e9  # as the reader: log time ns / 1e9
        w = buffers.get("s.weights")
        self.accumulator.add(t, *(buffers[k][:n] for k in ("reference", "measurement", "command")),
                             w[n - 1:n] if w is not None and w.ndim == 2 else None)

    @property
    def ticks(self) -> int:
        return self.accumulator.seen

    def figures(self) -> Figures:
        """The run's `Figures` (call once, after the run)."""
        return self.accumulator.figures(self.segment_ends(self.ticks * self.period))
