"""Control laws for the SR-ARM: numpy in, numpy out; volts at every seam.

    from controllers import make_controller
    ctl = make_controller("afir", dt=0.001)              # thesis AFIR / leaky NLMS, defaults
    u = ctl.step(reference=4.0, measurement=0.3)         # volts -> volts

Never imports mujoco, ``hardware`` or ``srarm_twin``.
"""

from __future__ import annotations

from controllers.afir import AFIRConfig, AFIRController, fir_output
from controllers.base import Controller
from controllers.conditioning import OutputConditioner
from controllers.config import ConfigError, ControllerConfig
from controllers.openloop import OpenLoopConfig, OpenLoopController
from controllers.pid import PIDConfig, PIDController
from controllers.registry import controller_class, controller_names, make_controller

__all__ = [
    "AFIRConfig",
    "AFIRController",
    "ConfigError",
    "Controller",
    "ControllerConfig",
    "OpenLoopConfig",
    "OpenLoopController",
    "OutputConditioner",
    "PIDConfig",
    "PIDController",
    "controller_class",
    "controller_names",
    "fir_output",
    "make_controller",
]
