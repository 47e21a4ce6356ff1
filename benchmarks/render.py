"""The render rows of `srarm-twin bench`: `srarm-twin render` of a real run's log against a bare
`mujoco.Renderer` of the same scene, interleaved in this process.

  b = measure_render(seconds=10)                 # RenderBenchmark(fps=…, bare_fps=…, ratio=…)
  rows = benchmark_render(quick=True)            # the rows render.fps and render.ratio

The log is made by the twin (`run_experiment`, the square-wave scenario on thesis-square,
--no-plots) in a scratch folder, outside the timing. Each repeat times, in turn (the order
alternating):

- ours: `render_run(log, video)` from the log's path to the closed MP4, at 640×480 and 30 fps:
  reading the log, building the scene and its GL context, the frames (3D view, heads-up,
  H.264) and the file's close;
- bare: a `mujoco.Renderer` opened on the same compiled scene (the model `ArmView` builds from
  the log's parameters, with the same ghost, camera, size, shadows and multisampling), and per
  frame the link and ghost set to the same angles, `mj_kinematics`, `mj_camlight`,
  `update_scene`, `render` reading the pixels (the 3D view's pixels exactly: see the tests).
  Its angles are sampled from the log before the clock starts.

fps = frames / ours; ratio = bare seconds / ours seconds of the same repeat (median over
repeats); the process's CPU seconds of each side are kept beside them (their ratio is what
the wall ratio tends to where other work saturates the cores). `quick` renders a shorter log (3 s against 10 s; 3 repeats against 5), the same
work per frame.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from benchmarks.report import Row
from srarm_twin.render.run import FrameSource, RenderOptions, render_run
from srarm_twin.render.source import Replay, load_replay

FULL_SECONDS, QUICK_SECONDS = 10.0, 3.0  # s of run: 300 and 90 frames
FULL_REPEATS, QUICK_REPEATS = 5, 3
COMMAND = "srarm-twin bench --json --only render"


@dataclass(frozen=True)
class RenderBenchmark:
    """One measurement: wall seconds (per repeat) of ours (`render_run` end to end) and of the
    bare Renderer, and the CPU seconds of this process over each (all threads, llvmpipe's
    included); frames per clip; the frame size, camera and GL_RENDERER; the log's run length, s."""

    ours_s: tuple[float, ...]
    bare_s: tuple[float, ...]
    ours_cpu_s: tuple[float, ...]
    bare_cpu_s: tuple[float, ...]
    frames: int
    width: int
    height: int
    camera: str
    renderer: str
    run_seconds: float

    @property
    def fps(self) -> float:
        return self.frames / statistics.median(self.ours_s)

    @property
    def bare_fps(self) -> float:
        return self.frames / statistics.median(self.bare_s)

    @property
    def ratios(self) -> tuple[float, ...]:
        """ours fps / bare fps of each repeat (the two of a repeat ran back to back)."""
        return tuple(b / o for b, o in zip(self.bare_s, self.ours_s))

    @property
    def ratio(self) -> float:
        return statistics.median(self.ratios)

    @property
    def cpu_ratio(self) -> float:
        """Median of bare CPU s / ours CPU s: what the ratio tends to where the cores are saturated."""
        return statistics.median(b / o for b, o in zip(self.bare_cpu_s, self.ours_cpu_s))


def make_run_log(seconds: float, folder: Path) -> Path:
    """A real run's log: the twin on the square-wave scenario (thesis-square), `seconds` long,
    as `srarm-twin run --scenario square --preset thesis-square --no-plots` writes it."""
    from srarm_twin.experiments.experiment import RunConfig, run_experiment

    config = RunConfig(scenario="square", params="thesis-square", duration=seconds, seed=0, plots=False,
                       out=folder, command_line="srarm-twin bench")
    outcome = run_experiment(config)
    if not outcome.result.completed:
        raise RuntimeError(f"the benchmark's run stopped early: {outcome.result.detail}")
    return outcome.log_path


class BareRenderer:
    """`mujoco.Renderer` on the scene `FrameSource` draws for replay: same compiled model (ghost
    arm, offscreen size), camera, shadows and multisampling; the frames' angles sampled up front."""

    def __init__(self, replay: Replay, options: RenderOptions) -> None:
        times = options.frame_times(replay)
        with FrameSource(replay, times, options) as source:
            source.render(0)  # leaves view.option showing the reference ghost, as in every frame of a twin run
            view = source.view
            self.model, self.camera, self.shadows = view.model, view.camera_name, view.shadows
            self.option, self.renderer_name = view.option, view.gl_renderer
            self.qadr = (view.qpos_address("hinge"), view.qpos_address("ghost_reference_hinge"))
            self.angles = np.c_[source.samples["angle"], np.nan_to_num(source.samples["reference_angle"])]
        self.width, self.height = options.width, options.height

    def __len__(self) -> int:
        return len(self.angles)

    def run(self, keep: list[np.ndarray] | None = None) -> float:
        """Seconds to open the Renderer and render every frame, reading its pixels (into keep,
        copies, top row first, where given)."""
        import mujoco  # after srarm_twin: mujoco.Renderer takes its GL backend from MUJOCO_GL at import

        t0 = time.perf_counter()
        renderer = mujoco.Renderer(self.model, self.height, self.width)
        try:
            renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = self.shadows
            data, pixels = mujoco.MjData(self.model), np.empty((self.height, self.width, 3), np.uint8)
            for link, ghost in self.angles:
                data.qpos[self.qadr[0]], data.qpos[self.qadr[1]] = link, ghost
                mujoco.mj_kinematics(self.model, data)
                mujoco.mj_camlight(self.model, data)
                renderer.update_scene(data, camera=self.camera, scene_option=self.option)
                renderer.render(out=pixels)
                if keep is not None:
                    keep.append(pixels.copy())
        finally:
            renderer.close()
        return time.perf_counter() - t0


def measure_render(seconds: float = FULL_SECONDS, *, repeats: int = 3, width: int = 640, height: int = 480,
                   camera: str = "front", progress: Callable[[str], None] | None = None) -> RenderBenchmark:
    """Render a `seconds`-long twin run's log at 30 fps, width × height, `repeats` times against
    the bare Renderer, interleaved (see the module docstring)."""
    if repeats < 1 or not seconds > 0:
        raise ValueError(f"repeats must be >= 1 and seconds > 0, got {repeats}, {seconds}")
    options = RenderOptions(width=width, height=height, camera=camera)
    with tempfile.TemporaryDirectory(prefix="srarm-bench-render-") as tmp:
        log = make_run_log(seconds, Path(tmp) / "run")
        bare = BareRenderer(load_replay(log), options)
        video = Path(tmp) / "run.mp4"
        wall: dict[str, list[float]] = {"ours": [], "bare": []}
        cpu: dict[str, list[float]] = {"ours": [], "bare": []}
        for i in range(repeats):
            if progress:
                progress(f"render {seconds:g} s of run, repeat {i + 1}/{repeats}")
            for name in (("ours", "bare") if i % 2 == 0 else ("bare", "ours")):
                c0 = time.process_time()
                if name == "ours":
                    t0 = time.perf_counter()
                    render_run(log, video, width=width, height=height, camera=camera)
                    wall["ours"].append(time.perf_counter() - t0)
                else:
                    wall["bare"].append(bare.run())
                cpu[name].append(time.process_time() - c0)
    return RenderBenchmark(tuple(wall["ours"]), tuple(wall["bare"]), tuple(cpu["ours"]), tuple(cpu["bare"]),
                           len(bare), width, height, camera, bare.renderer_name, seconds)


def benchmark_render(quick: bool = False) -> list[Row]:
    """The bench's render rows: render.fps (target >= 30) and render.ratio to the bare Renderer
    (target >= 0.8), over a 10 s run's log, 5 interleaved repeats (quick: 3 s, 3 repeats)."""
    b = measure_render(QUICK_SECONDS if quick else FULL_SECONDS, repeats=QUICK_REPEATS if quick else FULL_REPEATS)
    what = (f"`srarm-twin render` of a {b.run_seconds:g} s twin run's log ({b.frames} frames, {b.width}×{b.height}, "
            f"30 fps, {b.camera} camera, {b.renderer or 'unknown GL renderer'}), end to end from the log's path "
            f"to the closed MP4 (reading the log, scene, frames, encoding)")
    command = COMMAND + (" --quick" if quick else "")
    return [
        Row("render.fps", "render a run's log, 640×480", "fps", [b.frames / s for s in b.ours_s],
            f"{what}; the bare Renderer of the same scene made {b.bare_fps:.1f} fps in the same repeats",
            target=(">=", 30.0), command=command),
        Row("render.ratio", "render a run's log vs bare mujoco.Renderer", "×", b.ratios,
            f"{what}; vs a bare mujoco.Renderer of the same scene (opened, then per frame the same angles, "
            f"update_scene, render reading the pixels; median {b.bare_fps:.1f} fps), {len(b.ratios)} "
            f"interleaved repeats; CPU seconds of the process, bare / ours: {b.cpu_ratio:.2f}",
            target=(">=", 0.8), command=command),
    ]
