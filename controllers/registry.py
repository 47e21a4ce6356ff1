"""Controllers by name: "afir", "pid", "none", or a user's own law as "module:Class" or "path/file.py:Class".

    ctl = make_controller("afir", {"taps": 12}, dt=0.001)
    ctl = make_controller("pid", "configs/pid.toml", dt=0.001, batch=64)
    cls = controller_class("my_lab.laws:SlidingMode")   # importable from sys.path or the working directory
    cls = controller_class("rig/firmware.py:RigPID")    # a file, relative to the working directory
"""

from __future__ import annotations

import difflib
import importlib
import importlib.util
import os
import sys
from pathlib import Path
from collections.abc import Mapping
from typing import Any

from controllers.afir import AFIRController
from controllers.base import Controller, check_input_names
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
      ImportError: "module:Class" (or "file.py:Class") that cannot be imported or lacks the
        class; the message says how to make it importable.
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
    module_name, _, class_name = path.rpartition(":")
    if not module_name or not class_name:
        raise ValueError(f'controller path must look like "package.module:Class" or "path/file.py:Class", got {path!r}')
    if module_name.endswith(".py") or "/" in module_name or os.sep in module_name:
        module = _import_file(Path(module_name), path)
    else:
        module = _import_module(module_name, path)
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
    check_input_names(cls)
    return cls


def _import_module(module_name: str, path: str):
    """The module from sys.path, else from the working directory (appended to sys.path,
    so it never shadows an installed module)."""
    try:
        return importlib.import_module(module_name)
    except ModuleNotFoundError as err:
        top = module_name.partition(".")[0]
        cwd = os.getcwd()
        if err.name != top or cwd in sys.path:
            raise _not_importable(module_name, path, err) from err
        sys.path.append(cwd)
        try:
            return importlib.import_module(module_name)
        except ModuleNotFoundError as again:
            sys.path.remove(cwd)
            raise _not_importable(module_name, path, again) from again
    except ImportError as err:
        raise _not_importable(module_name, path, err) from err


def _not_importable(module_name: str, path: str, err: ImportError) -> ImportError:
    cls = path.rpartition(":")[2]
    return ImportError(
        f"cannot import module {module_name!r} for controller {path!r} ({err}); the working directory "
        f"{os.getcwd()!r} and sys.path were searched: give the file instead "
        f"(path/to/{module_name.replace('.', '/')}.py:{cls}) or put its folder on PYTHONPATH"
    )


def _import_file(file: Path, path: str):
    """The module in a .py file (relative to the working directory), imported once under its stem."""
    if not file.is_file():
        raise ImportError(f"controller file {str(file)!r} (from {path!r}) does not exist "
                          f"(relative paths start at {os.getcwd()!r})")
    resolved = file.resolve()
    name = resolved.stem
    known = sys.modules.get(name)
    if known is not None:
        if Path(getattr(known, "__file__", "") or "").resolve() == resolved:
            return known
        raise ImportError(f"controller file {str(file)!r}: a different module named {name!r} is already "
                          f"imported ({getattr(known, '__file__', 'built in')}); rename the file")
    spec = importlib.util.spec_from_file_location(name, resolved)
    if spec is None or spec.loader is None:
        raise ImportError(f"controller file {str(file)!r} is not a Python module (expected a .py file)")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except Exception as err:
        del sys.modules[name]
        raise ImportError(f"controller file {str(file)!r} failed to import: {type(err).__name__}: {err}") from err
    return module


def make_controller(
    name: str,
    config: ControllerConfig | Mapping[str, Any] | str | os.PathLike | None = None,
    *,
    dt: float,
    batch: int | None = None,
) -> Controller:
    """Build a controller by name from a config, a mapping, a TOML path or TOML text.

    Args:
      name: a registered name ("afir", "pid", "none"), "module:Class" or "path/file.py:Class".
      config: ``None`` (defaults), a config instance, a mapping of fields, a path to a TOML
        file, or TOML text (fields at top level).
      dt: sample period, seconds (> 0).
      batch: ``None`` for one copy, or B copies.
    """
    cls = controller_class(name)
    if isinstance(config, (str, os.PathLike)):
        config = cls.config_class.from_toml(config)
    return cls(config, dt, batch=batch)
