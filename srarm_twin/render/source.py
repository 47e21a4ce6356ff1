"""What a video replays: a run's angle, reference and volts, and other trajectories to compare.

  replay = load_replay("runs/sq/run.mcap")              # or a loaded Run
  at = replay.sample(np.arange(0, 20, 1 / 30))          # per frame: angle, reference angle, volts
  real = load_trajectory("real.csv", mapping="real.toml", params=replay.params)

A CSV trajectory's mapping (TOML) has the keys time, rate, time_scale, angle, angle_scale,
angle_offset, label (`srarm-twin render --help`), or is a recording import's column mapping. A
CSV's times are shifted to start at 0 s.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from srarm_twin.core.params import TwinParams
from srarm_twin.logs.reader import LogError, Run, load_run
from srarm_twin.core.userinput import did_you_mean, read_toml, refuse_unknown


@dataclass(frozen=True)
class Trajectory:
    """An angle over time. t: (n,) s, non-decreasing; angle: (n,) rad (0 hanging down)."""

    t: np.ndarray
    angle: np.ndarray
    label: str = "compare"

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=float).ravel()
        a = np.asarray(self.angle, dtype=float).ravel()
        if t.size != a.size or t.size == 0:
            raise LogError(f"trajectory {self.label!r}: times ({t.size}) and angles ({a.size}) must match, and be > 0")
        if not np.isfinite(t).all() or (np.diff(t) < 0).any():
            bad = int(np.flatnonzero(~np.isfinite(t) | np.r_[False, np.diff(t) < 0])[0])
            raise LogError(f"trajectory {self.label!r}: time must be finite and non-decreasing; "
                           f"row {bad} is {t[bad]!r}")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "angle", a)

    def at(self, times: np.ndarray) -> np.ndarray:
        """Angle (rad) linearly interpolated at times (s); NaN outside the trajectory's span."""
        times = np.asarray(times, dtype=float)
        out = np.interp(times, self.t, self.angle)
        out[(times < self.t[0]) | (times > self.t[-1])] = np.nan
        return out


def _hold(t: np.ndarray, values: np.ndarray, times: np.ndarray) -> np.ndarray:
    """values held from the last sample at or before each time (the first before the start)."""
    idx = np.clip(np.searchsorted(t, times, side="right") - 1, 0, t.size - 1)
    return values[idx]


@dataclass(frozen=True)
class Replay:
    """One run as the renderer needs it. params: the run's TwinParams. angle: the link.
    reference: the reference as an angle (None if unlogged). volts: "reference",
    "measurement", "command" → (t (n,) s, volts (n,)), those the log has."""

    path: Path
    params: TwinParams
    angle: Trajectory
    reference: Trajectory | None
    volts: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)

    @property
    def start(self) -> float:
        return float(self.angle.t[0])

    @property
    def end(self) -> float:
        return float(self.angle.t[-1])

    def sample(self, times: np.ndarray) -> dict[str, np.ndarray]:
        """Per time (s): "angle" (interpolated) and "reference_angle" (held), rad; "reference",
        "measurement", "command", "error" (= reference − measurement), V; NaN where unlogged."""
        times = np.asarray(times, dtype=float)
        nan = np.full(times.shape, np.nan)
        ref = self.reference
        out = {"angle": np.interp(times, self.angle.t, self.angle.angle),  # held at the ends
               "reference_angle": _hold(ref.t, ref.angle, times) if ref is not None else nan}
        for name in ("reference", "measurement", "command"):
            out[name] = _hold(*self.volts[name], times) if name in self.volts else nan
        out["error"] = out["reference"] - out["measurement"]
        return out


REPLAY_TOPICS = ("/srarm/twin", "/srarm/reference", "/srarm/measurement", "/srarm/command")  # what is drawn


def _scalar(run: Run, topic: str, name: str) -> np.ndarray:
    values = run.field(topic, name)
    if values.ndim != 1 or values.dtype == object:
        raise LogError(f"{run.path}: {topic} {name} has shape {values.shape}; "
                       "a batched run logs one value per variant — render a single run")
    return values


def _from_volts(run: Run, topic: str, params: TwinParams, label: str) -> Trajectory:
    """The angle, rad, that topic's volts stand for through the run's sensor scale."""
    s = params.sensor
    return Trajectory(run.time(topic), (_scalar(run, topic, "volts") - s.offset) / s.volts_per_rad, label)


def _angle_of(run: Run, params: TwinParams, label: str) -> Trajectory:
    """The link: the twin's true q where logged, else the measured volts through the sensor scale."""
    if "/srarm/twin" in run.topics:
        return Trajectory(run.time("/srarm/twin"), _scalar(run, "/srarm/twin", "q"), label)
    return _from_volts(run, "/srarm/measurement", params, label)


def load_replay(run: str | Path | Run) -> Replay:
    """The angle, reference and volts of a run log (a path or a loaded `Run`)."""
    run = run if isinstance(run, Run) else load_run(run, topics=REPLAY_TOPICS, if_present=True)
    params = run.params()  # the link's geometry and the sensor scale
    angle = _angle_of(run, params, "angle")
    volts = {name: (run.time(topic), _scalar(run, topic, "volts")) for name in ("reference", "measurement", "command")
             if (topic := f"/srarm/{name}") in run.topics}
    reference = _from_volts(run, "/srarm/reference", params, "reference") if "reference" in volts else None
    return Replay(run.path, params, angle, reference, volts)


def load_trajectory(source: str | Path | Run | Trajectory, *, mapping: str | Path | dict | None = None,
                    params: TwinParams | None = None, label: str | None = None) -> Trajectory:
    """Another trajectory to draw as a ghost: a Trajectory, a run (MCAP path or `Run`), or a CSV
    (read with mapping, a TOML path or dict of the keys in the module docstring).
    params: sensor scale for a run without its own parameters."""
    if isinstance(source, Trajectory):
        return source
    if isinstance(source, Run) or Path(source).suffix.lower() == ".mcap":
        run = source if isinstance(source, Run) else load_run(source, topics=REPLAY_TOPICS, if_present=True)
        try:
            run_params = run.params()
        except LogError:
            if params is None and "/srarm/twin" not in run.topics:
                raise
            run_params = params or TwinParams()  # the twin's q needs no sensor scale
        return _angle_of(run, run_params, label or run.path.stem)
    path = Path(source)
    if path.suffix.lower() not in (".csv", ".txt"):
        raise LogError(f"cannot compare with {str(path)!r}: expected a .mcap run log or a .csv recording")
    data, origin = _mapping(mapping)
    if "command" in data:  # a column mapping of `srarm_twin.fit.recording`
        from srarm_twin.fit.recording import ColumnMapping, load_recording

        rec = load_recording(path, ColumnMapping.from_mapping(data, origin=origin))
        return Trajectory(rec.time - rec.time[0], rec.angle, label or path.stem)
    return _load_csv(path, _checked(data, origin), label)


_MAPPING_KEYS = ("time", "rate", "time_scale", "angle", "angle_scale", "angle_offset", "label")


def _mapping(mapping: str | Path | dict | None) -> tuple[dict[str, Any], str]:
    """The mapping's keys and where they come from (for messages)."""
    if mapping is None or isinstance(mapping, dict):
        return dict(mapping or {}), "mapping"
    path = Path(mapping)
    return read_toml(path, what="mapping", error=LogError), str(path)


def _checked(data: dict[str, Any], origin: str) -> dict[str, Any]:
    """The keys of a trajectory mapping, checked (LogError saying which is wrong)."""
    refuse_unknown(data, _MAPPING_KEYS, where=origin, error=LogError, label="keys")
    for key in ("rate", "time_scale", "angle_scale", "angle_offset"):
        if key in data and not (isinstance(data[key], (int, float)) and math.isfinite(data[key])):
            raise LogError(f"{origin}: {key} must be a number, got {data[key]!r}")
    if "rate" in data and data["rate"] <= 0:
        raise LogError(f"{origin}: rate must be > 0 Hz, got {data['rate']!r}")
    return data


def _column(header: list[str], key: Any, candidates: tuple[str, ...], what: str, path: Path) -> int:
    if isinstance(key, int) and not isinstance(key, bool):
        if 0 <= key < len(header):
            return key
        raise LogError(f"{path}: {what} column index {key} is outside 0..{len(header) - 1}")
    names = [h.strip() for h in header]
    if key is not None:
        if key in names:
            return names.index(key)
        raise LogError(f"{path}: no {what} column {key!r}{did_you_mean(str(key), names)} (columns: {', '.join(names)})")
    lower = [n.lower() for n in names]
    for c in candidates:
        if c in lower:
            return lower.index(c)
    raise LogError(f"{path}: no {what} column (looked for {', '.join(candidates)}; columns: {', '.join(names)}); "
                   "give a --mapping file")


def _load_csv(path: Path, m: dict[str, Any], label: str | None) -> Trajectory:
    try:
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
    except OSError as exc:
        raise LogError(f"cannot read {str(path)!r}: {exc.strerror or exc}") from None
    if len(rows) < 2:
        raise LogError(f"{path}: expected a header row and data rows, got {len(rows)} row(s)")
    header, body = rows[0], [r for r in rows[1:] if r]
    a_col = _column(header, m.get("angle"), ("angle", "q", "theta", "position"), "angle", path)
    t_col = (_column(header, m.get("time"), ("time", "t", "timestamp"), "time", path)
             if "time" in m or "rate" not in m else None)
    try:
        data = np.array([[float(r[a_col]), float(r[t_col]) if t_col is not None else 0.0] for r in body])
    except (ValueError, IndexError) as exc:
        raise LogError(f"{path}: a data row is not numeric in the mapped columns ({exc})") from None
    if t_col is None:
        t = np.arange(len(data)) / float(m["rate"])
    else:
        t = data[:, 1] * float(m.get("time_scale", 1.0))
        t = t - t[0]
    angle = data[:, 0] * float(m.get("angle_scale", 1.0)) + float(m.get("angle_offset", 0.0))
    return Trajectory(t, angle, label or m.get("label") or path.stem)
