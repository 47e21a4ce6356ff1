"""Overlapped rendering (GL on the caller's thread, heads-up, chart and encoding on a writer
thread) gives the serial path's frames pixel for pixel, in order, and stops at a failure; the
heads-up's cached glyphs draw what Pillow draws."""

from __future__ import annotations

import av
import numpy as np
import pytest
from PIL import Image, ImageDraw
from render_support import serial_frames, write_log

from srarm_twin.render.overlay import BLUE, ORANGE, WHITE, HeadsUp
from srarm_twin.render.run import FrameSource, RenderOptions, render_run, write_frames
from srarm_twin.render.source import Trajectory, load_replay

W, H = 160, 120


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    t = np.arange(3000) * 1e-3
    q = 1.2 * np.sin(2 * np.pi * t / 1.5)
    ref = np.where(np.sin(2 * np.pi * t / 1.5) >= 0, 1.0, -1.0)
    return write_log(tmp_path_factory.mktemp("overlap") / "run.mcap", q, reference=ref)


def _frames(log, overlap: bool, depth: int = 3) -> list[np.ndarray]:
    replay = load_replay(log)
    options = RenderOptions(width=W, height=H, fps=20, strip_chart=True)
    compare = Trajectory(replay.angle.t, -replay.angle.angle, "mirror")
    got, order = [], []
    with FrameSource(replay, options.frame_times(replay), options, compare) as source:
        def keep(k, frame):
            order.append(k)
            got.append(frame.copy())

        if overlap:
            write_frames(source, keep, depth=depth)
        else:
            serial_frames(source, keep)
        assert order == list(range(len(source)))
    return got


@pytest.mark.parametrize("depth", [2, 3])
def test_overlapped_frames_are_the_serial_frames(log, depth):
    serial, overlapped = _frames(log, False), _frames(log, True, depth)
    assert len(serial) == len(overlapped) == 60  # 3 s at 20 fps
    for k, (a, b) in enumerate(zip(serial, overlapped)):
        assert np.array_equal(a, b), f"frame {k} differs"
    assert not np.array_equal(serial[0], serial[15])  # the frames are not all alike


def test_overlapped_video_decodes_to_the_serial_video(log, tmp_path, monkeypatch):
    videos = [render_run(log, tmp_path / "overlapped.mp4", fps=10, width=W, height=H)]
    monkeypatch.setattr("srarm_twin.render.run.write_frames", serial_frames)
    videos.insert(0, render_run(log, tmp_path / "serial.mp4", fps=10, width=W, height=H))
    decoded = []
    for path in videos:
        with av.open(str(path)) as container:
            decoded.append([f.to_ndarray(format="rgb24") for f in container.decode(video=0)])
    assert len(decoded[0]) == len(decoded[1]) == 30
    assert all(np.array_equal(a, b) for a, b in zip(*decoded))


@pytest.mark.parametrize("frames", [serial_frames, write_frames])
def test_a_failed_write_is_raised_and_no_frame_is_written_after_it(log, frames):
    replay = load_replay(log)
    options = RenderOptions(width=W, height=H, fps=20)
    written = []

    def write(k, frame):
        if k == 4:
            raise OSError("disk full")
        written.append(k)

    with FrameSource(replay, options.frame_times(replay), options) as source, \
            pytest.raises(OSError, match="disk full"):
        frames(source, write)
    assert written == [0, 1, 2, 3]


def test_overlap_needs_two_buffers(log):
    replay = load_replay(log)
    options = RenderOptions(width=W, height=H)
    with FrameSource(replay, options.frame_times(replay)[:2], options) as source, \
            pytest.raises(ValueError, match=">= 2 frame buffers"):
        write_frames(source, lambda k, f: None, depth=1)


def _pillow_heads_up(hud: HeadsUp, frame: np.ndarray, lines) -> None:
    """The heads-up drawn with Pillow's ImageDraw.text, as HeadsUp did before caching glyphs."""
    w = min(hud.box_width, frame.shape[1])
    h = min(hud.pad * 2 + hud.line * len(lines), frame.shape[0])
    region = frame[:h, :w]
    region //= 2
    image = Image.fromarray(region)
    draw = ImageDraw.Draw(image)
    for i, (label, value, colour) in enumerate(lines):
        y = hud.pad + i * hud.line
        draw.text((hud.pad, y), label, font=hud.font, fill=colour)
        draw.text((hud.pad + hud.label_px, y), value, font=hud.font, fill=WHITE)
    region[...] = np.asarray(image)


@pytest.mark.parametrize(("height", "width"), [(120, 160), (480, 640), (1080, 1440), (240, 90)])
def test_heads_up_draws_what_pillow_draws(height, width):
    rng = np.random.default_rng(height)
    hud = HeadsUp(height)
    for value in ("    12.35 s  ×2", "  +72.0°   +4.000 V", "      –      – ", "  -3.1°   -0.123 V"):
        lines = [("t", value, WHITE), ("ref", value[::-1], BLUE), ("angle", value, ORANGE)]
        frame = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
        ours, pillow = frame.copy(), frame.copy()
        hud.draw(ours, lines)
        _pillow_heads_up(hud, pillow, lines)
        assert np.array_equal(ours, pillow), value
        assert not np.array_equal(ours, frame)
