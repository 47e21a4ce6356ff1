"""The firmware control laws of the gkeiel DC servo rig, as controllers a rerun can run.

  ctl = make_controller("examples/rigs/gkeiel.py:GkeielPID", {"kp": 9.26, "ki": 13.0, "kd": 0.05},
                        dt=0.002)                     # or --controller examples/rigs/gkeiel.py:GkeielPID
  name, config = run_controller("dc_motor_position_control_pid_step")   # the law of a recording

The rig (../shared/data/gkeiel_dc_servo/PROVENANCE.md): an Arduino at T = 2 ms computes
e = r − y in degrees from a 10-bit potentiometer reading and writes u in firmware units
(±1000 = ±100 % PWM duty, saturated there). Each law here is that file's discrete law, with
its gains in firmware units, exactly as PROVENANCE.md documents it, and works on a batch of
copies like every controller.

Units at the seam. The controller receives reference and measurement in the twin's sensor
volts and converts the error to degrees with `deg_per_volt` (180: the `gkeiel-servo`
preset's potentiometer, 1/π V/rad, the ADC's ±10 V spanning the pot's ±1800°); it writes
u_fw · `command_per_unit` (0.01: ±1000 = ±100 % duty = ±10 V, as examples/mappings/
gkeiel_dc_servo.toml maps the recordings' command column). The sample period T is the
controller's dt.

Not part of the product: `compare` finds a gkeiel recording's law here through
srarm_twin.rigs.gkeiel.run_controller (in a checkout of the repository).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
import numpy.typing as npt

from controllers.base import Controller, as_batch_input, as_scalar_input
from controllers.config import ConfigError, ControllerConfig, check_float, check_int

__all__ = ["GkeielPID", "GkeielPIDConfig", "GkeielRelay", "GkeielRelayConfig", "GkeielRepetitive",
           "GkeielRepetitiveConfig", "GkeielResonant", "GkeielResonantConfig", "RUNS", "run_controller"]

_any = lambda v: True  # noqa: E731
_pos = lambda v: v > 0  # noqa: E731


@dataclasses.dataclass(frozen=True)
class _SeamConfig(ControllerConfig):
    """Shared fields. deg_per_volt: degrees per volt of error at the seam. command_per_unit:
    command written per firmware unit. u_limit: saturation, firmware units."""

    deg_per_volt: float = 180.0
    command_per_unit: float = 0.01
    u_limit: float = 1000.0

    def _check_seam(self) -> None:
        check_float(self, "deg_per_volt", expected="a finite number > 0", ok=_pos)
        check_float(self, "command_per_unit", expected="a finite number > 0", ok=_pos)
        check_float(self, "u_limit", expected="a finite number > 0 (firmware units)", ok=_pos)


class _FirmwareLaw(Controller):
    """Common plumbing: (B,) arrays inside, floats outside for a single copy."""

    def __init__(self, config: Any, dt: float, *, batch: int | None = None) -> None:
        super().__init__(config, dt, batch=batch)
        self._n = 1 if self._batch is None else self._batch
        self.reset()

    def _inputs(self, reference: npt.ArrayLike, measurement: npt.ArrayLike) -> np.ndarray:
        if self._batch is None:
            r = as_scalar_input(reference, "reference")
            y = as_scalar_input(measurement, "measurement")
            return np.array([(r - y) * self._config.deg_per_volt])
        r = as_batch_input(reference, "reference", self._batch)
        y = as_batch_input(measurement, "measurement", self._batch)
        return (r - y) * self._config.deg_per_volt

    def _output(self, u_fw: np.ndarray) -> float | np.ndarray:
        lim = self._config.u_limit
        u = np.clip(u_fw, -lim, lim)
        self._u = u
        out = u * self._config.command_per_unit
        return float(out[0]) if self._batch is None else out

    def _view(self, **arrays: np.ndarray) -> Mapping[str, float | np.ndarray]:
        out: dict[str, float | np.ndarray] = {}
        for k, a in arrays.items():
            if self._batch is None:
                out[k] = float(a[0])
            else:
                v = a.view()
                v.flags.writeable = False
                out[k] = v
        return MappingProxyType(out)


# --------------------------------------------------------------------------- PID
@dataclasses.dataclass(frozen=True)
class GkeielPIDConfig(_SeamConfig):
    """Files 2 and 3. kp (/deg), ki (/(deg·s)), kd (s/deg) in firmware units; p: the
    derivative filter constant, rad/s. integral0: the integrator's state at the first step,
    firmware units (the firmware runs on r = 0 for t_ini s before logging, so a rest angle
    one count off zero leaves an integral behind). Defaults: file 3 (pid_step)."""

    kp: float = 9.26
    ki: float = 13.0
    kd: float = 0.05
    p: float = 1.0
    integral0: float = 0.0

    def __post_init__(self) -> None:
        self._check_seam()
        for name in ("kp", "ki", "kd"):
            check_float(self, name, expected="a finite number", ok=_any)
        check_float(self, "p", expected="a finite number of rad/s >= 0", ok=lambda v: v >= 0)
        check_float(self, "integral0", expected="a finite number (firmware units)", ok=_any)


class GkeielPID(_FirmwareLaw):
    """u_i[k] = u_i[k−1] + ki·T·(e[k] + e[k−1])/2;
    u_d[k] = u_d[k−1]·(2 − pT)/(2 + pT) + 2p·kd/(2 + pT)·(e[k] − e[k−1]);
    u = sat(kp·e + u_i + u_d), no anti-windup; e[−1] = 0 (the arm at rest on r = 0 before)."""

    config_class = GkeielPIDConfig

    def reset(self) -> None:
        c, t = self._config, self._dt
        # the law's constant factors, each computed as the law writes it (the same bits)
        self._ki_t, self._pt = c.ki * t, c.p * t
        self._kd_gain = 2 * c.p * c.kd / (2 + self._pt)
        if self._batch is None:  # one copy: python floats (a (1,) array per operation costs more)
            self._e1 = self._ud = self._u = self._e = 0.0
            self._ui = float(c.integral0)
            return
        n = self._n
        self._e1 = np.zeros(n)
        self._ui = np.full(n, c.integral0)
        self._ud = np.zeros(n)
        self._u = np.zeros(n)
        self._e = np.zeros(n)

    def step(self, reference: npt.ArrayLike, measurement: npt.ArrayLike) -> float | np.ndarray:
        c, pt = self._config, self._pt
        if self._batch is None:
            return self._step_one(reference, measurement)
        e = _batch_error(self, reference, measurement)
        self._ui = self._ui + self._ki_t * (e + self._e1) / 2
        self._ud = self._ud * (2 - pt) / (2 + pt) + self._kd_gain * (e - self._e1)
        self._e1 = e
        self._e = e
        lim = c.u_limit
        self._u = u = np.minimum(np.maximum(c.kp * e + self._ui + self._ud, -lim), lim)
        return u * c.command_per_unit

    def _step_one(self, reference: float, measurement: float) -> float:
        """`step` for one copy in python floats: the same operations in the same order."""
        c, pt = self._config, self._pt
        r = reference if type(reference) is float else as_scalar_input(reference, "reference")
        y = measurement if type(measurement) is float else as_scalar_input(measurement, "measurement")
        d = r - y
        if d - d != 0.0:  # nan or ±inf: a reading or reference that is not finite
            as_scalar_input(r, "reference")
            as_scalar_input(y, "measurement")
        e = d * c.deg_per_volt
        self._ui = self._ui + self._ki_t * (e + self._e1) / 2
        self._ud = self._ud * (2 - pt) / (2 + pt) + self._kd_gain * (e - self._e1)
        self._e1 = self._e = e
        lim = c.u_limit
        u = c.kp * e + self._ui + self._ud
        self._u = u = min(max(u, -lim), lim)
        return u * c.command_per_unit

    @property
    def state(self) -> Mapping[str, float | np.ndarray]:
        if self._batch is None:
            return MappingProxyType({"error": self._e, "integral": self._ui, "derivative": self._ud, "u_fw": self._u})
        return self._view(error=self._e, integral=self._ui, derivative=self._ud, u_fw=self._u)


def _batch_error(law: _FirmwareLaw, reference: npt.ArrayLike, measurement: npt.ArrayLike) -> np.ndarray:
    """(r − y)·deg_per_volt, (B,) degrees, for a batch: a (B,) float measurement and a float or
    (B,) float reference take one finiteness check of the difference; anything else (or a
    non-finite difference) is checked input by input (`as_batch_input`, whose errors name the
    input and the copy)."""
    b = law._batch
    if (type(measurement) is np.ndarray and measurement.shape == (b,) and measurement.dtype == np.float64
            and (type(reference) is float or (type(reference) is np.ndarray and reference.shape == (b,)
                                              and reference.dtype == np.float64))):
        d = reference - measurement
        if np.isfinite(d).all():
            return d * law._config.deg_per_volt
    r = as_batch_input(reference, "reference", b)
    y = as_batch_input(measurement, "measurement", b)
    return (r - y) * law._config.deg_per_volt


# --------------------------------------------------------------------------- relay
@dataclasses.dataclass(frozen=True)
class GkeielRelayConfig(_SeamConfig):
    """File 1. dead: hysteresis half-width, deg. initial: the output before the first
    switch, firmware units."""

    dead: float = 4.0
    initial: float = 0.0

    def __post_init__(self) -> None:
        self._check_seam()
        check_float(self, "dead", expected="a finite number of deg >= 0", ok=lambda v: v >= 0)
        check_float(self, "initial", expected="a finite number", ok=_any)


class GkeielRelay(_FirmwareLaw):
    """u = +u_limit if e > dead, −u_limit if e < −dead, else the previous u."""

    config_class = GkeielRelayConfig

    def reset(self) -> None:
        self._u = np.full(self._n, self._config.initial)
        self._e = np.zeros(self._n)

    def step(self, reference: npt.ArrayLike, measurement: npt.ArrayLike) -> float | np.ndarray:
        c = self._config
        e = self._inputs(reference, measurement)
        self._e = e
        u = np.where(e > c.dead, c.u_limit, np.where(e < -c.dead, -c.u_limit, self._u))
        return self._output(u)

    @property
    def state(self) -> Mapping[str, float | np.ndarray]:
        return self._view(error=self._e, u_fw=self._u)


# --------------------------------------------------------------------------- resonant
@dataclasses.dataclass(frozen=True)
class GkeielResonantConfig(_SeamConfig):
    """Files 4 (PR), 8 and 9 (PMR): u = sat(kp·e + Σ_h R_h(e)), each mode
    R_h(s) = k_h·s/(s² + 2ξω_h·s + ω_h²), ω_h = h·omega, discretised by Tustin (prewarped at
    ω_h when prewarp). kp, kr: firmware units; omega: rad/s; harmonics: the h of each mode;
    harmonic_gain "inverse" (k_h = kr/h) or "equal" (k_h = kr); deadzone: |e| below it is
    taken as 0, deg. float32: round the coefficients to 32-bit floats as the firmware's (AVR
    `double` is 32-bit); it moves a lightly damped resonance by a few per cent. Defaults: file 4."""

    kp: float = 92.6
    kr: float = 200.0
    omega: float = 2 * math.pi * 0.1
    xi: float = 0.0
    harmonics: tuple[int, ...] = (1,)
    harmonic_gain: str = "inverse"
    prewarp: bool = False
    deadzone: float = 0.0
    float32: bool = True

    def __post_init__(self) -> None:
        self._check_seam()
        check_float(self, "kp", expected="a finite number", ok=_any)
        check_float(self, "kr", expected="a finite number", ok=_any)
        check_float(self, "omega", expected="a finite number of rad/s > 0", ok=_pos)
        check_float(self, "xi", expected="a finite number >= 0", ok=lambda v: v >= 0)
        check_float(self, "deadzone", expected="a finite number of deg >= 0", ok=lambda v: v >= 0)
        h = tuple(self.harmonics) if isinstance(self.harmonics, (list, tuple)) else None
        if not h or not all(isinstance(x, int) and not isinstance(x, bool) and x >= 1 for x in h):
            raise ConfigError(f"GkeielResonantConfig.harmonics must be a list of integers >= 1, got {self.harmonics!r}")
        object.__setattr__(self, "harmonics", h)
        if self.harmonic_gain not in ("inverse", "equal"):
            raise ConfigError(f"GkeielResonantConfig.harmonic_gain must be 'inverse' or 'equal', got {self.harmonic_gain!r}")
        if not isinstance(self.prewarp, bool):
            raise ConfigError(f"GkeielResonantConfig.prewarp must be true or false, got {self.prewarp!r}")


def resonant_coefficients(k: float, omega: float, xi: float, dt: float, prewarp: bool, *,
                          dtype: type = float) -> tuple[float, float, float, float]:
    """Tustin (optionally prewarped at omega) of k·s/(s² + 2ξω·s + ω²):
    y[k] = b0·e[k] + b2·e[k−2] − a1·y[k−1] − a2·y[k−2]; returns (b0, b2, a1, a2),
    computed in `dtype` arithmetic (np.float32 to reproduce the firmware's rounding)."""
    k, omega, xi, dt = (dtype(x) for x in (k, omega, xi, dt))
    two = dtype(2.0)
    a = omega / dtype(math.tan(omega * dt / two)) if prewarp else two / dt
    den = a * a + two * xi * omega * a + omega * omega
    b0 = k * a / den
    a1 = two * (omega * omega - a * a) / den
    a2 = (a * a - two * xi * omega * a + omega * omega) / den
    return float(b0), float(-b0), float(a1), float(a2)


class GkeielResonant(_FirmwareLaw):
    """Proportional plus (multi-)resonant, one second-order section per harmonic."""

    config_class = GkeielResonantConfig

    def __init__(self, config: Any, dt: float, *, batch: int | None = None) -> None:
        super().__init__(config, dt, batch=batch)

    def reset(self) -> None:
        c = self._config
        gains = [c.kr / h if c.harmonic_gain == "inverse" else c.kr for h in c.harmonics]
        dtype = np.float32 if c.float32 else float
        coef = [resonant_coefficients(g, h * c.omega, c.xi, self._dt, c.prewarp, dtype=dtype)
                for g, h in zip(gains, c.harmonics)]
        self._coef = np.array(coef)                       # (M, 4)
        m, n = len(coef), self._n
        self._y1 = np.zeros((m, n))
        self._y2 = np.zeros((m, n))
        self._e1 = np.zeros(n)
        self._e2 = np.zeros(n)
        self._u = np.zeros(n)
        self._e = np.zeros(n)

    def step(self, reference: npt.ArrayLike, measurement: npt.ArrayLike) -> float | np.ndarray:
        c = self._config
        e = self._inputs(reference, measurement)
        if c.deadzone > 0:
            e = np.where(np.abs(e) < c.deadzone, 0.0, e)
        b0, b2, a1, a2 = (self._coef[:, i:i + 1] for i in range(4))
        if c.float32:
            f = np.float32
            b0, b2, a1, a2 = (x.astype(f) for x in (b0, b2, a1, a2))
            y = (((b0 * e.astype(f) + b2 * self._e2.astype(f)) - a1 * self._y1.astype(f))
                 - a2 * self._y2.astype(f)).astype(float)
        else:
            y = b0 * e + b2 * self._e2 - a1 * self._y1 - a2 * self._y2
        self._y2, self._y1 = self._y1, y
        self._e2, self._e1 = self._e1, e
        self._e = e
        return self._output(c.kp * e + y.sum(axis=0))

    @property
    def state(self) -> Mapping[str, float | np.ndarray]:
        return self._view(error=self._e, resonant=self._y1.sum(axis=0), u_fw=self._u)


# --------------------------------------------------------------------------- repetitive
@dataclasses.dataclass(frozen=True)
class GkeielRepetitiveConfig(_SeamConfig):
    """Files 5 and 6: u = sat(kp·e + u_r), u_r refreshed every `every` steps and held:
    u_r[m] = kr·(e[m] + ½·e[m − period] + ½·e[m − period − 1]) over the errors at the
    refreshes (the terms of refreshes before the first are 0). phase: the step (0 ≤ phase <
    every) of the first refresh. Defaults: file 5 (kp 20, kr 70, every 20, period 250, the
    first refresh at row 18 of the recording, as the data show)."""

    kp: float = 20.0
    kr: float = 70.0
    every: int = 20
    period: int = 250
    phase: int = 18

    def __post_init__(self) -> None:
        self._check_seam()
        check_float(self, "kp", expected="a finite number", ok=_any)
        check_float(self, "kr", expected="a finite number", ok=_any)
        check_int(self, "every", expected="an integer >= 1", ok=lambda v: v >= 1)
        check_int(self, "period", expected="an integer >= 1", ok=lambda v: v >= 1)
        check_int(self, "phase", expected="an integer in 0..every-1", ok=lambda v: 0 <= v < self.every)


class GkeielRepetitive(_FirmwareLaw):
    """Proportional plus a held repetitive term; see GkeielRepetitiveConfig."""

    config_class = GkeielRepetitiveConfig

    def reset(self) -> None:
        n = self._n
        self._k = 0
        self._hist: list[np.ndarray] = []
        self._ur = np.zeros(n)
        self._u = np.zeros(n)
        self._e = np.zeros(n)

    def step(self, reference: npt.ArrayLike, measurement: npt.ArrayLike) -> float | np.ndarray:
        c = self._config
        e = self._inputs(reference, measurement)
        if self._k >= c.phase and (self._k - c.phase) % c.every == 0:
            hist = self._hist
            m = len(hist)
            old = lambda j: hist[j] if 0 <= j < m else 0.0  # noqa: E731
            self._ur = c.kr * (e + 0.5 * old(m - c.period) + 0.5 * old(m - c.period - 1))
            hist.append(e)
            if len(hist) > c.period + 2:
                del hist[0: len(hist) - (c.period + 2)]
                # keep indices relative: the list now always ends at the newest refresh
        self._k += 1
        self._e = e
        return self._output(c.kp * e + self._ur)

    @property
    def state(self) -> Mapping[str, float | np.ndarray]:
        return self._view(error=self._e, repetitive=self._ur, u_fw=self._u)


# --------------------------------------------------------------------------- the recordings' laws
_MOD = str(Path(__file__).resolve())   # the law as "path/gkeiel.py:Class", from any folder
RUNS: dict[str, tuple[str, dict[str, Any]]] = {
    "dc_motor_relay_method": (f"{_MOD}:GkeielRelay", {"dead": 4.0}),
    "dc_motor_position_control_pid": (f"{_MOD}:GkeielPID", {"kp": 69.45, "ki": 434.0625, "kd": 0.173625, "p": 1.0, "integral0": -334.45}),
    "dc_motor_position_control_pid_step": (f"{_MOD}:GkeielPID", {"kp": 9.26, "ki": 13.0, "kd": 0.05, "p": 1.0, "integral0": 124.6}),
    "dc_motor_position_control_pr": (f"{_MOD}:GkeielResonant", {"kp": 92.6, "kr": 200.0, "omega": 2 * math.pi * 0.1}),
    "dc_motor_position_control_repetitive": (f"{_MOD}:GkeielRepetitive", {"kp": 20.0, "kr": 70.0, "every": 20,
                                                                          "period": 250, "phase": 18}),
    "dc_motor_position_control_pmr_triangular/data_h1": (f"{_MOD}:GkeielResonant", {
        "kp": 50.0, "kr": 50.0, "omega": 2 * math.pi / 5, "xi": 0.001, "harmonics": [1], "prewarp": True,
        "deadzone": 1.0}),
    "dc_motor_position_control_pmr_triangular/data_h6": (f"{_MOD}:GkeielResonant", {
        "kp": 50.0, "kr": 50.0, "omega": 2 * math.pi / 5, "xi": 0.001, "harmonics": [1, 3, 5, 7, 9, 11],
        "prewarp": True, "deadzone": 1.0}),
}
"""The law of each recording (folder, or folder/file stem) that PROVENANCE.md documents
exactly: (controller path, config). Files 6 (repetitive step: its refresh phase drifts
through the file) and 7 (triangular repetitive: firmware not in the repository) are absent."""


def run_controller(name: str) -> tuple[str, dict[str, Any]]:
    """The (controller path, config) of a recording by folder name, folder/file stem or path."""
    from srarm_twin.core.userinput import did_you_mean

    key = str(name).replace("\\", "/").removesuffix(".csv")
    for run in sorted(RUNS, key=len, reverse=True):
        if key.endswith(run) or key.endswith(run + "/data"):
            return RUNS[run]
    hint = did_you_mean(key.split("/")[-1], RUNS)
    raise LookupError(f"no documented gkeiel controller for {name!r}{hint} (known: {', '.join(RUNS)})")
