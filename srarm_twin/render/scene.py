"""The arm on its bench, drawn offscreen at given angles, with translucent ghost arms.

  with ArmView(params, width=640, height=480, camera="front") as view:
      rgb = view.frame(0.8, ghosts={"reference": 1.0})      # (480, 640, 3) uint8, top row first
"""

from __future__ import annotations

import ctypes
import dataclasses
import math
from collections.abc import Mapping
from contextlib import AbstractContextManager, suppress
from dataclasses import dataclass

import mujoco
import numpy as np

from srarm_twin.plant.model import build_spec
from srarm_twin.core.params import TwinParams
from srarm_twin.render.gl import GLUnavailableError, open_gl_context
from srarm_twin.core.userinput import did_you_mean


@dataclass(frozen=True)
class Ghost:
    """A translucent arm: name (also its key in `ArmView.frame`), rgba colour."""

    name: str
    rgba: tuple[float, float, float, float]


REFERENCE = Ghost("reference", (0.20, 0.55, 1.00, 0.35))
COMPARE = Ghost("compare", (0.25, 0.90, 0.35, 0.35))
GHOSTS = (REFERENCE, COMPARE)
_FIRST_GHOST_GROUP = 3  # mjvOption shows geom groups 0-2 by default; the two ghosts use 3, 4


_GL_RENDERER = 0x1F01  # glGetString's name for the renderer string
_SOFTWARE = ("llvmpipe", "softpipe", "swrast", "software", "swiftshader")


def gl_renderer_name() -> str:
    """GL_RENDERER of the current context (e.g. "llvmpipe (LLVM 15.0.6, 256 bits)"), or "" if unknown."""
    try:
        from OpenGL import platform

        get_string = platform.PLATFORM.GL["glGetString"]  # a fresh ctypes function, typed here only
        get_string.restype, get_string.argtypes = ctypes.c_char_p, [ctypes.c_uint]
        name = get_string(_GL_RENDERER)
    except Exception:  # noqa: BLE001 - only a hint for the choice of settings
        return ""
    return name.decode(errors="replace") if name else ""


class SceneError(ValueError):
    """A render request the scene cannot serve (unknown camera or ghost, an angle that is not finite)."""


def scene_spec(params: TwinParams, ghosts: tuple[Ghost, ...] = GHOSTS, *, width: int = 640,
               height: int = 480) -> mujoco.MjSpec:
    """The bench scene of params (`build_spec(params, scene=True)`, no backlash) with each ghost a
    translucent copy of the link's geoms on its own hinge just behind it; offscreen buffer width × height px."""
    params = dataclasses.replace(params, gear=dataclasses.replace(params.gear, backlash=0.0))
    spec = build_spec(params, scene=True)
    spec.visual.global_.offwidth = width
    spec.visual.global_.offheight = height
    # a shadow map of twice the frame's longer side is as sharp as the frame can show
    fit = 1 << max(7, (2 * max(width, height) - 1).bit_length())
    spec.visual.quality.shadowsize = min(spec.visual.quality.shadowsize, fit)
    compiled = spec.compile()
    link_id = mujoco.mj_name2id(compiled, mujoco.mjtObj.mjOBJ_BODY, "link")
    link_geoms = [g for g in range(compiled.ngeom) if compiled.geom_bodyid[g] == link_id]
    # behind the link (+y, away from the front cameras), a little wider in the swing plane
    depth = 2 * float(compiled.geom_size[mujoco.mj_name2id(compiled, mujoco.mjtObj.mjOBJ_GEOM, "bar"), 1])
    pad = max(0.004, params.link.thickness)
    base = spec.body("base")
    for k, ghost in enumerate(ghosts):
        spec.add_material(name=f"ghost_{ghost.name}", rgba=list(ghost.rgba), specular=0.2, shininess=0.2)
        body = base.add_body(name=f"ghost_{ghost.name}", pos=[0.0, (k + 1) * (depth + 0.002), 0.0],
                             explicitinertial=True, mass=1e-3, inertia=[1e-6, 1e-6, 1e-6])
        body.add_joint(name=f"ghost_{ghost.name}_hinge", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0])
        for g in link_geoms:
            size = compiled.geom_size[g].copy()
            gtype = mujoco.mjtGeom(int(compiled.geom_type[g]))
            size[0] += pad / 2 if gtype == mujoco.mjtGeom.mjGEOM_BOX else pad / 4
            body.add_geom(
                name=f"ghost_{ghost.name}_{mujoco.mj_id2name(compiled, mujoco.mjtObj.mjOBJ_GEOM, g)}",
                type=gtype, size=size.tolist(), pos=compiled.geom_pos[g].tolist(),
                quat=compiled.geom_quat[g].tolist(), material=f"ghost_{ghost.name}",
                contype=0, conaffinity=0, group=_FIRST_GHOST_GROUP + k, castshadow=False,
            )
    return spec


class ArmView(AbstractContextManager):
    """Offscreen frames of the arm (MuJoCo's mjv/mjr renderer on a `gl.open_gl_context`); a
    context manager (``close()`` twice is harmless).

    width, height: px. camera: a camera of scene.xml ("front", "oblique", "close"). ghosts: the
    arms `frame` may show. samples: multisampling (0: off); None: 4 on a GPU, the scene's own (0) on
    a software rasteriser. shadows: the key light's; None: on a GPU only."""

    def __init__(self, params: TwinParams, *, width: int = 640, height: int = 480, camera: str = "front",
                 ghosts: tuple[Ghost, ...] = GHOSTS, samples: int | None = None,
                 shadows: bool | None = None) -> None:
        self.width, self.height, self.ghosts = width, height, tuple(ghosts)
        self.model = scene_spec(params, self.ghosts, width=width, height=height).compile()
        self.data = mujoco.MjData(self.model)
        cameras = [self.model.camera(i).name for i in range(self.model.ncam)]
        if camera not in cameras:
            hint = did_you_mean(camera, cameras)
            raise SceneError(f"no camera named {camera!r}{hint} (cameras: {', '.join(cameras)})")
        self.camera_name = camera
        self._qadr = {"link": self.qpos_address("hinge"),
                      **{g.name: self.qpos_address(f"ghost_{g.name}_hinge") for g in self.ghosts}}
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._camera.fixedcamid = cameras.index(camera)
        self.option = mujoco.MjvOption()  # what mjv_updateScene draws: no sites; ghost groups set per frame
        self.option.sitegroup[:] = 0
        self._perturb = mujoco.MjvPerturb()
        self._scene = mujoco.MjvScene(self.model, maxgeom=200)
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._pixels = np.empty((height, width, 3), dtype=np.uint8)
        self._context = None  # (close() in __del__ after a failed open below)
        self._gl = open_gl_context(width, height)
        self.gl_renderer = gl_renderer_name()
        self.software = any(w in self.gl_renderer.lower() for w in _SOFTWARE)
        if samples is None:
            samples = int(self.model.vis.quality.offsamples) if self.software else 4
        self.model.vis.quality.offsamples = samples
        self.shadows = (not self.software) if shadows is None else bool(shadows)
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = self.shadows
        try:
            self._context = mujoco.MjrContext(self.model, mujoco.mjtFontScale.mjFONTSCALE_50.value)
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._context)
        except Exception as exc:  # mujoco.FatalError and friends: the context cannot render
            self.close()
            raise GLUnavailableError(f"MuJoCo could not set up rendering on this OpenGL context: {exc}") from exc

    def qpos_address(self, joint: str) -> int:
        """The qpos index of a hinge of the scene ("hinge": the link, "ghost_<name>_hinge")."""
        return int(self.model.joint(joint).qposadr[0])

    def frame(self, angle: float, ghosts: Mapping[str, float | None] | None = None,
              out: np.ndarray | None = None) -> np.ndarray:
        """The picture with the link at angle (rad, 0 hanging down) and each named ghost at its
        angle (rad; missing, None or NaN: hidden). out: (height, width, 3) uint8 to fill."""
        if self._context is None:
            raise RuntimeError("ArmView.frame called after close()")
        if not math.isfinite(angle):
            raise SceneError(f"the link angle must be a finite number of rad, got {angle!r}")
        ghosts = ghosts or {}
        unknown = set(ghosts) - {g.name for g in self.ghosts}
        if unknown:
            raise SceneError(f"unknown ghost(s) {sorted(unknown)}; this view has {[g.name for g in self.ghosts]}")
        qpos = self.data.qpos
        qpos[self._qadr["link"]] = angle
        for k, ghost in enumerate(self.ghosts):
            a = ghosts.get(ghost.name)
            shown = a is not None and math.isfinite(a)
            self.option.geomgroup[_FIRST_GHOST_GROUP + k] = shown
            qpos[self._qadr[ghost.name]] = a if shown else 0.0
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)
        mujoco.mjv_updateScene(self.model, self.data, self.option, self._perturb, self._camera,
                               mujoco.mjtCatBit.mjCAT_ALL.value, self._scene)
        self._gl.make_current()
        mujoco.mjr_render(self._rect, self._scene, self._context)
        mujoco.mjr_readPixels(self._pixels, None, self._rect, self._context)
        if out is None:
            out = np.empty_like(self._pixels)
        np.copyto(out, self._pixels[::-1])
        return out

    def close(self) -> None:
        if self._context is not None:
            self._gl.make_current()
            self._context.free()
            self._context = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        with suppress(Exception):  # interpreter shutdown
            self.close()
