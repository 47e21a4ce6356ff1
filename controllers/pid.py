"""A parallel-form PID with a filtered derivative, clamping anti-windup and feed-forward.

    ctl = PIDController(PIDConfig(kp=8.0, ki=8.0, kd=0.8), dt=0.001)
    u = ctl.step(reference=4.0, measurement=y, feedforward=0.0)   # volts -> volts

    u_raw(k) = kp e(k) + I(k) + D(k) + ff(k)                  e = reference - measurement, volts
    I(k)     = I(k-1) + ki dt e(k)        (backward-Euler rectangle; held while clamped, below)
    D(k)     = tf/(tf+dt) D(k-1) + kd/(tf+dt) (s(k) - s(k-1))  s = e, or -measurement
    u(k)     = saturation ±u_max, then slew limit ±slew_rate·dt (OutputConditioner)

D is kd·s/(tf·s + 1) discretised by backward Euler (s -> (1 - z⁻¹)/dt): stable for every
tf >= 0, and tf = 0 gives the plain backward difference kd (s(k) - s(k-1))/dt. The first step
after a reset has no previous sample; it takes s(-1) = s(0), so D starts at 0 (no kick from the
initial error).

Anti-windup by conditional integration: when u_raw with the new integral lies outside what the
output stage can deliver this step (±u_max, or the slew window u_prev ± slew_rate·dt) and the
integral increment would push it further out, the integral is held.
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
from controllers.config import ControllerConfig, check_choice, check_float, check_output_stage

__all__ = ["PIDConfig", "PIDController"]


@dataclasses.dataclass(frozen=True)
class PIDConfig(ControllerConfig):
    """PID gains and output stage, in volts.

    Defaults suit the thesis plant q'' + 5 q' + 2 sin q = u (10 V = π rad): linearised about
    q = 0, poles -3.1 ± 3.1j and -1.3 rad/s; tf = 20 ms keeps one ADC count's D kick near 0.2 V.

    Attributes:
      kp: proportional gain, V/V (finite).
      ki: integral gain, V/(V·s) (finite).
      kd: derivative gain, V·s/V (finite).
      tf: derivative filter time constant, seconds (>= 0; 0 = unfiltered).
      derivative_on: "measurement" (no kick on reference steps) or "error".
      u_max: saturation, volts (> 0).
      slew_rate: slew limit, volts per second (> 0), or ``None`` (TOML: "off") for none.
    """

    kp: float = 8.0
    ki: float = 8.0
    kd: float = 0.8
    tf: float = 0.02
    derivative_on: str = "measurement"
    u_max: float = 10.0
    slew_rate: float | None = 50.0

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd"):
            check_float(self, name, expected="a finite number", ok=lambda v: True)
        check_float(self, "tf", expected="a finite number of seconds >= 0", ok=lambda v: v >= 0)
        check_choice(self, "derivative_on", ("measurement", "error"))
        check_output_stage(self)


class PIDController(Controller):
    """Parallel PID; see the module docstring for the discretisation."""

    config_class = PIDConfig
    config: PIDConfig

    def __init__(self, config: PIDConfig | Mapping | None, dt: float, *, batch: int | None = None):
        super().__init__(config, dt, batch=batch)
        c = self._config
        self._out = OutputConditioner(c.u_max, c.slew_rate, dt=self._dt, batch=self._batch)
        self._kp = c.kp
        self._ki_dt = c.ki * self._dt
        self._a_d = c.tf / (c.tf + self._dt)
        self._b_d = c.kd / (c.tf + self._dt)
        self._on_error = c.derivative_on == "error"
        self.reset()

    def reset(self) -> None:
        """Integral and derivative to 0, no previous sample, output stage to 0 V."""
        self._out.reset()
        self._started = False
        z = 0.0 if self._batch is None else np.zeros(self._batch)
        self._s_prev = z
        self._e = self._p = self._i = self._d = z

    def step(
        self,
        reference: npt.ArrayLike,
        measurement: npt.ArrayLike,
        feedforward: npt.ArrayLike = 0.0,
    ) -> float | np.ndarray:
        """One sample: volts in (feedforward is added to u_raw), volts out."""
        if self._batch is not None:
            return self._step_batch(reference, measurement, feedforward)
        r = reference if type(reference) is float else as_scalar_input(reference, "reference")
        y = measurement
        if type(y) is not float:
            y = as_scalar_input(y, "measurement")
        ff = feedforward
        if type(ff) is not float:
            ff = as_scalar_input(ff, "feedforward")
        if not (math.isfinite(r) and math.isfinite(y) and math.isfinite(ff)):
            for value, name in ((r, "reference"), (y, "measurement"), (ff, "feedforward")):
                as_scalar_input(value, name)
        e = r - y
        s = e if self._on_error else -y
        if not self._started:
            self._s_prev = s
            self._started = True
        d = self._a_d * self._d + self._b_d * (s - self._s_prev)
        p = self._kp * e
        i = self._i
        di = self._ki_dt * e
        i_try = i + di
        v = p + i_try + d + ff
        lo, hi = self._out.bounds()
        if (v > hi and di > 0.0) or (v < lo and di < 0.0):
            v = p + i + d + ff
        else:
            i = i_try
        self._s_prev = s
        self._e, self._p, self._i, self._d = e, p, i, d
        return self._out.apply(v)

    def _step_batch(self, reference, measurement, feedforward) -> np.ndarray:
        b = self._batch
        r = as_batch_input(reference, "reference", b)
        y = as_batch_input(measurement, "measurement", b)
        ff = as_batch_input(feedforward, "feedforward", b)
        e = r - y
        s = e if self._on_error else -y
        if not self._started:
            self._s_prev = s
            self._started = True
        d = self._a_d * self._d + self._b_d * (s - self._s_prev)
        p = self._kp * e
        i = self._i
        di = self._ki_dt * e
        i_try = i + di
        v_try = p + i_try + d + ff
        lo, hi = self._out.bounds()
        hold = ((v_try > hi) & (di > 0.0)) | ((v_try < lo) & (di < 0.0))
        v = np.where(hold, p + i + d + ff, v_try)
        i = np.where(hold, i, i_try)
        self._s_prev = s
        self._e, self._p, self._i, self._d = e, p, i, d
        return self._out.apply(v)

    @property
    def state(self) -> Mapping[str, float | np.ndarray]:
        """``{"error", "p", "i", "d"}`` of the step just taken: the error and the three terms that
        made u_raw(k), volts (all 0 before any step): floats, or read-only (B,) arrays."""
        items = {"error": self._e, "p": self._p, "i": self._i, "d": self._d}
        if self._batch is not None:
            items = {key: read_only(arr) for key, arr in items.items()}
        return MappingProxyType(items)
