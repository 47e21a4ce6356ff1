"""The gkeiel rig's firmware laws live in examples/rigs/gkeiel.py (not the product); this is
compare's look-up of the law a gkeiel recording ran, read from that file in a checkout.

  name, config = run_controller("dc_motor_position_control_pid_step")   # ("/…/gkeiel.py:GkeielPID", {…})
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "rigs" / "gkeiel.py"


def run_controller(name: str) -> tuple[str, dict[str, Any]]:
    """(controller path, config) of a recording by folder name, folder/file stem or path;
    LookupError where none is documented or the example file is not there (an installed copy)."""
    if not EXAMPLE.is_file():
        raise LookupError(f"no documented rig laws for {name!r}: {EXAMPLE} is not in this installation")
    from controllers import controller_class

    return sys.modules[controller_class(f"{EXAMPLE}:GkeielPID").__module__].run_controller(name)
