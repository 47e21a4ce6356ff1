"""Which OpenGL backend renders (MUJOCO_GL), and a clear error when none can.

  prepare_gl_environment()            # srarm_twin/__init__ calls this before mujoco is imported
  ctx = open_gl_context(640, 480)     # current on return; ctx.free() when done
"""

from __future__ import annotations

import ctypes.util
import importlib
import os
import platform
import sys
import warnings
from typing import NoReturn

_SYSTEM = platform.system()
_KNOWN = {"Linux": ("egl", "osmesa", "glfw", "glx"), "Darwin": ("cgl", "glfw"), "Windows": ("wgl", "glfw")}.get(
    _SYSTEM, ("glfw",))
_ON = ("enable", "enabled", "on", "true", "1", "")
_OFF = ("disable", "disabled", "off", "false", "0")

#: (MUJOCO_GL as the user gave it, why it cannot work) when mujoco would have failed to import
#: with it; None when it was usable.
rejected_backend: tuple[str, str] | None = None
_LIBRARIES = {"egl": "EGL", "osmesa": "OSMesa"}  # what PyOpenGL loads for these platforms


class GLUnavailableError(RuntimeError):
    """No OpenGL context could be made for offscreen rendering; the message says what to do."""


def _unusable(choice: str) -> str | None:
    """Why MUJOCO_GL=choice (lower case) cannot work here; None when it may."""
    if choice not in _KNOWN and choice not in _ON and choice not in _OFF:
        return f"is not an OpenGL backend MuJoCo knows on {_SYSTEM} (expected one of {', '.join(_KNOWN)})"
    lib = _LIBRARIES.get(choice)
    if _SYSTEM == "Linux" and lib is not None and ctypes.util.find_library(lib) is None:
        return f"needs lib{lib}, which is not installed"
    return None


def prepare_gl_environment() -> None:
    """Default ``MUJOCO_GL`` to egl on Linux (where libEGL is installed); a value that would break
    ``import mujoco`` (unknown, or its library missing) is set aside for that import and kept in
    `rejected_backend` for the renderer to report. Does nothing once mujoco is imported."""
    global rejected_backend
    if "mujoco" in sys.modules:
        return
    value = os.environ.get("MUJOCO_GL")
    if value is None or not value.strip():
        if _SYSTEM == "Linux":
            pyopengl = os.environ.get("PYOPENGL_PLATFORM", "").lower().strip()
            choice = pyopengl if pyopengl in ("egl", "osmesa") else "egl"
            if _unusable(choice) is None:
                os.environ["MUJOCO_GL"] = choice
        return
    why = _unusable(value.lower().strip())
    if why is None:
        return
    rejected_backend = (value, why)
    os.environ["MUJOCO_GL"] = "disable"
    try:
        import mujoco  # noqa: F401 - imported now, with GL off, so the value cannot break it
    finally:
        os.environ["MUJOCO_GL"] = value


def backend() -> str:
    """The backend a renderer opened now would use (egl, osmesa, glfw, ...), read from MUJOCO_GL
    now; GLUnavailableError saying what to install or set when there is none."""
    if rejected_backend is not None:
        value, why = rejected_backend
        return _refuse(f"MUJOCO_GL={value!r} {why}", value.lower().strip())
    choice = os.environ.get("MUJOCO_GL", "").lower().strip()
    if choice in _OFF:
        return _refuse(f"rendering is switched off (MUJOCO_GL={choice})", "egl")
    if choice in _ON:
        return "egl" if _SYSTEM == "Linux" else ("cgl" if _SYSTEM == "Darwin" else "glfw")
    why = _unusable(choice)
    if why is not None:
        return _refuse(f"MUJOCO_GL={choice if choice in _KNOWN else repr(choice)} {why}", choice)
    return choice


def _refuse(problem: str, name: str) -> NoReturn:
    raise GLUnavailableError(f"{problem}; {_hint(name if name in _LIBRARIES else 'egl')}")


def _hint(name: str) -> str:
    if _SYSTEM != "Linux":
        return "set MUJOCO_GL=glfw on a machine with a display"
    return {
        "egl": "for headless rendering install EGL and Mesa (Debian/Ubuntu: apt install libegl1 "
               "libgl1-mesa-dri) and set MUJOCO_GL=egl, or install libosmesa6 and set MUJOCO_GL=osmesa",
        "osmesa": "install OSMesa (Debian/Ubuntu: apt install libosmesa6), or use EGL: "
                  "apt install libegl1 libgl1-mesa-dri and set MUJOCO_GL=egl",
    }.get(name, "headless, use MUJOCO_GL=egl (Debian/Ubuntu: apt install libegl1 libgl1-mesa-dri) "
                "or MUJOCO_GL=osmesa (apt install libosmesa6)")


def open_gl_context(width: int, height: int):
    """A current OpenGL context of at least width × height px for offscreen rendering: mujoco's
    GLContext of `backend()` (``make_current()``, ``free()``); GLUnavailableError when it cannot be made."""
    name = backend()
    display = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    if name in ("glfw", "glx") and _SYSTEM == "Linux" and not display:
        raise GLUnavailableError(f"MUJOCO_GL={name} needs a display and DISPLAY is not set; {_hint(name)}")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # GLFW reports its failures as warnings too
            module = importlib.import_module(f"mujoco.{name if name in ('egl', 'osmesa', 'cgl') else 'glfw'}")
            context = module.GLContext(width, height)
            if getattr(context, "_context", True) in (None, 0):
                raise RuntimeError("no window could be created")
            context.make_current()
    except Exception as exc:  # noqa: BLE001 - the backends fail in many ways, each "cannot render"
        detail = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise GLUnavailableError(f"no OpenGL context with MUJOCO_GL={name} ({detail}); {_hint(name)}") from exc
    return context
