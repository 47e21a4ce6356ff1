"""Helpers for the render tests: small synthetic run logs and reading the link's angle off a frame."""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np

from srarm_twin.core.params import TwinParams, load_params
from srarm_twin.logs.runlog import RunLogger


def serial_frames(source, write) -> None:
    """Every frame of source drawn and written in turn on this thread: what the overlapped
    `render.run.write_frames` must give."""
    for k in range(len(source)):
        write(k, source.render(k))


def write_log(path: Path, q: np.ndarray, *, reference: np.ndarray | None = None, period: float = 1e-3,
              params: TwinParams | None = None, twin: bool = True) -> Path:
    """A run log as the project writes it, with the link at q (rad) per tick; reference in rad
    (default: q), measurement = q through the sensor scale, command = 2·error."""
    params = params or load_params("thesis-square")
    vpr, off = params.sensor.volts_per_rad, params.sensor.offset
    reference = q if reference is None else reference
    with RunLogger(path, period=period, metadata={"params": params.to_toml()}, writer="inline") as log:
        for k, (qk, rk) in enumerate(zip(q.tolist(), reference.tolist())):
            y, r = qk * vpr + off, rk * vpr + off
            truth = {"q": qk, "qdot": 0.0, "current": 0.0, "torque": 0.0} if twin else None
            log.record(k, r, y, 2.0 * (r - y), {"error": r - y}, truth)
        log.stopped(len(q), "completed", "")
    return path


def project(model: mujoco.MjModel, data: mujoco.MjData, camera: str, point: np.ndarray,
            width: int, height: int) -> np.ndarray:
    """Pixel (u right, v down) of a world point seen by a named camera: a plain pinhole model
    from the camera's pose and fovy, independent of the renderer."""
    cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    rot = data.cam_xmat[cid].reshape(3, 3)       # columns: camera x, y, z axes in the world
    pc = rot.T @ (np.asarray(point, float) - data.cam_xpos[cid])
    f = (height / 2) / math.tan(math.radians(model.cam_fovy[cid]) / 2)
    return np.array([width / 2 + f * pc[0] / -pc[2], height / 2 - f * pc[1] / -pc[2]])


def orange_mask(img: np.ndarray) -> np.ndarray:
    """Pixels of the link's material (link_metal, rgba 0.85 0.45 0.10) under any lighting."""
    r, g, b = (img[..., i].astype(float) for i in range(3))
    return (r > 60) & (r > 1.45 * g) & (g > 1.8 * b + 4)


def angle_from_mask(mask: np.ndarray, hinge_uv: np.ndarray) -> float:
    """The arm angle (rad, 0 hanging down, positive swinging to image left for the front
    camera, which looks along +y) from the principal axis of the masked pixels, pointed away
    from the hinge."""
    v, u = np.nonzero(mask)
    if u.size < 20:
        raise AssertionError(f"only {u.size} pixels found")
    pts = np.c_[u, v].astype(float)
    centre = pts.mean(axis=0)
    _, vecs = np.linalg.eigh(np.cov((pts - centre).T))
    axis = vecs[:, -1]
    if axis @ (centre - hinge_uv) < 0:
        axis = -axis
    # tip offset in the world (-L sin q, -L cos q) in x-z; image u follows +x, v follows -z
    return math.atan2(-axis[0], axis[1])


def wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi
