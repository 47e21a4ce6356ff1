"""Compare's look-up of the law a gkeiel recording ran, from examples/rigs/gkeiel.py in a checkout,
and those laws under their old names ("srarm_twin.rigs.gkeiel:GkeielPID", in earlier logs).

  name, config = run_controller("dc_motor_position_control_pid_step")   # ("/…/gkeiel.py:GkeielPID", {…})
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "rigs" / "gkeiel.py"


def _laws() -> Any:
    """examples/rigs/gkeiel.py as --controller loads it (LookupError where it is not there)."""
    if not EXAMPLE.is_file():
        raise LookupError(f"no documented gkeiel rig laws: {EXAMPLE} is not in this installation")
    from controllers import controller_class

    return sys.modules[controller_class(f"{EXAMPLE}:GkeielPID").__module__]


def run_controller(name: str) -> tuple[str, dict[str, Any]]:
    """(controller path, config) of a recording by folder name, folder/file stem or path;
    LookupError where none is documented or the example file is not there (an installed copy)."""
    return _laws().run_controller(name)


def __getattr__(name: str) -> Any:
    """The laws under their old names ("srarm_twin.rigs.gkeiel:GkeielPID" in earlier logs)."""
    if name.startswith("Gkeiel"):
        return getattr(_laws(), name)
    raise AttributeError(name)
