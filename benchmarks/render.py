"""The render row of `srarm-twin bench`: frames per second of the whole pipeline (3D view,
heads-up, H.264 encode) at 640×480 over a synthetic swinging run.

  print(f"{benchmark_render():.0f} fps at 640×480")
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from srarm_twin.render.run import FrameSource, RenderOptions
from srarm_twin.render.source import Replay, Trajectory


@dataclass(frozen=True)
class RenderBenchmark:
    """Frames per second over a synthetic run: fps of the whole pipeline (3D, heads-up,
    optional strip chart, H.264 encode), scene_fps of the 3D render alone. renderer: GL_RENDERER."""

    fps: float
    scene_fps: float
    frames: int
    width: int
    height: int
    camera: str
    renderer: str


def _synthetic_replay(seconds: float) -> Replay:
    from srarm_twin.core.params import load_params

    params = load_params("thesis-square")
    vpr = params.sensor.volts_per_rad
    t = np.arange(0.0, seconds + 1e-3, 1e-3)
    ref = np.where(np.sin(2 * np.pi * t / 4) >= 0, 4.0, -4.0)
    angle = ref / vpr * (1 - np.exp(-(t % 2) * 3)) * 0.98
    y = angle * vpr
    volts = {"reference": (t, ref), "measurement": (t, y), "command": (t, np.clip(2 * (ref - y), -10, 10))}
    return Replay(Path("<benchmark>"), params, Trajectory(t, angle, "angle"), Trajectory(t, ref / vpr, "reference"),
                  volts)


def measure_render(frames: int = 120, *, width: int = 640, height: int = 480, camera: str = "front",
                   strip_chart: bool = False, hud: bool = True, shadows: bool | None = None) -> RenderBenchmark:
    """Time rendering a synthetic swinging run: the 3D view alone (after a warm-up frame), then
    the whole pipeline into a scratch MP4."""
    from srarm_twin.render.encoder import VideoWriter

    if frames < 2:
        raise ValueError(f"frames must be >= 2, got {frames}")
    options = RenderOptions(width=width, height=height, camera=camera, strip_chart=strip_chart, hud=hud,
                            shadows=shadows)
    replay = _synthetic_replay(frames / options.fps)
    times = options.frame_times(replay)[:frames]
    with FrameSource(replay, times, options) as source, tempfile.TemporaryDirectory() as tmp:
        source.render(0)
        t = time.perf_counter()
        for k in range(1, len(source)):
            source.view.frame(float(source.samples["angle"][k]), {"reference": 0.5},
                              out=source.frame[: source.view_height])
        scene_fps = (len(source) - 1) / (time.perf_counter() - t)
        video = VideoWriter(Path(tmp) / "bench.mp4", width=width, height=height, fps=options.fps)
        t = time.perf_counter()
        for k in range(len(source)):
            video.write(source.render(k))
        video.close()
        fps = len(source) / (time.perf_counter() - t)
        return RenderBenchmark(fps, scene_fps, len(source), width, height, camera, source.view.gl_renderer)


def benchmark_render(frames: int = 120, *, width: int = 640, height: int = 480, camera: str = "front",
                     quick: bool = False) -> float:
    """Frames per second of the whole render pipeline at width × height (3D, heads-up, H.264
    encode and the file's close), over a synthetic run of `frames` frames (quick: 30 at most;
    `srarm-twin bench` calls it so)."""
    return measure_render(min(frames, 30) if quick else frames, width=width, height=height, camera=camera).fps
