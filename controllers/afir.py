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

Arithmetic order is explicit (dot product and norm accumulated tap by tap, newest tap first), so
the single-copy path (python floats) and the batch path (numpy, column by column) agree bit for bit.
"""

from __future__ import annotations

import dataclasses
import functools
import os
from collections.abc import Callable, Mapping
from types import MappingProxyType
from typing import Any

import numpy as np
import numpy.typing as npt

from controllers.base import Controller, as_batch_input, as_scalar_input
from controllers.conditioning import OutputConditioner
from controllers.config import ConfigError, ControllerConfig, check_float, check_int

__all__ = ["AFIRConfig", "AFIRController", "afir_kernel", "compiled_afir_kernel", "fir_output", "nlms_update"]

INIT_NAMES = ("randn", "zeros")

#: The longest FIR a config may ask for: 1 s of error history at 1 kHz (the thesis uses 10).
#: Each tick sums N products and a run's log keeps all N weights of every tick (8 kB a tick
#: at the limit: 0.8 GB for the thesis's 100 s), so this bounds the log as well as the loop.
MAX_TAPS = 1000


def _dot_norm_t(theta_t: np.ndarray, x_t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(θᵀx, ‖x‖²) over axis 0 of (N, ...) arrays, summed tap by tap from tap 0.

    Same order as the single-copy loop ``s = 0.0; for j: s += a[j]``, hence the same bits.
    """
    prod = theta_t * x_t
    sq = x_t * x_t
    dot = np.zeros(x_t.shape[1:])
    norm = np.zeros(x_t.shape[1:])
    for j in range(x_t.shape[0]):
        dot += prod[j]
        norm += sq[j]
    return dot, norm


def _update_t(theta_t, x_t, error, norm, step_size, leakage, eps) -> np.ndarray:
    """Leaky-NLMS update of (N, ...) weights; held exactly where error == 0."""
    gain = step_size * error / (eps + norm)
    new = leakage * theta_t + gain * x_t
    return np.where(error != 0.0, new, theta_t)


def fir_output(theta: npt.ArrayLike, x: npt.ArrayLike) -> float | np.ndarray:
    """θᵀx for (N,) weights and regressor (a float), or row-wise for (B, N) (a (B,) array).

    Summed tap by tap from tap 0, the order the controllers use.
    """
    th, xx = _pair(theta, x)
    dot, _ = _dot_norm_t(th.T, xx.T)
    return float(dot) if th.ndim == 1 else dot


def nlms_update(
    theta: npt.ArrayLike,
    x: npt.ArrayLike,
    error: npt.ArrayLike,
    *,
    step_size: float,
    leakage: float = 1.0,
    eps: float = 1e-9,
) -> np.ndarray:
    """One leaky-NLMS step, pure: returns new weights, the inputs are untouched.

        theta' = leakage·theta + step_size·error·x / (eps + ‖x‖²)
        theta' = theta where error == 0

    Usable for system identification with error = d - θᵀx (see :func:`fir_output`).

    Args:
      theta: weights, shape (N,) or (B, N).
      x: regressor, same shape as ``theta``.
      error: the error that drives the update, a scalar or shape (B,).
      step_size: alpha (> 0). leakage: gamma in (0, 1]. eps: regulariser (> 0), units of x².

    Returns:
      The new weights, a new float64 array shaped like ``theta``.
    """
    th, xx = _pair(theta, x)
    e = np.asarray(error, dtype=np.float64)
    if e.shape != th.shape[:-1]:
        raise ValueError(
            f"error must have shape {th.shape[:-1]} for weights of shape {th.shape}, got {e.shape}"
        )
    _, norm = _dot_norm_t(th.T, xx.T)
    return _update_t(th.T, xx.T, e, norm, float(step_size), float(leakage), float(eps)).T.copy()


def _pair(theta: npt.ArrayLike, x: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    th = np.asarray(theta, dtype=np.float64)
    xx = np.asarray(x, dtype=np.float64)
    if th.ndim not in (1, 2) or th.shape != xx.shape:
        raise ValueError(
            f"theta and x must have the same shape, (N,) or (B, N); got {th.shape} and {xx.shape}"
        )
    return th, xx


def afir_kernel(theta: np.ndarray, theta_used: np.ndarray, x: np.ndarray, e: float,
                alpha: float, gamma: float, eps: float) -> float:
    """One single-copy step of the law on (N,) float64 arrays, in place; returns u_raw(k).

    x (the error history) is shifted and e(k) put first; theta_used gets theta(k) (the weights
    that compute u(k)); theta becomes theta(k+1), untouched when e == 0. Plain Python that
    numba compiles as it is (`compiled_afir_kernel`): the one definition of the scalar law, for
    the loop's per-tick path and its compiled chunks alike."""
    n = x.shape[0]
    for j in range(n - 1, 0, -1):
        x[j] = x[j - 1]
    x[0] = e
    u = 0.0
    norm = 0.0
    for j in range(n):
        t = theta[j]
        xi = x[j]
        theta_used[j] = t
        u += t * xi
        norm += xi * xi
    if e != 0.0:
        g = alpha * e / (eps + norm)
        for j in range(n):
            theta[j] = gamma * theta[j] + g * x[j]
    return u


#: `afir_kernel`'s one signature compiled: (N,) contiguous float64 arrays, floats, returns a float
_SIGNATURE = "float64(float64[::1], float64[::1], float64[::1], float64, float64, float64, float64)"


@functools.cache
def compiled_afir_kernel() -> Callable[..., float]:
    """`afir_kernel` compiled by numba as it is (cached beside this module: a fresh checkout's
    first call compiles, later ones load), or `afir_kernel` itself where numba is missing or
    $SRARM_NO_FUSED is set. The controller takes it at construction, before any clock starts."""
    if os.environ.get("SRARM_NO_FUSED", ""):
        return afir_kernel
    try:
        import numba
    except ImportError:
        return afir_kernel
    return numba.njit(_SIGNATURE, cache=True, nogil=True)(afir_kernel)


@dataclasses.dataclass(frozen=True)
class AFIRConfig(ControllerConfig):
    """Parameters of the AFIR / leaky-NLMS law (thesis ch. 5 defaults).

    Attributes:
      taps: N, the FIR length (int in 1..MAX_TAPS = 1000).
      step_size: alpha, the NLMS step size (> 0).
      leakage: gamma, the leakage factor in (0, 1]; 1 is no leakage.
      eps: NLMS regulariser, V² (> 0). Default 1e-9 V²: far below one 12-bit ±10 V ADC count
        squared ((20 V / 4096)² ≈ 2.4e-5 V²), so it only guards an exactly-zero ‖x‖²; for any
        ‖x‖² of a count or more the update is the thesis's alpha·e·x/‖x‖² to 4 parts in 10⁵.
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
        check_float(self, "u_max", expected="a finite number of volts > 0", ok=lambda v: v > 0)
        check_float(
            self, "slew_rate", expected='"off"/None or a finite number of V/s > 0',
            ok=lambda v: v > 0, allow_off=True,
        )
        object.__setattr__(self, "init", self._checked_init(self.init))

    def _checked_init(self, init: Any) -> str | tuple:
        n = self.taps
        if isinstance(init, str):
            if init not in INIT_NAMES:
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
    """Adaptive FIR controller with leaky-NLMS weights; see the module docstring for the law.

    ``state``: ``{"error": e(k), "weights": theta(k)}``, theta(k) being the weights that computed
    u(k) (before this step's update): a float and a tuple of N floats for one copy, (B,) and
    (B, N) read-only arrays for a batch.
    """

    config_class = AFIRConfig
    config: AFIRConfig

    def __init__(self, config: AFIRConfig | Mapping | None, dt: float, *, batch: int | None = None):
        super().__init__(config, dt, batch=batch)
        cfg = self._config
        self._w0 = cfg.initial_weights(self._batch)  # validates init against batch
        self._out = OutputConditioner(cfg.u_max, cfg.slew_rate, dt=self._dt, batch=self._batch)
        self._alpha, self._gamma, self._eps = cfg.step_size, cfg.leakage, cfg.eps
        self._kernel = compiled_afir_kernel() if self._batch is None else None
        self.reset()

    def reset(self) -> None:
        """theta back to theta(0), error history to zeros, output stage to 0 V."""
        n = self._config.taps
        self._out.reset()
        if self._batch is None:
            self._theta = np.array(self._w0, dtype=np.float64)  # theta(k+1), next to be used
            self._theta_used = self._theta.copy()                # theta(k), that computed u(k)
            self._x = np.zeros(n)
            self._error = 0.0
        else:
            self._theta_t = self._w0.T.copy()  # (N, B): tap j is row j, contiguous
            self._x_t = np.zeros((n, self._batch))
            self._theta_used_t = self._theta_t
            self._error_b = np.zeros(self._batch)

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
        u = self._kernel(self._theta, self._theta_used, self._x, e, self._alpha, self._gamma, self._eps)
        self._error = e
        return self._out.apply(u)

    def _step_batch(self, reference: npt.ArrayLike, measurement: npt.ArrayLike) -> np.ndarray:
        b = self._batch
        if (type(measurement) is np.ndarray and measurement.shape == (b,) and measurement.dtype == np.float64
                and (type(reference) is float or (type(reference) is np.ndarray and reference.shape == (b,)
                                                  and reference.dtype == np.float64))):
            e = reference - measurement  # the loop's inputs (a shared or (B,) reference): one check below
        else:
            e = as_batch_input(reference, "reference", b) - as_batch_input(measurement, "measurement", b)
        if not np.isfinite(e).all():
            as_batch_input(reference, "reference", b)  # name the input and the copy
            as_batch_input(measurement, "measurement", b)
            raise ValueError("error reference - measurement is not finite")
        x_t = self._x_t
        x_t[1:] = x_t[:-1]
        x_t[0] = e
        theta_t = self._theta_t
        u, norm = _dot_norm_t(theta_t, x_t)
        self._theta_t = _update_t(theta_t, x_t, e, norm, self._alpha, self._gamma, self._eps)
        self._theta_used_t = theta_t
        self._error_b = e
        return self._out.apply(u)

    @property
    def state(self) -> Mapping[str, float | np.ndarray]:
        """``{"error", "weights"}`` of the step just taken (before any step: 0 and theta(0))."""
        if self._batch is None:  # a tuple: read-only, and cheap on the per-tick path
            return MappingProxyType({"error": self._error, "weights": tuple(self._theta_used.tolist())})
        w = self._theta_used_t.T.view()
        w.flags.writeable = False
        err = self._error_b.view()
        err.flags.writeable = False
        return MappingProxyType({"error": err, "weights": w})

    @property
    def weights(self) -> np.ndarray:
        """theta(k+1): the weights the NEXT step will use, a copy, (N,) or (B, N)."""
        if self._batch is None:
            return self._theta.copy()
        return self._theta_t.T.copy()
