"""The controller seam: what every control law offers the loop.

    ctl = AFIRController(AFIRConfig(), dt=0.001)            # one copy: floats in, float out
    u = ctl.step(reference=2.0, measurement=0.5)            # volts -> volts
    fleet = AFIRController(AFIRConfig(), dt=0.001, batch=64)  # 64 copies: (64,) in, (64,) out

A batch is B independent copies of ONE configured controller (same config, same initial state),
each driven by its own plant; stepping them together equals stepping them one by one, bit for bit.
A law that reads recorded inputs besides reference and measurement names them in ``inputs``.
"""

from __future__ import annotations

import abc
import functools
import math
from collections.abc import Callable, Mapping
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt

from controllers.config import ConfigError, ControllerConfig

__all__ = ["Controller", "as_batch_input", "as_scalar_input", "check_batch", "check_dt", "check_input_names",
           "compiled", "read_only"]


@functools.cache
def compiled(kernel: Callable, signature: str, *callees: Callable) -> Callable:
    """kernel (plain Python on floats and float64 arrays) compiled by numba now, for its one
    signature (`numba.njit`, cached beside its module, the GIL released), the plain functions it
    calls (callees) compiled into it; kernel itself where numba is missing (NUMBA_DISABLE_JIT=1:
    numba runs it as Python). Called where a controller is built, before any clock starts."""
    try:
        import numba
        from numba.extending import register_jitable
    except ImportError:
        return kernel
    for fn in callees:
        register_jitable(fn)
    return numba.njit(signature, cache=True, nogil=True)(kernel)


def check_dt(dt: object) -> float:
    """The sample period as a python float, seconds; must be finite and > 0."""
    if isinstance(dt, bool) or not isinstance(dt, (int, float, np.integer, np.floating)):
        raise ValueError(f"dt must be a sample period in seconds (a number > 0), got {dt!r}")
    value = float(dt)
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"dt must be a finite sample period in seconds > 0, got {dt!r}")
    return value


def check_input_names(cls: type) -> tuple[str, ...]:
    """A controller class's declared ``inputs``: a tuple of distinct Python identifiers."""
    names = getattr(cls, "inputs", ())
    if isinstance(names, str) or not isinstance(names, (tuple, list)):
        raise TypeError(f"{cls.__name__}.inputs must be a tuple of input names (e.g. ('excitation',)), got {names!r}")
    bad = [n for n in names if not (isinstance(n, str) and n.isidentifier())]
    if bad or len(set(names)) != len(names):
        raise TypeError(f"{cls.__name__}.inputs must hold distinct Python identifiers, got {tuple(names)!r}")
    return tuple(names)


def check_batch(batch: object) -> int | None:
    """``None`` (one copy) or the number of copies B, an int >= 1."""
    if batch is None:
        return None
    if isinstance(batch, bool) or not isinstance(batch, (int, np.integer)) or batch < 1:
        raise ValueError(f"batch must be None (one copy) or an integer >= 1, got {batch!r}")
    return int(batch)


def as_scalar_input(value: Any, name: str) -> float:
    """One finite python float from a float, int, numpy scalar or 0-d array (volts)."""
    if type(value) is not float:
        if isinstance(value, (int, np.integer, np.floating)) and not isinstance(value, bool):
            value = float(value)
        else:
            arr = np.asarray(value)
            if arr.shape != ():
                raise ValueError(
                    f"{name} must be a scalar for a single-copy controller (batch=None): "
                    f"expected shape (), got shape {arr.shape}"
                )
            if arr.dtype.kind not in "iuf":
                raise TypeError(f"{name} must be a real number in volts, got {value!r}")
            value = float(arr)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite (volts), got {value!r}")
    return value


def as_batch_input(value: npt.ArrayLike, name: str, batch: int) -> np.ndarray:
    """A finite (B,) float64 array from a (B,) array-like or a scalar (broadcast), volts."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape == ():
        arr = np.full(batch, float(arr))
    elif arr.shape != (batch,):
        raise ValueError(
            f"{name} must have shape ({batch},) for a batch of {batch} copies "
            f"(or be a scalar), got shape {arr.shape}"
        )
    finite = np.isfinite(arr)
    if not finite.all():
        bad = int(np.flatnonzero(~finite)[0])
        raise ValueError(f"{name} must be finite (volts), got {arr[bad]!r} at copy {bad}")
    return arr


def read_only(arr: np.ndarray) -> np.ndarray:
    """A read-only view of arr (a batch's state, whose buffer the next step overwrites)."""
    view = arr.view()
    view.flags.writeable = False
    return view


class Controller(abc.ABC):
    """A discrete-time control law: ``step(reference, measurement) -> command``, all in volts.

    Args:
      config: the law's config (an instance of ``config_class``), a mapping of its fields,
        or ``None`` for the defaults.
      dt: the sample period, seconds; fixed for the controller's life (must equal the clock's).
      batch: ``None`` for one copy (python floats in and out) or B for B independent copies
        (arrays of shape (B,) in and out).
    """

    config_class: ClassVar[type[ControllerConfig]]
    #: recorded inputs the law reads each tick besides reference and measurement, by name
    #: (column names of the recording's mapping, ``ColumnMapping.inputs``); () reads none.
    inputs: ClassVar[tuple[str, ...]] = ()

    def __init__(self, config: Any, dt: float, *, batch: int | None = None) -> None:
        cls = self.config_class
        if config is None:
            config = cls()
        elif isinstance(config, Mapping):
            config = cls.from_mapping(config)
        elif not isinstance(config, cls):
            raise ConfigError(
                f"{type(self).__name__} config must be a {cls.__name__} instance, a mapping of "
                f"its fields, or None for the defaults; got {type(config).__name__}"
            )
        self._config = config
        check_input_names(type(self))
        self._dt = check_dt(dt)
        self._batch = check_batch(batch)

    @property
    def config(self) -> ControllerConfig:
        """The law's parameters (frozen)."""
        return self._config

    @property
    def dt(self) -> float:
        """The sample period, seconds."""
        return self._dt

    @property
    def batch(self) -> int | None:
        """``None`` for one copy, else the number of copies B."""
        return self._batch

    @abc.abstractmethod
    def reset(self) -> None:
        """Back to the initial state: initial weights, u_prev = 0 V, histories zero."""

    @abc.abstractmethod
    def step(self, reference: npt.ArrayLike, measurement: npt.ArrayLike,
             inputs: Mapping[str, float | np.ndarray] | None = None) -> float | np.ndarray:
        """One sample: reference and measurement in volts -> command in volts.

        Shapes: python floats (batch=None) or (B,) arrays (a scalar broadcasts); returns a
        python float or a new (B,) float64 array. Non-finite input raises ValueError.
        inputs: only for a class that declares ``inputs``: each declared name -> this tick's
        value (a python float, or a (B,) array); a class declaring none may leave it out of
        its signature, and the loop never passes it.
        """

    @property
    @abc.abstractmethod
    def state(self) -> Mapping[str, float | np.ndarray]:
        """Read-only view of the internal state for logging, describing the step just taken."""

    def config_toml(self) -> str:
        """The full config as TOML text, every field included."""
        return self._config.to_toml()

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self._config!r}, dt={self._dt!r}, batch={self._batch!r})"
