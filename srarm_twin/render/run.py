"""Videos and key frames of a run: the arm replayed on its bench, ghost arms, heads-up, strip chart.

  render_run("runs/sq/run.mcap", "runs/sq/run.mp4", strip_chart=True)            # H.264 MP4
  render_keyframes("runs/sq/run.mcap", "report/frames", times=[0.5, 5, 12])       # PNGs
"""

from __future__ import annotations

import math
import os
import threading
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import AbstractContextManager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from srarm_twin.render.overlay import BLUE, GREEN, ORANGE, WHITE, HeadsUp, StripChart
from srarm_twin.logs.reader import LogError, Run
from srarm_twin.render.gl import backend
from srarm_twin.render.source import Replay, Trajectory, load_replay, load_trajectory
from srarm_twin.render.scene import COMPARE, REFERENCE, ArmView

_DEG = 180.0 / math.pi


@dataclass(frozen=True)
class RenderOptions:
    """How to draw a run. fps: video frames per s. width, height: whole frame, px (even).
    camera: "front", "oblique", "close". start, end: run time span, s (None: the log's).
    speed: run seconds per video second. strip_chart: a chart of reference and angle in the
    bottom quarter. hud: the heads-up text. reference_ghost: the arm at the reference.
    shadows, samples: see `ArmView` (None: chosen for the GL renderer, fast on a CPU)."""

    fps: float = 30.0
    width: int = 640
    height: int = 480
    camera: str = "front"
    start: float | None = None
    end: float | None = None
    speed: float = 1.0
    strip_chart: bool = False
    hud: bool = True
    reference_ghost: bool = True
    shadows: bool | None = None
    samples: int | None = None

    def __post_init__(self) -> None:
        if not (isinstance(self.fps, (int, float)) and 1 <= self.fps <= 240):
            raise ValueError(f"fps must be in 1..240, got {self.fps!r}")
        for name in ("width", "height"):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and 16 <= v <= 4096 and v % 2 == 0):
                raise ValueError(f"{name} must be an even number of pixels in 16..4096 (H.264 yuv420p), got {v!r}")
        if not (isinstance(self.speed, (int, float)) and math.isfinite(self.speed) and self.speed > 0):
            raise ValueError(f"speed must be a number > 0 (run seconds per video second), got {self.speed!r}")
        for name in ("start", "end"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ValueError(f"{name} must be a time in s, got {v!r}")
        if self.samples is not None and not (isinstance(self.samples, int) and 0 <= self.samples <= 16):
            raise ValueError(f"samples must be a multisample count in 0..16, got {self.samples!r}")
        if self.start is not None and self.end is not None and not self.end > self.start:
            raise ValueError(f"end ({self.end} s) must be after start ({self.start} s)")

    @property
    def chart_height(self) -> int:
        return 2 * round(self.height / 8) if self.strip_chart else 0

    def frame_times(self, replay: Replay) -> np.ndarray:
        """Run times (s) of the video's frames: from start, speed/fps apart, up to end."""
        t0 = replay.start if self.start is None else self.start
        t1 = replay.end if self.end is None else self.end
        if t0 < replay.start - 1e-9 or t1 > replay.end + 1e-3 or not t1 > t0:
            raise ValueError(f"start/end ({t0:g}, {t1:g} s) must lie within the run's "
                             f"{replay.start:g}..{replay.end:g} s, start before end")
        t1 = min(t1, replay.end)
        n = max(1, round((t1 - t0) / self.speed * self.fps))
        return t0 + np.arange(n) * (self.speed / self.fps)


def _fmt(v: float, spec: str, unit: str) -> str:
    text = format(v, spec) + unit
    return text if math.isfinite(v) else " " * (len(format(0.0, spec)) - 1) + "–" + " " * len(unit)


class FrameSource(AbstractContextManager):
    """The frames of replay at times (n,) s, compare the second ghost's trajectory (or None); a
    context manager holding the renderer."""

    def __init__(self, replay: Replay, times: np.ndarray, options: RenderOptions,
                 compare: Trajectory | None = None) -> None:
        self.replay, self.options, self.times = replay, options, np.asarray(times, dtype=float)
        o = options
        ghosts = ((REFERENCE,) if o.reference_ghost else ()) + ((COMPARE,) if compare is not None else ())
        self.samples = replay.sample(self.times)
        self.compare = compare
        self.compare_angle = compare.at(self.times) if compare is not None else None
        self.view_height = o.height - o.chart_height
        self.frame = np.empty((o.height, o.width, 3), dtype=np.uint8)
        self.hud = HeadsUp(o.height, rows=6 if compare is not None else 5) if o.hud else None
        self.chart = self._chart(compare) if o.strip_chart else None
        self.view = ArmView(replay.params, width=o.width, height=self.view_height, camera=o.camera, ghosts=ghosts,
                            samples=o.samples, shadows=o.shadows)

    def _chart(self, compare: Trajectory | None) -> StripChart:
        o, r = self.options, self.replay
        t0, t1 = float(self.times[0]), float(self.times[-1])
        if not t1 > t0:
            t1 = t0 + 1e-3
        t = np.linspace(t0, t1, max(2, 4 * o.width))  # finer than a pixel; the log is held/interpolated
        s = r.sample(t)
        series = []
        if r.reference is not None:
            series.append(("ref", s["reference_angle"] * _DEG, BLUE))
        series.append(("angle", s["angle"] * _DEG, ORANGE))
        if compare is not None:
            series.append((compare.label, compare.at(t) * _DEG, GREEN))
        return StripChart(o.width, o.chart_height, t, series, unit="°")

    def __len__(self) -> int:
        return self.times.size

    def render(self, k: int) -> np.ndarray:
        """Frame k, (height, width, 3) uint8, in a buffer the next call reuses."""
        self.draw_view(k, self.frame)
        self.decorate(k, self.frame)
        return self.frame

    def draw_view(self, k: int, frame: np.ndarray) -> None:
        """The 3D view of frame k into the top of frame (height, width, 3) uint8 (the GL part,
        on the thread that opened this source)."""
        s, o = self.samples, self.options
        ghosts = {}
        if o.reference_ghost:
            ghosts["reference"] = float(s["reference_angle"][k])
        if self.compare_angle is not None:
            ghosts["compare"] = float(self.compare_angle[k])
        self.view.frame(float(s["angle"][k]), ghosts, out=frame[: self.view_height])

    def decorate(self, k: int, frame: np.ndarray) -> None:
        """The heads-up and the strip chart of frame k over frame, in place (any thread, frames
        in order: the heads-up box only grows)."""
        if self.hud is not None:
            self.hud.draw(frame, self._hud_lines(k))
        if self.chart is not None:
            self.chart.draw(frame[self.view_height:], float(self.times[k]))

    def _hud_lines(self, k: int) -> list[tuple[str, str, tuple[int, int, int]]]:
        s, o = self.samples, self.options
        vpr = self.replay.params.sensor.volts_per_rad
        speed = f"  ×{o.speed:g}" if o.speed != 1 else ""
        lines = [
            ("t", _fmt(float(self.times[k]), "8.2f", " s") + speed, WHITE),
            ("ref", _fmt(s["reference_angle"][k] * _DEG, "+7.1f", "°") + _fmt(s["reference"][k], "+9.3f", " V"), BLUE),
            ("angle", _fmt(s["angle"][k] * _DEG, "+7.1f", "°") + _fmt(s["measurement"][k], "+9.3f", " V"), ORANGE),
            ("error", _fmt(s["error"][k] / vpr * _DEG, "+7.1f", "°") + _fmt(s["error"][k], "+9.3f", " V"), WHITE),
            ("u", " " * 8 + _fmt(s["command"][k], "+9.3f", " V"), WHITE),
        ]
        if self.compare_angle is not None:
            lines.append((self.compare.label[:6], _fmt(self.compare_angle[k] * _DEG, "+7.1f", "°"), GREEN))
        return lines

    def close(self) -> None:
        self.view.close()

    def __exit__(self, *exc: object) -> None:
        self.close()


def write_frames(source: FrameSource, write: Callable[[int, np.ndarray], None], *, depth: int = 3) -> None:
    """Draw every frame of source and hand it to write(k, frame (height, width, 3) uint8) in order:
    the 3D view of frame k+1 is drawn on this thread while a writer thread decorates frame k and
    calls write, through a ring of `depth` buffers (write must not keep the frame). An exception
    from write is raised here, and no frame is written after it."""
    n, shape = len(source), (source.options.height, source.options.width, 3)
    if depth < 2:
        raise ValueError(f"overlapping needs a ring of >= 2 frame buffers, got depth={depth}")
    ring = [np.empty(shape, dtype=np.uint8) for _ in range(depth)]

    failed = threading.Event()  # set by a failed write: the frames queued after it are skipped

    def finish(k: int, frame: np.ndarray) -> None:
        if failed.is_set():
            return
        try:
            source.decorate(k, frame)
            write(k, frame)
        except BaseException:
            failed.set()
            raise

    pending: deque[Future] = deque()
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="srarm-render-write") as writer:
        try:
            for k in range(n):
                if len(pending) == depth:
                    pending.popleft().result()  # its buffer is free again; raises what write raised
                frame = ring[k % depth]
                source.draw_view(k, frame)
                pending.append(writer.submit(finish, k, frame))
            while pending:
                pending.popleft().result()
        except BaseException:
            for f in pending:
                f.cancel()
            raise


def render_run(run_path: str | Path | Run, out_path: str | Path | None = None, *,
               compare: str | Path | Run | Trajectory | None = None, mapping: str | Path | dict | None = None,
               into_mcap: bool = False, progress: Callable[[int, int], None] | None = None, **options: Any) -> Path:
    """Render a run log to an H.264 MP4 and return its path (default: the log's, as .mp4).

    options: `RenderOptions`' fields. into_mcap: also write the frames into the log on
    /srarm/camera (`to_mcap`). progress(done, total): frames, after each frame (from the writing
    thread of `write_frames`)."""
    from srarm_twin.render.to_mcap import CameraFrames, add_camera_topic
    from srarm_twin.render.encoder import VideoWriter

    options = RenderOptions(**options)
    backend()  # no GL backend: say so before reading the log
    replay = load_replay(run_path)
    out = Path(out_path) if out_path is not None else replay.path.with_suffix(".mp4")
    times = options.frame_times(replay)
    other = None if compare is None else load_trajectory(compare, mapping=mapping, params=replay.params)
    if into_mcap and not replay.path.is_file():
        raise LogError(f"--into-mcap needs the run's log file; {str(replay.path)!r} is not one")
    with FrameSource(replay, times, options, other) as source, \
            VideoWriter(out, width=options.width, height=options.height, fps=options.fps) as video:
        frames = (CameraFrames(replay.path.with_name(f".{replay.path.stem}.camera.{os.getpid()}.mcap"),
                               frame_id=options.camera) if into_mcap else None)

        def write(k: int, frame: np.ndarray) -> None:
            video.write(frame)
            if frames is not None:
                frames.add(float(times[k]), frame)
            if progress:
                progress(k + 1, len(source))

        try:
            write_frames(source, write)
        except BaseException:
            if frames is not None:
                frames.discard()
            raise
    if frames is not None:
        frames.close()
        add_camera_topic(replay.path, frames.path)
    return out


def keyframe_times(replay: Replay, n: int = 6) -> list[float]:
    """n run times (s) that show the arm away from rest: in each of n equal spans of the run, the
    instant of the largest |angle| (the span's middle where it stays within 1 mrad of rest)."""
    if n < 1:
        raise ValueError(f"the number of key frames must be >= 1, got {n}")
    t, q = replay.angle.t, np.abs(replay.angle.angle)
    edges = np.linspace(replay.start, replay.end, n + 1)
    out = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        inside = np.flatnonzero((t >= lo) & (t <= hi))
        if inside.size == 0 or q[inside].max() < 1e-3:
            out.append(float((lo + hi) / 2))
        else:
            out.append(float(t[inside[np.argmax(q[inside])]]))
    return out


def render_keyframes(run_path: str | Path | Run, out_dir: str | Path, times: list[float] | None = None, *,
                     width: int = 640, height: int = 480, camera: str = "front",
                     compare: str | Path | Run | Trajectory | None = None, mapping: str | Path | dict | None = None,
                     strip_chart: bool = True, hud: bool = True, quality: bool = True) -> list[Path]:
    """PNG frames of a run at run times (s; default `keyframe_times`), the strip chart spanning the
    whole run. quality: shadows and 4× multisampling even on a CPU. Returns the paths,
    DIR/<log stem>_<camera>_<t>s.png, in the order of times."""
    from PIL import Image

    replay = load_replay(run_path)
    if times is None:
        times = keyframe_times(replay)
    times_arr = np.asarray(times, dtype=float)
    if times_arr.ndim != 1 or times_arr.size == 0:
        raise ValueError(f"times must be a non-empty list of run times in s, got {times!r}")
    bad = times_arr[(times_arr < replay.start - 1e-9) | (times_arr > replay.end + 1e-9)]
    if bad.size:
        raise ValueError(f"key frame time {bad[0]:g} s is outside the run's {replay.start:g}..{replay.end:g} s")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    options = RenderOptions(width=width, height=height, camera=camera, strip_chart=strip_chart, hud=hud,
                            shadows=True if quality else None, samples=4 if quality else None)
    other = None if compare is None else load_trajectory(compare, mapping=mapping, params=replay.params)
    source_times = np.r_[times_arr, replay.start, replay.end]  # the chart spans the whole run
    order = np.argsort(source_times, kind="stable")
    paths = [out / f"{replay.path.stem}_{camera}_{t:08.3f}s.png" for t in times_arr]
    with FrameSource(replay, source_times[order], options, other) as source:
        for path, k in zip(paths, np.argsort(order)):   # the inverse permutation: where each time went
            Image.fromarray(source.render(k)).save(path)
    return paths

