"""The frames show the arm where the log says it was: the link segmented by its colour, its
principal axis against the angle, through a pinhole model of the camera (not the renderer)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from PIL import Image
from render_support import angle_from_mask, orange_mask, project, wrap, write_log

from srarm_twin.core.params import load_params
from srarm_twin.logs.reader import load_run
from srarm_twin.render.run import render_keyframes
from srarm_twin.render.scene import ArmView

W, H = 640, 480
ANGLES = [-2.9, -2.0, -1.1, -0.4, 0.0, 0.35, 1.2, 2.1, 3.0]


@pytest.fixture(scope="module")
def view():
    with ArmView(load_params("thesis-square"), width=W, height=H, camera="front") as v:
        yield v


def _hinge_px(view: ArmView, body: str = "link") -> np.ndarray:
    mujoco.mj_kinematics(view.model, view.data)
    mujoco.mj_camlight(view.model, view.data)
    return project(view.model, view.data, "front", view.data.body(body).xpos, view.width, view.height)


def test_hinge_projects_where_the_hub_is_drawn(view):
    img = view.frame(0.0)
    hub = orange_mask(img)
    hinge = _hinge_px(view)
    # the hub is a disc around the hinge: the orange pixels nearest the hinge surround it
    v, u = np.nonzero(hub)
    near = np.hypot(u - hinge[0], v - hinge[1]) < 12
    assert near.sum() > 50
    assert abs(u[near].mean() - hinge[0]) < 1.5


@pytest.mark.parametrize("angle", ANGLES)
def test_link_is_drawn_at_the_angle(view, angle):
    img = view.frame(angle)
    found = angle_from_mask(orange_mask(img), _hinge_px(view))
    assert abs(wrap(found - angle)) < math.radians(2.0), f"drawn at {math.degrees(found):.1f}°"


def test_positive_angle_swings_to_image_left(view):
    """q > 0 turns about +y: the tip moves to -x, which the front camera (along +y) shows left."""
    hinge = _hinge_px(view)
    v, u = np.nonzero(orange_mask(view.frame(1.0)))
    assert u.mean() < hinge[0] - 20


def test_reference_ghost_is_drawn_at_its_angle(view):
    link, ghost = -0.6, 1.4
    bare = view.frame(link).astype(int)
    with_ghost = view.frame(link, {"reference": ghost}).astype(int)
    changed = np.abs(with_ghost - bare).sum(axis=2) > 40
    found = angle_from_mask(changed, _hinge_px(view, "ghost_reference"))
    assert abs(wrap(found - ghost)) < math.radians(3.0)
    # hidden again at None or NaN: the frame is the bare one
    assert np.array_equal(view.frame(link, {"reference": float("nan")}), bare.astype(np.uint8))
    assert np.array_equal(view.frame(link, {"reference": None}), bare.astype(np.uint8))


def test_ghosts_leave_the_link_in_view(view):
    """The ghost sits behind the link, so the link's colour is the same with a ghost on it."""
    alone = orange_mask(view.frame(0.8))
    covered = orange_mask(view.frame(0.8, {"reference": 0.8, "compare": 0.8}))
    assert (alone & covered).sum() > 0.97 * alone.sum()


def test_keyframes_of_a_logged_run_show_the_logged_angles(tmp_path):
    t = np.arange(0, 3.0, 1e-3)
    q = 2.6 * np.sin(2 * np.pi * t / 3.0)
    log = write_log(tmp_path / "swing.mcap", q, reference=np.zeros_like(q))
    times = [0.3, 0.9, 1.4, 2.1, 2.6]
    paths = render_keyframes(log, tmp_path / "frames", times, width=W, height=H, hud=False,
                             strip_chart=False)
    truth = load_run(log)  # the log read independently of the renderer
    logged = np.interp(times, truth.time("/srarm/twin"), truth.field("/srarm/twin", "q"))
    with ArmView(load_params("thesis-square"), width=W, height=H) as v:
        hinge = _hinge_px(v)
    for path, expected in zip(paths, logged):
        img = np.asarray(Image.open(path).convert("RGB"))
        assert img.shape == (H, W, 3)
        found = angle_from_mask(orange_mask(img), hinge)
        assert abs(wrap(found - expected)) < math.radians(2.0), f"{path.name}: {math.degrees(found):.1f}°"


def test_link_has_the_runs_geometry():
    """A longer link in the parameters is drawn longer."""
    params = load_params("thesis-square")
    lengths = []
    for length in (0.2, 0.3):
        p = params.with_values({"link.length": length})
        with ArmView(p, width=320, height=240) as v:
            mask = orange_mask(v.frame(math.pi / 2))  # horizontal, to the image left
            hinge = _hinge_px(v)
            _, u = np.nonzero(mask)
            lengths.append(hinge[0] - u.min())
    assert lengths[1] / lengths[0] == pytest.approx(1.5, rel=0.08)


def test_unknown_camera_suggests_the_nearest():
    with pytest.raises(ValueError, match="did you mean 'front'"):
        ArmView(load_params("thesis-square"), camera="frnt")
