"""Shared fixtures: the development data folder (skipped where absent), and the GL check.

`srarm_twin` is imported first so that it picks the OpenGL backend before anything imports
mujoco (MUJOCO_GL=egl where libEGL is installed). Where no offscreen context can be made
(no libEGL, no Mesa), the rendering and dm_control tests are not collected, and the header
of the test run says why.
"""

from __future__ import annotations

from pathlib import Path

import pytest

import srarm_twin  # noqa: F401 - before mujoco: chooses MUJOCO_GL
from srarm_twin.render.gl import GLUnavailableError, open_gl_context

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data"
GL_TESTS = ("test_render_*.py", "test_dmc_*.py")


def _gl_problem() -> str | None:
    try:
        open_gl_context(8, 8).free()
    except GLUnavailableError as exc:
        return str(exc)
    return None


GL_PROBLEM = _gl_problem()
collect_ignore_glob = list(GL_TESTS) if GL_PROBLEM else []


def pytest_report_header(config):
    if GL_PROBLEM:
        return f"rendering and dm_control tests not collected: {GL_PROBLEM}"
    return None


@pytest.fixture
def shared_data() -> Path:
    """../shared/data beside the clone; tests using it skip with a message where it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"development recordings not found at {SHARED_DATA} (only CI and dev machines have them)")
    return SHARED_DATA
