"""The Foxglove side of the log: transforms at the logged angle, a scene that persists, real geometry."""

from __future__ import annotations

import json
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from srarm_twin.logs import foxglove
from srarm_twin.experiments.experiment import RunConfig, run_experiment
from srarm_twin.plant.model import compile_model
from srarm_twin.core.params import load_params
from srarm_twin.logs.reader import load_run

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("fox")
    # lab-arm: a sensor with an offset-free but non-ideal chain; sine: the arm actually moves
    outcome = run_experiment(RunConfig(scenario="sine", params="lab-arm", duration=2.0, seed=1, out=out,
                                       plots=False, command_line="test"))
    return load_run(outcome.log_path)


def _rotate_y(q: np.ndarray, vec: tuple[float, float, float]) -> np.ndarray:
    """Rotate vec by the quaternion (0, sin(q/2), 0, cos(q/2)) the long way: q v q*."""
    x, y, z = vec
    out = []
    for qi in np.atleast_1d(q):
        w, b = math.cos(qi / 2), math.sin(qi / 2)
        # quaternion product with (0, b, 0, w) — written out, not via srarm_twin
        r = np.array([[1 - 2 * b * b, 0, 2 * w * b], [0, 1, 0], [-2 * w * b, 0, 1 - 2 * b * b]])
        out.append(r @ np.array([x, y, z]))
    return np.array(out)


def test_transform_quaternion_is_the_measured_angle(run):
    params = run.params()
    volts = run["/srarm/measurement"]["volts"]
    q = (volts - params.sensor.offset) / params.sensor.volts_per_rad
    tf = run["/srarm/transform"]
    assert np.ptp(q) > 0.1, "the arm should move in this run"
    np.testing.assert_array_equal(tf["rotation.y"], np.sin(q / 2))
    np.testing.assert_array_equal(tf["rotation.w"], np.cos(q / 2))
    assert not tf["rotation.x"].any() and not tf["rotation.z"].any()
    assert set(tf["parent_frame_id"]) == {"world"} and set(tf["child_frame_id"]) == {"link"}
    # the angle the quaternion encodes, recovered the textbook way
    np.testing.assert_allclose(2 * np.arctan2(tf["rotation.y"], tf["rotation.w"]), q, atol=1e-12)


def test_true_transform_follows_the_twin_and_timestamps_are_log_times(run):
    q_true = run["/srarm/twin"]["q"]
    tf = run["/srarm/transform_true"]
    np.testing.assert_array_equal(tf["rotation.y"], np.sin(q_true / 2))
    assert set(tf["child_frame_id"]) == {"link_true"}
    ns = run.log_times_ns["/srarm/transform"]
    np.testing.assert_array_equal(run["/srarm/transform"]["timestamp.sec"] * 1_000_000_000
                                  + run["/srarm/transform"]["timestamp.nsec"], ns)
    np.testing.assert_array_equal(ns, np.arange(len(ns)) * 1_000_000)


def test_link_tip_in_foxglove_is_where_mujoco_puts_it(run):
    """The transform's hinge and rotation sense agree with the MJCF: MuJoCo's tip site at the
    twin's angle equals hinge + R(q)·(0, 0, -length) from the logged quaternion."""
    params = run.params()
    model = compile_model(params)
    data = mujoco.MjData(model)
    tf = run["/srarm/transform_true"]
    hinge = np.array([tf["translation.x"][0], tf["translation.y"][0], tf["translation.z"][0]])
    np.testing.assert_allclose(hinge, model.body("base").pos)
    for k in (0, len(tf["rotation.y"]) // 2, -1):
        q = run["/srarm/twin"]["q"][k]
        data.qpos[model.joint("hinge").qposadr[0]] = q
        mujoco.mj_kinematics(model, data)
        q_from_tf = 2 * math.atan2(tf["rotation.y"][k], tf["rotation.w"][k])
        tip = hinge + _rotate_y(q_from_tf, (0.0, 0.0, -params.link.length))[0]
        np.testing.assert_allclose(tip, data.site("tip").xpos, atol=1e-9)
    # right-hand rule about +y with q = 0 straight down (as MuJoCo agrees just above)
    assert _rotate_y(0.3, (0, 0, -1))[0][0] < 0  # so a positive angle swings the tip toward -x


def test_hinge_constant_matches_the_mjcf():
    spec = mujoco.MjSpec.from_file(str(ROOT / "models" / "srarm.xml"))
    assert tuple(spec.body("base").pos) == foxglove.HINGE


def test_scene_persists_and_is_sized_from_the_parameters(run):
    params = run.params()
    scene = run["/srarm/scene"]
    assert run.time("/srarm/scene")[0] == 0.0
    first = scene["entities"][0]
    by_id = {e["id"]: e for e in first}
    assert set(by_id) == {"base", "link", "link_true"}
    for e in first:
        assert e["lifetime"] == {"sec": 0, "nsec": 0} and e["frame_locked"] is True
    assert by_id["link"]["frame_id"] == "link" and by_id["base"]["frame_id"] == "world"
    bar = by_id["link"]["cubes"][0]
    assert bar["size"] == {"x": params.link.thickness, "y": params.link.width, "z": params.link.length}
    assert bar["pose"]["position"] == {"x": 0.0, "y": 0.0, "z": -params.link.length / 2}
    assert by_id["link_true"]["cubes"][0]["color"]["a"] < 1.0


def test_schemas_are_foxglove_names_with_their_required_fields():
    ft = foxglove.frame_transform_schema()
    assert ft["title"] == "foxglove.FrameTransform"
    assert ft["required"] == ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"]
    assert ft["properties"]["rotation"]["required"] == ["x", "y", "z", "w"]
    su = foxglove.scene_update_schema()
    assert su["title"] == "foxglove.SceneUpdate" and su["required"] == ["deletions", "entities"]
    entity = su["properties"]["entities"]["items"]
    assert entity["title"] == "foxglove.SceneEntity"
    assert set(entity["required"]) == {"timestamp", "frame_id", "id", "lifetime", "frame_locked", "metadata",
                                       "arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts",
                                       "models"}
    cube = entity["properties"]["cubes"]["items"]
    assert cube["title"] == "foxglove.CubePrimitive" and cube["required"] == ["pose", "size", "color"]


def test_builders():
    assert foxglove.stamp(12_345_000_001) == {"sec": 12, "nsec": 345_000_001}
    with pytest.raises(ValueError, match=">= 0 ns"):
        foxglove.stamp(-1)
    x, y, z, w = foxglove.quaternion_about_y(math.pi / 2)
    assert (x, z) == (0.0, 0.0) and math.isclose(y, math.sqrt(0.5)) and math.isclose(w, math.sqrt(0.5))
    tpl = foxglove.frame_transform_template("world", "link", foxglove.HINGE)
    msg = json.loads(tpl % (3, 5, 0.25, 0.5))
    assert msg == foxglove.frame_transform(3_000_000_005, "world", "link", foxglove.HINGE, (0.0, 0.25, 0.0, 0.5))
    with pytest.raises(ValueError, match="quotes"):
        foxglove.frame_transform_template('wor"ld', "link", foxglove.HINGE)
    geom = foxglove.ArmGeometry.from_params(load_params("thesis-square"))
    assert geom.angle(10.0) == pytest.approx(math.pi)


def test_layout_file_names_the_logged_topics():
    layout = json.loads((ROOT / "foxglove" / "srarm-layout.json").read_text())
    text = json.dumps(layout)
    for path in ("/srarm/reference.volts", "/srarm/measurement.volts", "/srarm/command.volts", "/srarm/scene"):
        assert path in text
