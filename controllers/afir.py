"""The thesis's adaptive FIR controller, its weights estimated by leaky NLMS (thesis ch. 2, 4, 5).

    ctl = AFIRController(AFIRConfig(taps=10, step_size=0.001, leakage=0.99995), dt=0.001)
    u = ctl.step(reference=4.0, measurement=y)     # volts -> volts
    ctl.state["weights"]                            # theta(k), the weights that computed u

The law, with e(k) = reference - measurement (volts) and x(k) = [e(k), e(k-1), ..., e(k-N+1)]
(zeros before the start):

    u_raw(k)   = theta(k)ᵀ x(k)                     with the weights BEFORE this step's update
    theta(k+1) = gamma theta(k) + alpha e(k) x(k) / (eps + ‖x(k)‖²)
    theta(k+1) = theta(k) exactly (no leakage either) when e(k) == 0      (thesis eq. 5.1)
    u(k)       = saturation ±u_max, then slew limit ±slew_rate·dt        (OutputConditioner)

Sums run tap by tap, newest tap first; `afir_kernel` (on `fir_kernel` and `nlms_kernel`) is the one
definition on every path (one copy, `afir_batch_kernel`, the fused chunk), so a batch is bit for bit.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable, Mapping
from types import MappingProxyType
from typing import Any

import numpy as np
import numpy.typing as npt

from controllers.base import Controller, as_batch_input, as_scalar_input, compiled, read_only
from controllers.conditioning import NAN_COMMAND, OutputConditioner, condition_batch_kernel, condition_kernel
from controllers.config import (ConfigError, ControllerConfig, check_float, check_int,
                                check_output_stage)

__all__ = ["AFIRConfig", "AFIRController", "afir_batch_kernel", "afir_kernel", "compiled_afir_kernel", "fir_kernel",
           "fir_output", "nlms_kernel"]

#: The longest FIR a config may ask for: 1 s of error history at 1 kHz (the thesis uses 10);
#: a run's log keeps all N weights of every tick, so this bounds the log as well as the loop.
MAX_TAPS = 1000


def fir_output(theta: npt.ArrayLike, x: npt.ArrayLike) -> float | np.ndarray:
    """θᵀx for (N,) weights and regressor (a float), or row-wise for (B, N) (a (B,) array).

    Summed tap by tap from tap 0 (`fir_kernel`), the order the controllers use.
    """
    if np.ndim(theta) not in (1, 2) or np.shape(theta) != np.shape(x):
        raise ValueError(
            f"theta and x must have the same shape, (N,) or (B, N); got {np.shape(theta)} and {np.shape(x)}"
        )
    th = np.array(theta, dtype=np.float64, ndmin=2, order="C")
    xx = np.array(x, dtype=np.float64, ndmin=2, order="C")
    out = np.empty(th.shape[0])
    compiled(_rows_kernel, _ROWS_SIGNATURE, fir_kernel)(th, xx, out)
    return float(out[0]) if np.ndim(theta) == 1 else out


def fir_kernel(theta: np.ndarray, x: np.ndarray) -> tuple[float, float]:
    """(θᵀx, ‖x‖²) of (N,) float64 arrays, summed tap by tap from tap 0 (the one order)."""
    u = 0.0
    norm = 0.0
    for j in range(x.shape[0]):
        xi = x[j]
        u += theta[j] * xi
        norm += xi * xi
    return u, norm


def nlms_kernel(theta: np.ndarray, x: np.ndarray, e: float, norm: float, alpha: float, gamma: float,
                eps: float) -> None:
    """Leaky NLMS on (N,) float64 weights in place: theta = gamma·theta + alpha·e·x / (eps + norm),
    norm = ‖x‖²; untouched (no leakage either) when e == 0."""
    if e != 0.0:
        g = alpha * e / (eps + norm)
        for j in range(x.shape[0]):
            theta[j] = gamma * theta[j] + g * x[j]


def afir_kernel(theta: np.ndarray, theta_used: np.ndarray, x: np.ndarray, e: float,
                alpha: float, gamma: float, eps: float) -> float:
    """One single-copy step of the law on (N,) float64 arrays, in place; returns u_raw(k).

    x (the error history) is shifted and e(k) put first; theta_used gets theta(k) (the weights
    that compute u(k)); theta becomes theta(k+1), untouched when e == 0. Compiled by numba as it
    is (`compiled_afir_kernel`)."""
    n = x.shape[0]
    for j in range(n - 1, 0, -1):
        x[j] = x[j - 1]
    x[0] = e
    for j in range(n):
        theta_used[j] = theta[j]
    u, norm = fir_kernel(theta, x)
    nlms_kernel(theta, x, e, norm, alpha, gamma, eps)
    return u


def afir_batch_kernel(theta: np.ndarray, theta_used: np.ndarray, x: np.ndarray, e: np.ndarray, u: np.ndarray,
                      u_prev: np.ndarray, alpha: float, gamma: float, eps: float, u_max: float,
                      max_change: float) -> int:
    """One step of B copies in place: row b of the (B, N) C-contiguous theta, theta_used, x by
    `afir_kernel` with error e[b] ((B,), V), then u ((B,), V) conditioned from u_prev ((B,), V) by
    `condition_batch_kernel`. Returns 0; 1 when some e[b] is not finite (nothing changed); 2 when
    some u_raw is NaN (the law stepped, u_prev untouched)."""
    for b in range(e.shape[0]):
        if not math.isfinite(e[b]):
            return 1
    for b in range(e.shape[0]):
        u[b] = afir_kernel(theta[b], theta_used[b], x[b], e[b], alpha, gamma, eps)
    return 0 if condition_batch_kernel(u, u_prev, u_max, max_change) else 2


def _rows_kernel(theta: np.ndarray, x: np.ndarray, out: np.ndarray) -> None:
    """`fir_output`: out[b] = θᵀx of row b, on (B, N) C-contiguous theta and x, (B,) out."""
    for b in range(x.shape[0]):
        out[b] = fir_kernel(theta[b], x[b])[0]


#: the kernels' one signature each: (N,) or (B, N) contiguous float64 arrays, floats
_SIGNATURE = "float64(float64[::1], float64[::1], float64[::1], float64, float64, float64, float64)"
_BATCH_SIGNATURE = ("int64(float64[:, ::1], float64[:, ::1], float64[:, ::1], float64[::1], float64[::1], "
                    "float64[::1], float64, float64, float64, float64, float64)")
_ROWS_SIGNATURE = "none(float64[:, ::1], float64[:, ::1], float64[::1])"


def compiled_afir_kernel() -> Callable[..., float]:
    """`afir_kernel` compiled (`controllers.base.compiled`), or `afir_kernel` itself where numba
    is missing or $SRARM_NO_FUSED is set."""
    if os.environ.get("SRARM_NO_FUSED", ""):
        return afir_kernel
    return compiled(afir_kernel, _SIGNATURE, fir_kernel, nlms_kernel)


@dataclasses.dataclass(frozen=True)
class AFIRConfig(ControllerConfig):
    """Parameters of the AFIR / leaky-NLMS law (thesis ch. 5 defaults).

    Attributes:
      taps: N, the FIR length (int in 1..MAX_TAPS = 1000).
      step_size: alpha, the NLMS step size (> 0).
      leakage: gamma, the leakage factor in (0, 1]; 1 is no leakage.
      eps: NLMS regulariser, V² (> 0); the default, far below one ADC count squared, only guards
        an exactly-zero ‖x‖².
      init: theta(0): "randn" (seeded standard normal), "zeros", or explicit weights, a sequence
        of N floats, or (batch only) B rows of N floats, one per copy.
      seed: seed of ``numpy.random.default_rng`` for "randn"; every copy of a batch starts
        from the same theta(0).
      u_max: saturation, volts (> 0).
      slew_rate: slew limit, volts per second (> 0), or ``None`` (TOML: "off") for none.
    """

    taps: int = 10
    step_size: float = 0.001
    leakage: float = 0.99995
    eps: float = 1e-9
    init: str | tuple[float, ...] | tuple[tuple[float, ...], ...] = "randn"
    seed: int = 0
    u_max: float = 10.0
    slew_rate: float | None = 50.0

    def __post_init__(self) -> None:
        check_int(self, "taps", expected=f"an integer in 1..{MAX_TAPS}", ok=lambda v: 1 <= v <= MAX_TAPS)
        check_float(self, "step_size", expected="a finite number > 0", ok=lambda v: v > 0)
        check_float(self, "leakage", expected="a number in (0, 1]", ok=lambda v: 0 < v <= 1)
        check_float(self, "eps", expected="a finite number > 0 (V²)", ok=lambda v: v > 0)
        check_int(self, "seed", expected="an integer", ok=lambda v: True)
        check_output_stage(self)
        object.__setattr__(self, "init", self._checked_init(self.init))

    def _checked_init(self, init: Any) -> str | tuple:
        n = self.taps
        if isinstance(init, str):
            if init not in ("randn", "zeros"):
                raise ConfigError(
                    f'AFIRConfig.init must be "randn", "zeros" or a sequence of {n} weights, '
                    f"got {init!r}"
                )
            return init
        try:
            arr = np.asarray(init, dtype=np.float64)
        except (TypeError, ValueError):
            raise ConfigError(
                f"AFIRConfig.init must be \"randn\", \"zeros\" or {n} numbers, got {init!r}"
            ) from None
        if arr.ndim not in (1, 2) or arr.shape[-1] != n or arr.size == 0:
            raise ConfigError(
                f"AFIRConfig.init must hold taps={n} weights: shape ({n},), or (B, {n}) for a "
                f"batch, got shape {arr.shape}"
            )
        if not np.isfinite(arr).all():
            raise ConfigError(f"AFIRConfig.init weights must be finite, got {arr.tolist()!r}")
        if arr.ndim == 1:
            return tuple(float(v) for v in arr)
        return tuple(tuple(float(v) for v in row) for row in arr)

    def initial_weights(self, batch: int | None = None) -> np.ndarray:
        """theta(0): shape (N,) for one copy, (B, N) for a batch of B (a new array)."""
        n = self.taps
        if self.init == "randn":
            w = np.random.default_rng(self.seed).standard_normal(n)
        elif self.init == "zeros":
            w = np.zeros(n)
        else:
            w = np.array(self.init, dtype=np.float64)
        if w.ndim == 2:
            if batch is None or w.shape[0] != batch:
                want = "one row (a sequence of N weights)" if batch is None else f"{batch} rows"
                raise ConfigError(
                    f"AFIRConfig.init has {w.shape[0]} rows of weights but batch={batch!r} "
                    f"needs {want}"
                )
            return w
        return w if batch is None else np.tile(w, (batch, 1))


class AFIRController(Controller):
    """Adaptive FIR controller with leaky-NLMS weights; see the module docstring for the law."""

    config_class = AFIRConfig
    config: AFIRConfig

    def __init__(self, config: AFIRConfig | Mapping | None, dt: float, *, batch: int | None = None):
        super().__init__(config, dt, batch=batch)
        cfg = self._config
        self._w0 = cfg.initial_weights(self._batch)  # validates init against batch
        self._out = OutputConditioner(cfg.u_max, cfg.slew_rate, dt=self._dt, batch=self._batch)
        self._law = (cfg.step_size, cfg.leakage, cfg.eps)
        self._kernel = compiled_afir_kernel() if self._batch is None else compiled(
            afir_batch_kernel, _BATCH_SIGNATURE, afir_kernel, fir_kernel, nlms_kernel, condition_batch_kernel,
            condition_kernel)
        self.reset()

    def reset(self) -> None:
        """theta back to theta(0), error history to zeros, output stage to 0 V."""
        self._out.reset()
        self._theta = np.array(self._w0, dtype=np.float64)  # theta(k+1), next to be used: (N,) or (B, N)
        self._theta_used = self._theta.copy()                # theta(k), that computed u(k)
        self._x = np.zeros(self._theta.shape)                # error history, newest first
        self._error = 0.0 if self._batch is None else np.zeros(self._batch)

    def step(self, reference: npt.ArrayLike, measurement: npt.ArrayLike) -> float | np.ndarray:
        """One sample: volts in, volts out (float, or a new (B,) array for a batch)."""
        if self._batch is not None:
            return self._step_batch(reference, measurement)
        r = reference if type(reference) is float else as_scalar_input(reference, "reference")
        y = measurement
        if type(y) is not float:
            y = as_scalar_input(y, "measurement")
        e = r - y
        if e - e != 0.0:  # nan or inf: some input was not finite
            as_scalar_input(r, "reference")
            as_scalar_input(y, "measurement")
            raise ValueError(f"error reference - measurement is not finite: {e!r}")
        u = self._kernel(self._theta, self._theta_used, self._x, e, *self._law)
        self._error = e
        return self._out.apply(u)

    def _step_batch(self, reference: npt.ArrayLike, measurement: npt.ArrayLike) -> np.ndarray:
        b = self._batch
        if (type(measurement) is np.ndarray and measurement.shape == (b,) and measurement.dtype == np.float64
                and (type(reference) is float or (type(reference) is np.ndarray and reference.shape == (b,)
                                                  and reference.dtype == np.float64))):
            e = reference - measurement  # the loop's inputs (a shared or (B,) reference): checked in the kernel
        else:
            e = as_batch_input(reference, "reference", b) - as_batch_input(measurement, "measurement", b)
        u = np.empty(b)
        failed = self._kernel(self._theta, self._theta_used, self._x, e, u, self._out._u_prev, *self._law,
                              self._out.u_max, self._out.max_change)
        if failed == 1:
            as_batch_input(reference, "reference", b)  # name the input and the copy
            as_batch_input(measurement, "measurement", b)
            raise ValueError("error reference - measurement is not finite")
        self._error = e
        if failed:
            raise ValueError(NAN_COMMAND)
        return u

    @property
    def state(self) -> Mapping[str, float | np.ndarray]:
        """``{"error": e(k), "weights": theta(k)}`` of the step just taken, theta(k) the weights that
        computed u(k) (before any step: 0 and theta(0)): a float and a tuple of N floats for one
        copy, read-only (B,) and (B, N) views for a batch (overwritten by the next step)."""
        if self._batch is None:  # a tuple: read-only, and cheap on the per-tick path
            return MappingProxyType({"error": self._error, "weights": tuple(self._theta_used.tolist())})
        return MappingProxyType({"error": read_only(self._error), "weights": read_only(self._theta_used)})

    @property
    def weights(self) -> np.ndarray:
        """theta(k+1): the weights the NEXT step will use, a copy, (N,) or (B, N)."""
        return self._theta.copy()
