"""The electrical and sensor chain between DAQ volts and the MuJoCo model's SI quantities.

  chain = SignalChain(params)
  ctrl = chain.command_to_ctrl(u_volts)        # DAC -> amplifier -> dcmotor control
  y = chain.angle_to_volts(q_rad, noise)       # potentiometer -> conditioning -> ADC

Each stage (as `core.params` defines it) is one scalar kernel of python floats that `plant.loops`
compiles and runs over arrays, a coefficient row per variant (`SignalChain.coefficients`). Rails and
current limits are the model's `ctrlrange`. The input delay: `HeldSignal.average`, `DelayLine`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import numpy.typing as npt

from srarm_twin.core.params import TwinParams

_TOL = 1e-9  # relative to a physics step: instants this close to a hold's boundary sit on it


#: the columns of `SignalChain.coefficients`, in the order `plant.loops` and the fused chunk read them
COLUMNS = ("dac_lsb", "full_scale", "riser", "amp_offset", "deadband", "ctrl_gain", "ctrl_gain_negative", "pwm",
           "pwm_counts", "duty_dead_zone", "supply", "adc_lsb", "adc_full_scale", "volts_per_rad", "sensor_offset",
           "noise_std", "sensor_range", "counts_per_rad", "wrap", "encoder", "coast", "emf_per_joint_velocity")


# -- the scalar chain: plain Python that numba compiles as it is (`srarm_twin.plant.loops`)

def quantize_kernel(volts: float, lsb: float, full_scale: float, riser: float) -> float:
    """A bipolar converter's reading of volts over ±full_scale; lsb = 0 means ideal (only the range clips);
    riser 0 (mid-tread): the nearest code, within [-full_scale, full_scale - lsb]. riser 1
    (mid-riser): (floor(v / lsb) + ½)·lsb, within [-full_scale + lsb/2, full_scale - lsb/2].
    NaN stays NaN (the loop's finite check trips on it); ±inf goes to the rail."""
    lo, hi = -full_scale, full_scale
    if lsb == 0.0:
        v = volts
    else:
        x = volts / lsb
        finite = x - x == 0.0
        if riser:
            v = (math.floor(x) + 0.5) * lsb if finite else volts
            lo, hi = -full_scale + 0.5 * lsb, full_scale - 0.5 * lsb
        else:
            v = round(x) * lsb if finite else volts
            hi = full_scale - lsb
    v = lo if lo > v else v
    return hi if hi < v else v


def drive_kernel(volts: float, amp_offset: float, deadband: float, gain: float, gain_negative: float,
                 pwm: float, pwm_counts: float, duty_dead_zone: float, supply: float) -> float:
    """The dcmotor control for one DAC output volts (already quantised): offset, dead zone, the gain
    on that side of zero (terminal V, K·i in current mode) and, with pwm, the duty stage (mean V)."""
    v = volts + amp_offset
    if deadband:
        m = abs(v) - deadband
        v = math.copysign(0.0 if 0.0 > m else m, v)
    ctrl = (gain if v >= 0.0 else gain_negative) * v
    if not pwm:
        return ctrl
    d = abs(ctrl)
    d = 1.0 if 1.0 < d else d
    if pwm_counts:
        d = round(d * pwm_counts) / pwm_counts
    d = d - duty_dead_zone
    d = 0.0 if 0.0 > d else d
    return math.copysign(d * supply, ctrl)


def potentiometer_kernel(angle: float, noise: float, volts_per_rad: float, offset: float, noise_std: float,
                         sensor_range: float) -> float:
    """A potentiometer's volts for a link angle, rad, before the ADC: clipped at ±sensor_range."""
    v = volts_per_rad * angle + offset + noise_std * noise
    v = -sensor_range if -sensor_range > v else v
    return sensor_range if sensor_range < v else v


def encoder_kernel(angle: float, counts_per_rad: float, wrap: float) -> float:
    """What a motor-shaft encoder reads of a gear output angle, rad at the load: floor(angle·counts_per_rad)
    counts (wrapped to [−wrap/2, wrap/2) where wrap > 0), as rad."""
    x = angle * counts_per_rad
    if x - x != 0.0:  # NaN or ±inf: not a count (the loop's finite check trips on it)
        return x / counts_per_rad
    c = math.floor(x)
    if wrap:
        half = wrap // 2
        return ((c + half) % wrap - half) / counts_per_rad
    return c / counts_per_rad


def coast_kernel(drive: float, joint_velocity: float, supply: float, emf_per_joint_velocity: float) -> float:
    """A coasting PWM bridge's voltage: drive (brake-mode mean volts |d|·supply·sign) plus the off
    phase's back-EMF (1 − |drive|/supply)·K·r·q̇; mean current |d|·(±supply − K·ω_m)/R. joint_velocity: rad/s."""
    return drive + (1.0 - abs(drive) / supply) * emf_per_joint_velocity * joint_velocity


def delay_block_kernel(hist: np.ndarray, k: int, m: int, w: np.ndarray, before: float, out: np.ndarray) -> None:
    """`DelayLine.block` of one variant into out (J,): hist (depth,) its ring of drives, k the
    tick, m its whole periods of delay, w (J,) each substep's weight of ctrl(k − m − 1)."""
    depth = hist.shape[0]
    cur = hist[(k - m) % depth] if k - m >= 0 else before
    prev = hist[(k - m - 1) % depth] if k - m - 1 >= 0 else before
    for j in range(out.shape[0]):
        wj = w[j]
        out[j] = cur if wj == 0.0 else (prev if wj == 1.0 else wj * prev + (1.0 - wj) * cur)


class SignalChain:
    """DAQ volts <-> MuJoCo control and joint angle, for one parameter set (or B: `stack`)."""

    def __init__(self, params: TwinParams) -> None:
        daq, amp, sensor, motor = params.daq, params.amplifier, params.sensor, params.motor
        self.full_scale, self.adc_full_scale = daq.dac_full_scale, daq.adc_full_scale
        self.dac_lsb, self.adc_lsb = daq.dac_lsb, daq.adc_lsb
        self.riser = 1.0 if daq.transfer == "mid-riser" else 0.0
        # amplifier: ctrl = ctrl_gain * (u + offset), the gain on that side of zero; current mode
        # hands K·i to the dcmotor; pwm mode: ctrl_gain is duty per volt, the duty stage makes it volts
        pwm = amp.mode == "pwm"
        unit = motor.k if amp.mode == "current" else 1.0 / daq.dac_full_scale if pwm else 1.0
        self.ctrl_gain = amp.gain * unit
        self.amp_offset = amp.offset
        self.deadband = amp.deadband
        self.ctrl_gain_negative = (amp.gain if amp.gain_negative is None else amp.gain_negative) * unit
        self.pwm = 1.0 if pwm else 0.0
        self.pwm_counts = float(amp.pwm_counts)
        self.duty_dead_zone = amp.duty_dead_zone
        self.supply = amp.supply if pwm else 0.0
        self.coast = 1.0 if pwm and amp.off_phase == "coast" else 0.0  # back-EMF only in the pulse
        self.emf_per_joint_velocity = motor.k * params.gear.ratio
        self.volts_per_rad = sensor.volts_per_rad
        self.sensor_offset = sensor.offset
        self.sensor_range, self.noise_std = sensor.range, sensor.noise
        # a motor-shaft encoder: counts per rad at the load, the register's wrap (0: none)
        self.encoder = 1.0 if sensor.kind == "encoder" else 0.0
        self.counts_per_rad = (sensor.cpr * params.gear.ratio / (2.0 * math.pi)) if sensor.cpr else 1.0
        self.wrap = float(sensor.wrap or 0)
        #: (B, K) float64: row b = variant b's numbers, in the order of `COLUMNS`
        self.coefficients = np.array([[getattr(self, name) for name in COLUMNS]], dtype=float)
        self._compiled()

    def _compiled(self) -> None:
        from srarm_twin.plant import loops  # numba: loaded with the first chain, not with this module

        self._loops, self._row = loops, self.coefficients[0]
        #: whether any variant's bridge coasts (its drive then needs `coast_kernel` every physics step)
        self.coasts = bool(self.coefficients[:, COLUMNS.index("coast")].any())

    @classmethod
    def stack(cls, chains: Sequence[SignalChain]) -> SignalChain:
        """One chain of B variants: `coefficients` (B, K), and each named coefficient a (B,) array."""
        stacked = object.__new__(cls)
        stacked.coefficients = np.concatenate([c.coefficients for c in chains])
        for i, name in enumerate(COLUMNS):
            setattr(stacked, name, stacked.coefficients[:, i])
        stacked._compiled()
        return stacked

    def _each(self, loop: Callable[..., None], *arrays: npt.ArrayLike) -> np.ndarray:
        """loop over the arrays broadcast together as (n, B) (B variants the last axis; one chain: any shape)."""
        parts = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in arrays))
        nb = self.coefficients.shape[0]
        flat = [np.ascontiguousarray(a).reshape(-1, nb) for a in parts]
        out = np.empty_like(flat[0])
        loop(*flat, self.coefficients, out)
        return out.reshape(parts[0].shape)

    def command_to_ctrl(self, volts: float | npt.ArrayLike) -> float | np.ndarray:
        """The dcmotor control for a DAQ output command in volts (V, or N·m in current mode):
        a python float, or an array ((n, B) or (B,); one chain: any shape), elementwise."""
        if isinstance(volts, float):
            return self._loops.drive(volts, self._row)
        return self._each(self._loops.drives, volts)

    def command_slope(self, volts: float) -> float:
        """d ctrl / d volts at a command (ideal converters; the gain on that side of zero)."""
        gain = self.ctrl_gain if volts + self.amp_offset >= 0 else self.ctrl_gain_negative
        return gain * self.supply if self.pwm else gain

    def angle_to_volts(self, angle: float | npt.ArrayLike, noise: float | npt.ArrayLike = 0.0) -> float | np.ndarray:
        """The sensor's volts for a link angle, rad (an encoder: the gear output's, without backlash play);
        noise: standard normal draws. A python float, or arrays as `command_to_ctrl` takes them."""
        if isinstance(angle, float):
            return self._loops.reading(angle, float(noise), self._row)
        return self._each(self._loops.readings, angle, noise)


class HeldSignal:
    """Piecewise-constant signals values[b, i] held on [times[i], times[i+1]), a row per variant;
    `before[b]` before times[0] (default values[:, 0]), values[:, -1] after the last.
    times: (n,) s, strictly increasing. values: (B, n). before: (B,) or None."""

    def __init__(self, times: npt.ArrayLike, values: npt.ArrayLike, before: npt.ArrayLike | None = None) -> None:
        self.times = np.asarray(times, dtype=float)
        self.values = np.atleast_2d(np.asarray(values, dtype=float))
        if self.values.shape[1] != self.times.size:
            raise ValueError(f"held signal: {self.times.size} instants but values of shape {self.values.shape}")
        nb = self.values.shape[0]
        first = self.values[:, 0] if before is None else np.asarray(before, dtype=float)
        self.before = np.broadcast_to(first, (nb,)).copy()
        widths = np.diff(self.times)
        self._cum = np.concatenate([np.zeros((nb, 1)), np.cumsum(self.values[:, :-1] * widths, axis=1)], axis=1)
        self._rows = np.arange(nb)[:, None]

    def _index(self, x: np.ndarray) -> np.ndarray:
        """Index of the hold each x lies in; -1 before the first instant."""
        return np.searchsorted(self.times, x, side="right") - 1

    def _value(self, idx: np.ndarray) -> np.ndarray:
        return np.where(idx < 0, self.before[:, None], self.values[self._rows, np.maximum(idx, 0)])

    def _integral(self, x: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """∫ from times[0] to x of the signal (negative before times[0])."""
        i = np.maximum(idx, 0)
        inside = self._cum[self._rows, i] + self.values[self._rows, i] * (x - self.times[i])
        return np.where(idx < 0, self.before[:, None] * (x - self.times[0]), inside)

    def average(self, starts: npt.ArrayLike, width: float, delay: npt.ArrayLike = 0.0) -> np.ndarray:
        """(B, J) mean of each row's signal s(t − delay[b]) over [starts[j], starts[j] + width); starts:
        (J,) s. width: s (> 0). delay: scalar or (B,) s (>= 0). Exactly the held value where an interval
        lies within one hold (to a tolerance of 1e-9·width)."""
        starts = np.asarray(starts, dtype=float)
        d = np.broadcast_to(np.asarray(delay, dtype=float), self.before.shape)[:, None]
        a = starts[None, :] - d
        b = a + width
        tol = _TOL * width
        ia, ib = self._index(a + tol), self._index(b - tol)
        out = self._value(ia)
        mixed = ia != ib
        if mixed.any():
            mean = (self._integral(b, ib) - self._integral(a, ia)) / width
            out[mixed] = mean[mixed]
        return out

    def at(self, x: npt.ArrayLike) -> np.ndarray:
        """(B, J) the held value at instants x (J,)."""
        x = np.asarray(x, dtype=float)
        return self._value(self._index(x + 1e-12 * max(1.0, float(np.abs(self.times).max(initial=1.0)))))


class DelayLine:
    """`HeldSignal.average` of the commands, held a period each and delayed by d, over each physics
    substep, in closed form on the twin's tick grid (`delay_block_kernel`).

    delay: (B,) s (>= 0). period: s; substeps: physics steps a period. before: (B,) the drive before
    tick 0. write(ctrl) sets tick k's drive (B,) (a later write in the tick replaces it); tick():
    to tick k + 1, the command held. Each returns the tick's block (B, substeps): substep j's drive,
    ctrl(k − m), ctrl(k − m − 1) (d = m·period + f) or their mean across the hold boundary (the
    kernels of `loops`, which `Twin`, `BatchTwin` and the fused chunk call). hist (B, depth): the ring."""

    def __init__(self, delay: npt.ArrayLike, period: float, substeps: int, before: npt.ArrayLike) -> None:
        d = np.atleast_1d(np.asarray(delay, dtype=float))
        h = period / substeps
        self.m = np.floor(d / period + _TOL).astype(np.int64)                     # (B,) whole periods
        a = np.arange(substeps)[None, :] * h - (d - self.m * period)[:, None]   # (B, J) step start − f
        tol = _TOL * h
        self.w = np.where(a + tol >= 0, 0.0, np.where(a + h - tol <= 0, 1.0, -a / h))  # weight of ctrl(k−m−1)
        self._depth = int(self.m.max(initial=0)) + 2
        self.before = np.broadcast_to(np.asarray(before, dtype=float), d.shape).copy()
        from srarm_twin.plant import loops

        self._loops = loops
        self.reset()

    def reset(self) -> None:
        """Tick 0, no command yet: the drive is `before` until the first command arrives."""
        self.hist = np.tile(self.before[:, None], (1, self._depth))
        self.k = 0

    def write(self, ctrl: npt.ArrayLike) -> np.ndarray:
        """Tick k's drive is ctrl (B,); returns its block (`loops.delay_write`, chain by chain)."""
        out = np.empty(self.w.shape)
        for b, d in enumerate(np.broadcast_to(np.asarray(ctrl, dtype=float), self.m.shape)):
            self._loops.delay_write(d, self.hist[b], self.k, self.m[b], self.w[b], self.before[b], out[b])
        return out

    def tick(self) -> np.ndarray:
        """The next tick, the command held (`loops.delay_holds`); returns its block."""
        out = np.empty(self.w.shape)
        self._loops.delay_holds(self.hist, self.k, self.m, self.w, self.before, out)
        self.k += 1
        return out
