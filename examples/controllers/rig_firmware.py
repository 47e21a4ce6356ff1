"""A rig's firmware law as a controller: PID + gravity and friction compensation + a recorded
excitation (an open-loop identification run: gains and friction 0, the gravity term kept).

    srarm-twin compare run.csv --mapping rig.toml --mode rerun \
        --controller examples/controllers/rig_firmware.py:RigFirmware
"""

from __future__ import annotations

import dataclasses
import math
from types import MappingProxyType

import numpy as np

from controllers import Controller, ControllerConfig


@dataclasses.dataclass(frozen=True)
class RigFirmwareConfig(ControllerConfig):
    kp: float = 8.0              # V/rad
    ki: float = 2.0              # V/(rad·s)
    kd: float = 0.2              # V·s/rad
    gravity: float = 1.5         # V that hold the arm horizontal (q = 90°)
    friction: float = 0.0        # V pushed the way the error points (tanh over friction_width)
    friction_width: float = 0.01  # rad
    volts_per_rad: float = 10 / math.pi   # the sensor's scale, as in the twin's parameters
    u_max: float = 10.0          # V, the firmware's saturation


class RigFirmware(Controller):
    """u = kp·e + ki·∫e + kd·ė + gravity·sin(q) + friction·tanh(e/friction_width) + excitation,
    clipped at ±u_max (e, q in rad)."""

    config_class = RigFirmwareConfig
    inputs = ("excitation",)     # a mapped column of the recording, V at the DAQ seam

    def __init__(self, config=None, dt=0.005, *, batch=None):
        super().__init__(config, dt, batch=batch)
        self.reset()

    def reset(self):
        self._i = self._e = self._u = 0.0

    def step(self, reference, measurement, inputs):
        c = self.config
        e = (np.asarray(reference) - np.asarray(measurement)) / c.volts_per_rad
        de = (e - self._e) / self.dt
        self._i = self._i + e * self.dt
        self._e = e
        q = np.asarray(measurement) / c.volts_per_rad
        u = (c.kp * e + c.ki * self._i + c.kd * de + c.gravity * np.sin(q)
             + c.friction * np.tanh(e / c.friction_width) + inputs["excitation"])
        self._u = np.clip(u, -c.u_max, c.u_max)
        return float(self._u) if self.batch is None else np.array(self._u, dtype=float)

    @property
    def state(self):
        return MappingProxyType({"error": self._e, "integral": self._i, "command": self._u})
