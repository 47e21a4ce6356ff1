"""Videos of runs: duration, frame rate, size and codec read back with PyAV; clip options; CLI."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import av
import numpy as np
import pytest
from render_support import write_log

from srarm_twin.cli import main
from srarm_twin.experiments.experiment import RunConfig, run_experiment
from benchmarks.render import BareRenderer, measure_render
from srarm_twin.render.run import FrameSource, RenderOptions, render_run
from srarm_twin.render.source import load_replay
from srarm_twin.render.encoder import VideoWriter

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def run20(tmp_path_factory) -> Path:
    """A 20 s thesis square-wave run on the twin, as `srarm-twin run` writes it."""
    out = tmp_path_factory.mktemp("run20")
    return run_experiment(RunConfig(scenario="square", duration=20.0, out=out, plots=False)).log_path


def probe_video(path: Path) -> tuple[int, float, float]:
    """(frames decoded, duration s, average fps) of a video's first stream, read back with PyAV."""
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        frames = sum(1 for _ in container.decode(stream))
        return frames, float(stream.duration * stream.time_base), float(stream.average_rate)


def test_video_of_a_20_s_run_has_its_duration_rate_and_size(run20, tmp_path):
    out = render_run(run20, tmp_path / "run.mp4", fps=15, width=160, height=120, progress=False)
    with av.open(str(out)) as container:
        stream = container.streams.video[0]
        assert stream.codec_context.name == "h264"
        assert stream.codec_context.pix_fmt == "yuv420p"
        assert (stream.width, stream.height) == (160, 120)
        assert stream.average_rate == 15
        assert float(stream.duration * stream.time_base) == pytest.approx(20.0, abs=1 / 15)
        frames = [f.to_ndarray(format="rgb24") for f in container.decode(stream)]
    assert len(frames) == 300
    # the arm moves: the square wave's first swing changes the picture
    assert np.abs(frames[0].astype(int) - frames[60].astype(int)).mean() > 0.5


def test_start_end_and_speed_set_the_clip(run20, tmp_path):
    out = render_run(run20, tmp_path / "clip.mp4", fps=10, width=160, height=120, start=5, end=9, speed=2,
                     strip_chart=True, progress=False)
    frames, duration, fps = probe_video(out)
    assert frames == 20  # 4 s of run at 2x: 2 s of video at 10 fps
    assert duration == pytest.approx(2.0, abs=0.1)
    assert fps == 10


def test_compare_ghost_from_another_run_and_default_output(run20, tmp_path):
    log = tmp_path / "copy.mcap"
    log.write_bytes(run20.read_bytes())
    out = render_run(log, fps=10, width=160, height=120, end=1.0, compare=run20, progress=False)
    assert out == tmp_path / "copy.mp4"
    assert probe_video(out)[0] == 10


def test_hardware_style_log_without_twin_truth(tmp_path):
    """A log without /srarm/twin (a real rig) is drawn from the measured volts."""
    q = np.linspace(0, 1, 500)
    log = write_log(tmp_path / "hw.mcap", q, twin=False)
    out = render_run(log, tmp_path / "hw.mp4", fps=10, width=160, height=120, progress=False)
    assert probe_video(out)[0] == 5


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"width": 161}, "even number of pixels"),
    ({"fps": 0}, "fps must be"),
    ({"speed": -1}, "speed must be"),
    ({"start": 3, "end": 2}, "end .* must be after start"),
    ({"end": 99}, "must lie within the run's"),
    ({"camera": "side"}, "no camera named 'side'"),
])
def test_bad_options_are_refused_before_writing(run20, tmp_path, kwargs, match):
    with pytest.raises(ValueError, match=match):
        render_run(run20, tmp_path / "x.mp4", progress=False, **kwargs)
    assert list(tmp_path.iterdir()) == []


def test_writer_refuses_odd_sizes_and_other_containers(tmp_path):
    with pytest.raises(RuntimeError, match="even width and height"):
        VideoWriter(tmp_path / "a.mp4", width=161, height=120)
    with pytest.raises(RuntimeError, match="ending in .mp4"):
        VideoWriter(tmp_path / "a.avi", width=160, height=120)


def test_cli_renders_and_reports_bad_input_in_one_line(run20, tmp_path, capsys):
    out = tmp_path / "cli.mp4"
    args = ["render", str(run20), "-o", str(out), "--width", "160", "--height", "120", "--fps", "10",
            "--end", "0.5", "--camera"]
    done = subprocess.run([sys.executable, "-m", "srarm_twin", *args, "oblique"], capture_output=True, text=True,
                          cwd=ROOT, timeout=120)
    assert done.returncode == 0, done.stderr
    assert probe_video(out)[0] == 5
    assert main(args + ["obliq", "--force"]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        "srarm-twin render: error: no camera named 'obliq'; did you mean 'oblique'? (cameras: front, oblique, close)"]
    assert main(["render", str(run20), "--mapping", "m.toml"]) == 2
    assert "give --compare too" in capsys.readouterr().err


def test_benchmark_renders_a_real_log_against_the_bare_renderer():
    b = measure_render(0.5, repeats=2, width=160, height=120)
    assert b.frames == 15 and len(b.ours_s) == len(b.bare_s) == 2  # 0.5 s of run at 30 fps, both sides
    assert b.fps == pytest.approx(15 / np.median(b.ours_s)) and b.fps > 0
    assert b.ratio == pytest.approx(np.median([bare / ours for bare, ours in zip(b.bare_s, b.ours_s)]))
    with pytest.raises(ValueError, match="repeats must be >= 1"):
        measure_render(0.5, repeats=0)


def test_bare_renderer_of_the_benchmark_draws_the_same_scene(run20):
    """The baseline is the same work: mujoco.Renderer's pixels are the 3D view's, frame for frame."""
    replay = load_replay(run20)
    options = RenderOptions(width=160, height=120, fps=2, end=3.0, hud=False)
    bare, frames = BareRenderer(replay, options), []
    bare.run(keep=frames)
    with FrameSource(replay, options.frame_times(replay), options) as source:
        ours = [source.render(k).copy() for k in range(len(source))]
    assert len(frames) == len(ours) == 6
    assert all(np.array_equal(a, b) for a, b in zip(frames, ours))
    assert not np.array_equal(ours[0], ours[3])  # the arm has moved: the angles are the log's


def test_encoded_video_stays_close_to_the_drawn_frames(run20, tmp_path):
    """x264's speed preset keeps the picture: decoded frames within 40 dB PSNR of those drawn,
    taken through yuv420p (the chroma the format keeps), and the frame count is the one written."""
    replay = load_replay(run20)
    options = RenderOptions(width=320, height=240, fps=10, end=4.0, strip_chart=True)
    with FrameSource(replay, options.frame_times(replay), options) as source, \
            VideoWriter(tmp_path / "q.mp4", width=320, height=240, fps=10) as video:
        drawn = []
        for k in range(len(source)):
            drawn.append(source.render(k).copy())
            video.write(drawn[-1])
    with av.open(str(tmp_path / "q.mp4")) as container:
        decoded = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
    assert len(decoded) == len(drawn) == 40
    for k, (d, f) in enumerate(zip(decoded, drawn)):
        ref = av.VideoFrame.from_ndarray(f, format="rgb24").reformat(format="yuv420p").to_ndarray(format="rgb24")
        mse = np.mean((d.astype(float) - ref) ** 2)
        assert 10 * np.log10(255 ** 2 / max(mse, 1e-9)) > 40, f"frame {k}"
