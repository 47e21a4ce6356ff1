"""Shared fixtures: the development data folder (skipped where absent) and small helpers."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data"


@pytest.fixture
def shared_data() -> Path:
    """../shared/data beside the clone; tests using it skip with a message where it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"development recordings not found at {SHARED_DATA} (only CI and dev machines have them)")
    return SHARED_DATA
