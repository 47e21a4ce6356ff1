"""Controllers by name: "afir", "pid", "none", or "package.module:Class" for a user's own law.

    ctl = make_controller("afir", {"taps": 12}, dt=0.001)
    ctl = make_controller("pid", "configs/pid.toml", dt=0.001, batch=64)
    cls = controller_class("my_lab.laws:SlidingMode")  # a Controller subclass with a config_class
"""

from __future__ import annotations

import difflib
import importlib
import os
from collections.abc import Mapping
from typing import Any

from controllers.afir import AFIRController
from controllers.base import Controller
from controllers.config import ControllerConfig
from controllers.openloop import OpenLoopController
from controllers.pid import PIDController

__all__ = ["controller_class", "controller_names", "make_controller"]

_REGISTRY: dict[str, type[Controller]] = {
    "afir": AFIRController,
    "pid": PIDController,
    "none": OpenLoopController,
}


def controller_names() -> tuple[str, ...]:
    """The registered names, sorted."""
    return tuple(sorted(_REGISTRY))


def controller_class(name: str) -> type[Controller]:
    """The Controller subclass for a registered name or a "module:Class" path.

    Raises:
      ValueError: an unknown registered name (the nearest one suggested).
      ImportError: "module:Class" whose module cannot be imported or lacks the class.
      TypeError: "module:Class" that is not a Controller subclass with a ``config_class``.
    """
    if not isinstance(name, str):
        raise TypeError(f"controller name must be a string, got {name!r}")
    if ":" not in name:
        cls = _REGISTRY.get(name.strip().lower())
        if cls is None:
            names = controller_names()
            near = difflib.get_close_matches(name.strip().lower(), names, n=1)
            hint = f"; did you mean {near[0]!r}?" if near else ""
            raise ValueError(
                f"unknown controller {name!r}{hint} (known: {', '.join(names)}, "
                f'or "module:Class")'
            )
        return cls
    return _load(name)


def _load(path: str) -> type[Controller]:
    module_name, _, class_name = path.partition(":")
    if not module_name or not class_name:
        raise ValueError(f'controller path must look like "package.module:Class", got {path!r}')
    try:
        module = importlib.import_module(module_name)
    except ImportError as err:
        raise ImportError(
            f"cannot import module {module_name!r} for controller {path!r}: {err}"
        ) from err
    try:
        cls = getattr(module, class_name)
    except AttributeError:
        public = [n for n in vars(module) if not n.startswith("_")]
        near = difflib.get_close_matches(class_name, public, n=1)
        hint = f"; did you mean {near[0]!r}?" if near else ""
        raise ImportError(f"module {module_name!r} has no class {class_name!r}{hint}") from None
    if not (isinstance(cls, type) and issubclass(cls, Controller)):
        raise TypeError(f"{path!r} is not a controllers.Controller subclass, got {cls!r}")
    config_class = getattr(cls, "config_class", None)
    if not (isinstance(config_class, type) and issubclass(config_class, ControllerConfig)):
        raise TypeError(
            f"{path!r} needs a class attribute config_class, a ControllerConfig subclass; "
            f"got {config_class!r}"
        )
    return cls


def make_controller(
    name: str,
    config: ControllerConfig | Mapping[str, Any] | str | os.PathLike | None = None,
    *,
    dt: float,
    batch: int | None = None,
) -> Controller:
    """Build a controller by name from a config, a mapping, a TOML path or TOML text.

    Args:
      name: a registered name ("afir", "pid", "none") or "module:Class".
      config: ``None`` (defaults), a config instance, a mapping of fields, a path to a TOML
        file, or TOML text (fields at top level).
      dt: sample period, seconds (> 0).
      batch: ``None`` for one copy, or B copies.
    """
    cls = controller_class(name)
    if isinstance(config, (str, os.PathLike)):
        config = cls.config_class.from_toml(config)
    return cls(config, dt, batch=batch)
