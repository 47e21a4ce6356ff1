"""No feedback: the reference is the command, through the output stage (registry name "none").

    ctl = OpenLoopController(OpenLoopConfig(), dt=0.001)
    ctl.step(reference=3.0, measurement=y)   # -> 3.0 V: clipped to ±u_max, no slew limit by default

Useful for open-loop identification runs (chirps, steps) and as the "no controller" baseline.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from types import MappingProxyType

import numpy as np
import numpy.typing as npt

from controllers.base import Controller, as_batch_input, as_scalar_input, read_only
from controllers.conditioning import OutputConditioner
from controllers.config import ControllerConfig, check_output_stage

__all__ = ["OpenLoopConfig", "OpenLoopController"]


@dataclasses.dataclass(frozen=True)
class OpenLoopConfig(ControllerConfig):
    """Output stage only.

    Attributes:
      u_max: saturation, volts (> 0).
      slew_rate: slew limit, volts per second (> 0), or ``None`` (TOML: "off", the default).
    """

    u_max: float = 10.0
    slew_rate: float | None = None

    def __post_init__(self) -> None:
        check_output_stage(self)


class OpenLoopController(Controller):
    """u(k) = conditioner(reference(k)); the measurement is checked and logged, never fed back."""

    config_class = OpenLoopConfig
    config: OpenLoopConfig

    def __init__(
        self, config: OpenLoopConfig | Mapping | None, dt: float, *, batch: int | None = None
    ):
        super().__init__(config, dt, batch=batch)
        c = self._config
        self._out = OutputConditioner(c.u_max, c.slew_rate, dt=self._dt, batch=self._batch)
        self.reset()

    def reset(self) -> None:
        """Output stage to 0 V, error to 0."""
        self._out.reset()
        self._e = 0.0 if self._batch is None else np.zeros(self._batch)

    def step(self, reference: npt.ArrayLike, measurement: npt.ArrayLike) -> float | np.ndarray:
        """One sample: the (conditioned) reference, volts."""
        if self._batch is not None:
            r = as_batch_input(reference, "reference", self._batch)
            self._e = r - as_batch_input(measurement, "measurement", self._batch)
            return self._out.apply(r)
        r = reference if type(reference) is float else as_scalar_input(reference, "reference")
        y = measurement
        if type(y) is not float:
            y = as_scalar_input(y, "measurement")
        if not (math.isfinite(r) and math.isfinite(y)):
            as_scalar_input(r, "reference")
            as_scalar_input(y, "measurement")
        self._e = r - y
        return self._out.apply(r)

    @property
    def state(self) -> Mapping[str, float | np.ndarray]:
        """``{"error": reference - measurement}`` of the step just taken (0 before any), volts: a
        float, or a read-only (B,) array."""
        e = self._e
        if self._batch is not None:
            e = read_only(e)
        return MappingProxyType({"error": e})
