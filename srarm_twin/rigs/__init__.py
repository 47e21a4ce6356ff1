"""Controllers and helpers for rigs other than the SR-ARM, whose recordings test comparison
and calibration (see ../shared/data): their own discrete control laws, as `module:Class`
controllers a closed-loop rerun can run around the twin.

  from srarm_twin.rigs.gkeiel import GkeielPID, run_controller
  name, config = run_controller("dc_motor_position_control_pid_step")
"""

from __future__ import annotations

from srarm_twin.rigs.gkeiel import (GkeielPID, GkeielPIDConfig, GkeielRelay, GkeielRelayConfig, GkeielRepetitive,
                     GkeielRepetitiveConfig, GkeielResonant, GkeielResonantConfig, RUNS, run_controller)

__all__ = ["GkeielPID", "GkeielPIDConfig", "GkeielRelay", "GkeielRelayConfig", "GkeielRepetitive",
           "GkeielRepetitiveConfig", "GkeielResonant", "GkeielResonantConfig", "RUNS", "run_controller"]
