"""Stability margins of the closed loop, from a numerical linearisation of the twin.

  plant = discrete_plant(params, period=1e-3, angle=1.2566, loop_delay=1)
  ctl = controller_polynomials("afir", config, weights=theta, dt=1e-3)
  m = loop_margins(plant, ctl)          # m.gain_margin (dB), m.phase_margin (deg), m.stable

P(z): MuJoCo's Jacobian (`plant.model.linearize`) at rest at the operating angle, held by the
gravity-balancing command, zero-order-hold discretised; DAQ volts in, sensor volts out, one
tick inherent, loop and amplifier delay as z^−d. Coulomb friction, backlash and converters
are left out. C(z): the frozen AFIR weights Σ θ_i z^−i, or the discrete PID. Margins from
L = C·P·z^−d on the unit circle; stability from the poles of 1 + L = 0."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.polynomial.polynomial as P
from scipy import signal

from srarm_twin.plant.chain import SignalChain
from srarm_twin.plant.model import compile_model, linearize, plant_coefficients
from srarm_twin.core.jsonout import json_ready
from srarm_twin.core.params import TwinParams


@dataclass(frozen=True)
class DiscretePlant:
    """P(z) = num(z⁻¹)/den(z⁻¹) · z^−delay: DAQ volts in, measured volts out.

    num, den: ascending in z⁻¹. angle: operating point, rad. hold: the command holding it, V.
    delay: whole ticks (loop + amplifier). period: s. note: what was left out or approximated."""

    num: np.ndarray
    den: np.ndarray
    delay: int
    period: float
    angle: float
    hold: float
    note: str = ""

    def response(self, w: np.ndarray) -> np.ndarray:
        """P(e^{jωT}) at angular frequencies w, rad/s."""
        q = np.exp(-1j * np.asarray(w) * self.period)
        return P.polyval(q, self.num) / P.polyval(q, self.den) * q**self.delay


@dataclass(frozen=True)
class ControllerPolynomials:
    """C(z) = num(z⁻¹)/den(z⁻¹), coefficients ascending in z⁻¹; `kind` says whence."""

    num: np.ndarray
    den: np.ndarray
    kind: str

    def response(self, w: np.ndarray, period: float) -> np.ndarray:
        q = np.exp(-1j * np.asarray(w) * period)
        return P.polyval(q, self.num) / P.polyval(q, self.den)


@dataclass(frozen=True)
class Margins:
    """Gain margin (dB) at the phase crossover w_pc (rad/s), phase margin (deg) at the gain
    crossover w_gc; inf where there is no crossover. stable: every closed-loop pole inside the
    unit circle; spectral_radius: the largest pole modulus."""

    gain_margin: float
    phase_margin: float
    w_pc: float
    w_gc: float
    stable: bool
    spectral_radius: float

    def to_mapping(self) -> dict[str, Any]:
        return {k: json_ready(getattr(self, k)) for k in
                ("gain_margin", "phase_margin", "w_pc", "w_gc", "stable", "spectral_radius")}


def linear_params(params: TwinParams) -> TwinParams:
    """The parameters linearised: no Coulomb friction, no backlash (see the module docstring)."""
    return params.with_values({"joint.frictionloss": 0.0, "gear.backlash": 0.0})


def holding_command(params: TwinParams, angle: float) -> float:
    """DAQ volts that hold the link at rest at `angle` against gravity (friction-free model)."""
    pc = plant_coefficients(params)
    amp = params.amplifier
    need = pc.gravity * math.sin(angle) / pc.torque_per_volt  # at the amplifier's input, positive gain
    if need < 0 and getattr(amp, "gain_negative", None) is not None:
        need *= amp.gain / amp.gain_negative
    if need != 0 and getattr(amp, "deadband", 0.0):
        need += math.copysign(amp.deadband, need)
    return need - amp.offset


def discrete_plant(params: TwinParams, *, period: float, angle: float, loop_delay: int = 0) -> DiscretePlant:
    """The twin's linearised plant at rest at `angle` (rad), discretised with a ZOH at `period`."""
    lin = linear_params(params)
    model = compile_model(lin)
    chain = SignalChain(lin)
    hold = holding_command(lin, angle)
    ctrl = float(chain.command_to_ctrl(float(hold)))
    slope = chain.command_slope(hold)
    a, b = linearize(model, qpos=angle, ctrl=ctrl)
    # hinge joints only: d(qpos)/dt = qvel exactly; `linearize` reads these rows off one
    # semi-implicit Euler step, which leaves O(dt) terms in them (they move P's zero near z = -1)
    nv = model.nv
    a[:nv, :] = 0.0
    a[:nv, nv:2 * nv] = np.eye(nv)
    b = b[:, :1] * slope  # DAQ volts in (the amplifier's gain on this side of zero)
    b[:nv] = 0.0
    nx = a.shape[0]
    c = np.zeros((1, nx))
    c[0, 0] = chain.volts_per_rad  # qpos of the hinge (the only joint without backlash)
    ad, bd, cd, dd, _ = signal.cont2discrete((a, b, c, np.zeros((1, 1))), period, method="zoh")
    num, den = signal.ss2tf(ad, bd, cd, dd)
    num = np.atleast_1d(np.squeeze(num))
    den = np.atleast_1d(np.squeeze(den))
    notes = ["Coulomb friction and backlash left out", "converters ideal"]
    if getattr(params.amplifier, "deadband", 0.0):
        notes.append(f"amplifier dead zone ±{params.amplifier.deadband:g} V left out")
    amp_ticks = params.amplifier.delay / period
    delay = int(loop_delay) + int(round(amp_ticks))
    if not math.isclose(amp_ticks, round(amp_ticks), abs_tol=1e-9):
        notes.append(f"amplifier delay {params.amplifier.delay:g} s rounded to {round(amp_ticks)} ticks")
    motor = model.actuator("motor").id
    lo, hi = model.actuator_ctrlrange[motor]
    if model.actuator_ctrllimited[motor] and not lo <= ctrl <= hi:
        notes.append(f"holding {angle:.3f} rad needs {hold:.2f} V, beyond the amplifier's range (saturated: B = 0)")
    # ascending in z⁻¹ (both of degree nx in z: divide by z^nx)
    return DiscretePlant(num=num, den=den, delay=delay, period=period, angle=float(angle), hold=float(hold),
                         note="; ".join(notes))


def controller_polynomials(name: str, config: Any, *, weights: np.ndarray | None, dt: float) -> ControllerPolynomials | None:
    """C(z) of the converged controller: AFIR from its final weights, PID from its gains; None
    for a law whose linear form is not known here."""
    kind = name.strip().lower()
    if kind == "afir" and weights is not None:
        theta = np.asarray(weights, dtype=float).ravel()
        return ControllerPolynomials(theta.copy(), np.array([1.0]), "afir: C(z) = Σ θ_i z^-i (final weights)")
    if kind == "pid":
        kp, ki, kd, tf = (float(getattr(config, k)) for k in ("kp", "ki", "kd", "tf"))
        a_d, b_d = tf / (tf + dt), kd / (tf + dt)
        den = P.polymul([1.0, -1.0], [1.0, -a_d])
        num = P.polyadd(P.polyadd(kp * den, ki * dt * np.array([1.0, -a_d])), b_d * P.polymul([1.0, -1.0], [1.0, -1.0]))
        return ControllerPolynomials(num, den, "pid: kp + ki·dt/(1 − z⁻¹) + filtered backward-difference D")
    if kind == "none":
        return ControllerPolynomials(np.array([0.0]), np.array([1.0]), "open loop")
    return None


def closed_loop_poles(plant: DiscretePlant, ctl: ControllerPolynomials) -> np.ndarray:
    """Roots in z of den_c·den_p + num_c·num_p·z^−d (ascending in z⁻¹ = descending in z)."""
    shifted = np.concatenate([np.zeros(plant.delay), plant.num])
    char = P.polyadd(P.polymul(ctl.den, plant.den), P.polymul(ctl.num, shifted))
    char = np.trim_zeros(char, "b")
    return np.roots(char) if len(char) > 1 else np.empty(0)


def loop_response(plant: DiscretePlant, ctl: ControllerPolynomials, w: np.ndarray) -> np.ndarray:
    """L(e^{jωT}) = C·P·z^−d at w, rad/s."""
    return ctl.response(w, plant.period) * plant.response(w)


def frequency_grid(period: float, n: int = 4000) -> np.ndarray:
    """Log-spaced rad/s from 1e-3 to the Nyquist frequency π/T."""
    return np.logspace(-3, math.log10(math.pi / period), n)


def loop_margins(plant: DiscretePlant, ctl: ControllerPolynomials, *, n: int = 4000) -> Margins:
    """Gain and phase margins of L = C·P (negative feedback) and closed-loop stability."""
    poles = closed_loop_poles(plant, ctl)
    radius = float(np.max(np.abs(poles))) if poles.size else 0.0
    w = frequency_grid(plant.period, n)
    lw = loop_response(plant, ctl, w)
    mag = np.abs(lw)
    phase = np.unwrap(np.angle(lw))
    phase -= 2 * np.pi * np.round(phase[0] / (2 * np.pi))  # start in (−π, π]
    gm, w_pc = math.inf, math.nan
    k = np.floor((phase + np.pi) / (2 * np.pi))  # crossings of ±180° (mod 360°) change k
    for i in np.flatnonzero(np.diff(k) != 0):
        target = (max(k[i], k[i + 1])) * 2 * np.pi - np.pi
        f = (target - phase[i]) / (phase[i + 1] - phase[i])
        m = math.exp((1 - f) * math.log(max(mag[i], 1e-300)) + f * math.log(max(mag[i + 1], 1e-300)))
        g = -20 * math.log10(m) if m > 0 else math.inf
        if g < gm:
            gm, w_pc = g, float(w[i] * (w[i + 1] / w[i]) ** f)
    for w_end in (0.0, math.pi / plant.period):  # a crossover exactly at DC or Nyquist (L real there)
        with np.errstate(divide="ignore", invalid="ignore"):
            l_end = complex(loop_response(plant, ctl, np.array([w_end]))[0])
        if np.isfinite(l_end) and l_end.real < 0 and abs(l_end.imag) <= 1e-9 * abs(l_end):
            g = -20 * math.log10(abs(l_end))
            if g < gm:
                gm, w_pc = g, w_end
    pm, w_gc = math.inf, math.nan
    above = mag >= 1.0
    for i in np.flatnonzero(above[1:] != above[:-1]):
        f = -math.log(mag[i]) / (math.log(mag[i + 1]) - math.log(mag[i]))
        ph = phase[i] + f * (phase[i + 1] - phase[i])
        margin = math.degrees((ph + math.pi) % (2 * math.pi))
        margin = margin if margin <= 180 else margin - 360
        if margin < pm:
            pm, w_gc = margin, float(w[i] * (w[i + 1] / w[i]) ** f)
    return Margins(float(gm), float(pm), w_pc, w_gc, radius < 1.0, radius)


def margins_of(params: TwinParams, name: str, config: Any, *, weights: np.ndarray | None, period: float,
               angle: float, loop_delay: int = 0) -> tuple[Margins, DiscretePlant, ControllerPolynomials] | None:
    """Everything in one call; None where the controller's linear form is unknown."""
    ctl = controller_polynomials(name, config, weights=weights, dt=period)
    if ctl is None:
        return None
    plant = discrete_plant(params, period=period, angle=angle, loop_delay=loop_delay)
    return loop_margins(plant, ctl), plant, ctl
