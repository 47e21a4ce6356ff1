"""Stability margins of the closed loop, from a numerical linearisation of the twin.

  plants = discrete_plants([params], period=1e-3, angles=[1.2566], loop_delays=[1])   # B variants at once
  ctl = controller_polynomials("afir", config, weights=theta, dt=1e-3)
  (m,) = loop_margins(plants, [ctl])    # m.gain_margin (dB), m.phase_margin (deg), m.stable

Margins from L = C·P·z^−d on the unit circle; stability from the poles of 1 + L = 0."""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.polynomial.polynomial as P
from scipy import linalg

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


@dataclass(frozen=True)
class ControllerPolynomials:
    """C(z) = num(z⁻¹)/den(z⁻¹), coefficients ascending in z⁻¹; `kind` says whence."""

    num: np.ndarray
    den: np.ndarray
    kind: str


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
        return {k: json_ready(v) for k, v in dataclasses.asdict(self).items()}


def _horner(rows: Sequence[np.ndarray], q: np.ndarray) -> np.ndarray:
    """(B, m) Σ_i rows[b][i]·q^i, q (m,), by Horner's rule in place (numpy's polyval's arithmetic,
    without its (B, m) temporaries); shorter rows are zero-padded, which adds nothing."""
    out = np.zeros((len(rows), q.size), dtype=complex)
    for ci in np.array(list(itertools.zip_longest(*rows, fillvalue=0.0)), dtype=float)[::-1]:  # (k, B)
        out *= q
        out += ci[:, None]
    return out


def holding_command(params: TwinParams, angle: float) -> float:
    """DAQ volts that hold the link at rest at `angle` against gravity (friction-free model)."""
    pc = plant_coefficients(params)
    amp = params.amplifier
    need = pc.gravity * math.sin(angle) / pc.torque_per_volt  # at the amplifier's input, positive gain
    if need < 0 and amp.gain_negative is not None:
        need *= amp.gain / amp.gain_negative
    if need != 0 and amp.deadband:
        need += math.copysign(amp.deadband, need)
    return need - amp.offset


def discrete_plants(variants: Sequence[TwinParams], *, period: float, angles: Sequence[float],
                    loop_delays: Sequence[int]) -> list[DiscretePlant]:
    """Each variant's `continuous_plant` (one model layout, as a BatchTwin's) at its angle (rad), then one
    stacked ZOH at `period` (scipy's `cont2discrete` zoh: expm([[A, B], [0, 0]]·T)) and transfer function."""
    plants = [continuous_plant(p, period=period, angle=q, loop_delay=d)
              for p, q, d in zip(variants, angles, loop_delays, strict=True)]
    a, b, c = (np.stack([plant[i] for plant in plants]) for i in range(3))
    nx = a.shape[1]
    em = np.zeros((len(a), nx + 1, nx + 1))
    em[:, :nx, :nx], em[:, :nx, nx:] = a, b
    ms = linalg.expm(period * em)[:, :nx]  # [A_d, B_d]
    # scipy's ss2tf with D = 0: den = poly(A_d), num = poly(A_d − B_d·C) − den (degree nx in z: ascending in z⁻¹)
    den = np.array([np.poly(r) for r in np.linalg.eigvals(ms[:, :, :nx])])
    num = np.array([np.poly(r) for r in np.linalg.eigvals(ms[:, :, :nx] - ms[:, :, nx:] @ c)]) - den
    return [DiscretePlant(num=n, den=d, delay=delay, period=period, angle=float(q), hold=float(hold), note=note)
            for n, d, q, (*_, hold, delay, note) in zip(num, den, angles, plants)]


def continuous_plant(params: TwinParams, *, period: float, angle: float, loop_delay: int = 0
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, int, str]:
    """(A (nx, nx), B (nx, 1), C (1, nx), hold V, delay whole ticks, note): the twin's plant
    linearised at rest at `angle` (rad), DAQ volts in, sensor volts out, and what it leaves out."""
    lin = params.with_values({"joint.frictionloss": 0.0, "gear.backlash": 0.0})  # not differentiable: left out
    model = compile_model(lin)
    chain = SignalChain(lin)
    hold = holding_command(lin, angle)
    ctrl = float(chain.command_to_ctrl(float(hold)))
    a, b = linearize(model, qpos=angle, ctrl=ctrl)
    # hinge joints only: d(qpos)/dt = qvel exactly; `linearize` reads these rows off one
    # semi-implicit Euler step, which leaves O(dt) terms in them (they move P's zero near z = -1)
    nv = model.nv
    a[:nv, :] = 0.0
    a[:nv, nv:2 * nv] = np.eye(nv)
    b = b[:, :1] * chain.command_slope(hold)  # DAQ volts in (the amplifier's gain on this side of zero)
    b[:nv] = 0.0
    c = np.zeros((1, a.shape[0]))
    c[0, 0] = chain.volts_per_rad  # qpos of the hinge (the only joint without backlash)
    notes = ["Coulomb friction and backlash left out", "converters ideal"]
    if params.amplifier.deadband:
        notes.append(f"amplifier dead zone ±{params.amplifier.deadband:g} V left out")
    amp_ticks = params.amplifier.delay / period
    delay = int(loop_delay) + int(round(amp_ticks))
    if not math.isclose(amp_ticks, round(amp_ticks), abs_tol=1e-9):
        notes.append(f"amplifier delay {params.amplifier.delay:g} s rounded to {round(amp_ticks)} ticks")
    motor = model.actuator("motor").id
    lo, hi = model.actuator_ctrlrange[motor]
    if model.actuator_ctrllimited[motor] and not lo <= ctrl <= hi:
        notes.append(f"holding {angle:.3f} rad needs {hold:.2f} V, beyond the amplifier's range (saturated: B = 0)")
    return a, b, c, hold, delay, "; ".join(notes)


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


def closed_loop_poles(plants: Sequence[DiscretePlant], ctls: Sequence[ControllerPolynomials]) -> list[np.ndarray]:
    """Each loop's roots in z of den_c·den_p + num_c·num_p·z^−d (ascending in z⁻¹ = descending in z),
    as np.roots finds them (its companion matrix's eigenvalues), in one eigvals per degree."""
    chars = [np.trim_zeros(P.polyadd(P.polymul(c.den, p.den), P.polymul(c.num, np.r_[np.zeros(p.delay), p.num])))
             for p, c in zip(plants, ctls)]  # zero roots (trailing zeros) left out: they add nothing to stability
    poles = [np.empty(0)] * len(chars)
    for n in {len(ch) for ch in chars} - {0, 1}:
        which = [j for j, ch in enumerate(chars) if len(ch) == n]
        companion = np.zeros((len(which), n - 1, n - 1))
        companion[:, 1:, :-1] = np.eye(n - 2)
        companion[:, 0] = [-chars[j][1:] / chars[j][0] for j in which]
        for j, roots in zip(which, np.linalg.eigvals(companion)):
            poles[j] = roots
    return poles


def loop_responses(plants: Sequence[DiscretePlant], ctls: Sequence[ControllerPolynomials], w: np.ndarray) -> np.ndarray:
    """(B, m) L_b(e^{jωT}) = C_b·P_b·z^−d_b of each plant (one period) with its controller at w (m,), rad/s."""
    q = np.exp(-1j * np.asarray(w) * plants[0].period)  # z⁻¹
    c_num, c_den, p_num, p_den = (_horner([getattr(x, name) for x in xs], q) for xs, name in
                                  ((ctls, "num"), (ctls, "den"), (plants, "num"), (plants, "den")))
    return c_num / c_den * (p_num / p_den * q ** np.array([p.delay for p in plants])[:, None])


def frequency_grid(period: float, n: int = 4000) -> np.ndarray:
    """Log-spaced rad/s from 1e-3 to the Nyquist frequency π/T."""
    return np.logspace(-3, math.log10(math.pi / period), n)


def loop_margins(plants: Sequence[DiscretePlant], ctls: Sequence[ControllerPolynomials]) -> list[Margins]:
    """Gain and phase margins of each L = C·P (negative feedback; one period) on `frequency_grid`, and stability."""
    period = plants[0].period
    w = frequency_grid(period)
    lw = loop_responses(plants, ctls, w)
    mags = np.abs(lw)
    phases = np.unwrap(np.angle(lw), axis=1)
    phases -= 2 * np.pi * np.round(phases[:, :1] / (2 * np.pi))  # start in (−π, π]
    ks = np.floor((phases + np.pi) / (2 * np.pi))  # crossings of ±180° (mod 360°) change k
    with np.errstate(divide="ignore", invalid="ignore"):  # a crossover exactly at DC or Nyquist (L real there)
        ends = loop_responses(plants, ctls, np.array([0.0, math.pi / period]))
    out = []
    for mag, phase, k, l_ends, poles in zip(mags, phases, ks, ends, closed_loop_poles(plants, ctls)):
        radius = float(np.max(np.abs(poles))) if poles.size else 0.0
        gm, w_pc = math.inf, math.nan
        for i in np.flatnonzero(np.diff(k) != 0):
            target = (max(k[i], k[i + 1])) * 2 * np.pi - np.pi
            f = (target - phase[i]) / (phase[i + 1] - phase[i])
            m = math.exp((1 - f) * math.log(max(mag[i], 1e-300)) + f * math.log(max(mag[i + 1], 1e-300)))
            g = -20 * math.log10(m) if m > 0 else math.inf
            if g < gm:
                gm, w_pc = g, float(w[i] * (w[i + 1] / w[i]) ** f)
        for w_end, l_end in zip((0.0, math.pi / period), map(complex, l_ends)):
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
        out.append(Margins(float(gm), float(pm), w_pc, w_gc, radius < 1.0, radius))
    return out

