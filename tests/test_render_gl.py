"""Without a GL backend: one clear line, a non-zero exit, and no video; a render that fails
midway leaves no partial file and does not touch an older video at the same path."""

from __future__ import annotations

import ctypes.util
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from render_support import serial_frames, write_log

from srarm_twin.render import gl
from srarm_twin.cli import main
from srarm_twin.render.run import FrameSource, render_run
from srarm_twin.render.gl import GLUnavailableError

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def log(tmp_path_factory) -> Path:
    q = np.linspace(0.0, 1.5, 2000)
    return write_log(tmp_path_factory.mktemp("gl") / "run.mcap", q)


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.suffix in (".mp4", ".part") or ".part" in p.name)


_SCRIPT = """
import sys
from srarm_twin.cli import main
log, out, run_dir = sys.argv[1:]
rc_render = main(["render", log, "-o", out, "--width", "160", "--height", "120"])
rc_run = main(["run", "--scenario", "step", "--duration", "0.2", "--no-plots", "--out", run_dir])
print(rc_render, rc_run)
"""


def test_bogus_backend_is_one_clear_line_and_other_commands_still_work(log, tmp_path):
    """MUJOCO_GL=bogus makes `import mujoco` itself fail; the package sets it aside so the
    render command says what to do in one line and `run` works."""
    out = tmp_path / "out.mp4"
    env = {**os.environ, "MUJOCO_GL": "bogus"}
    done = subprocess.run([sys.executable, "-c", _SCRIPT, str(log), str(out), str(tmp_path / "run")],
                          capture_output=True, text=True, env=env, cwd=ROOT, timeout=180)
    assert done.stdout.splitlines()[-1].split() == ["2", "0"], done.stderr
    errors = [line for line in done.stderr.splitlines() if "error" in line]
    progress = re.compile(r"^\S+: \d+ % \(")  # a run past a second off a terminal says how far it is
    others = [line for line in done.stderr.splitlines() if line.strip() and line not in errors
              and not progress.match(line)]
    assert others == [], done.stderr
    assert len(errors) == 1
    assert errors[0].startswith("srarm-twin render: error: MUJOCO_GL='bogus' is not an OpenGL backend")
    assert "apt install libegl1 libgl1-mesa-dri" in errors[0]
    assert _leftovers(tmp_path) == []
    assert (tmp_path / "run" / "run.mcap").is_file()


@pytest.mark.parametrize("gl", ["glfw"] + (["osmesa"] if ctypes.util.find_library("OSMesa") is None else []))
def test_unusable_backend_is_one_clear_line_and_no_video(log, tmp_path, monkeypatch, capsys, gl):
    monkeypatch.setenv("MUJOCO_GL", gl)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["render", str(log), "-o", str(tmp_path / "out.mp4"), "--width", "160", "--height", "120"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith(f"srarm-twin render: error: MUJOCO_GL={gl}")
    assert "apt install" in lines[0]
    assert _leftovers(tmp_path) == []


def test_rejected_backend_raises_in_process(monkeypatch):
    monkeypatch.setattr(gl, "rejected_backend", ("bogus", "is not an OpenGL backend MuJoCo knows"))
    with pytest.raises(GLUnavailableError, match="MUJOCO_GL='bogus' is not an OpenGL backend"):
        gl.open_gl_context(64, 48)


@pytest.mark.parametrize("overlap", [False, True])
@pytest.mark.parametrize("stage", ["draw_view", "decorate"])  # the GL thread's part, the writer's
def test_failure_midway_leaves_no_partial_video(log, tmp_path, monkeypatch, stage, overlap):
    out = tmp_path / "run.mp4"
    out.write_bytes(b"an older video")
    original = getattr(FrameSource, stage)

    def failing(self, k, frame):
        if k == 5:
            raise RuntimeError("disk on fire")
        return original(self, k, frame)

    monkeypatch.setattr(FrameSource, stage, failing)
    if not overlap:
        monkeypatch.setattr("srarm_twin.render.run.write_frames", serial_frames)
    with pytest.raises(RuntimeError, match="disk on fire"):
        render_run(log, out, width=160, height=120, progress=False)
    assert out.read_bytes() == b"an older video"
    assert _leftovers(tmp_path) == ["run.mp4"]
