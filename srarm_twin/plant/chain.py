"""The electrical and sensor chain between DAQ volts and the MuJoCo model's SI quantities.

  chain = SignalChain(params)
  ctrl = chain.command_to_ctrl(u_volts)        # DAC -> amplifier -> dcmotor control
  y = chain.angle_to_volts(q_rad, noise)       # potentiometer -> conditioning -> ADC

Each stage is as `core.params` defines it (DAQParams, AmplifierParams, SensorParams). Command
path: the DAC's code, then the amplifier's offset, dead zone and gain on that side of zero make
the dcmotor's control: terminal volts (voltage mode), the torque K·i (current mode) or a PWM
bridge's mean volts (pwm mode; the bridge's R_on is in the model's winding resistance, a
coasting bridge's off phase is added each physics step by `coast_drive`). Rails and current
limits are the model's `ctrlrange`, so MuJoCo clamps them, in single and batched runs alike.
Sensor path: a potentiometer through the ADC, or a motor-shaft encoder's whole counts.
Input delay (amplifier.delay, any value >= 0 s): the drive reaching the motor is the held
command delayed by d, averaged over each physics step (`HeldSignal.average`; `DelayLine` is
the same on a uniform tick grid, for the twin's per-tick stepping).

Scalars (python floats) take a plain-float fast path; (B,) arrays are handled by numpy
(`SignalChain.stack`: one chain whose coefficients are (B,) arrays).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from srarm_twin.core.params import TwinParams

_TOL = 1e-9  # relative to a physics step: instants this close to a hold's boundary sit on it


def converter(lsb: float | np.ndarray, full_scale: float | np.ndarray, riser: float | np.ndarray = 0.0) -> tuple:
    """`quantize`'s constants for converters (scalars or (B,) arrays): (lowest, highest reading,
    V; whether any is mid-riser; the arithmetic: "ideal" (every lsb 0), "coded" (every lsb > 0)
    or "mixed")."""
    half = 0.5 * riser * lsb
    kind = "ideal" if not np.any(lsb) else "coded" if np.all(np.asarray(lsb) > 0) else "mixed"
    return -full_scale + half, full_scale - lsb + half, bool(np.any(riser)), kind


def quantize(volts: float | np.ndarray, lsb: float | np.ndarray, full_scale: float | np.ndarray,
             riser: float | np.ndarray = 0.0, conv: tuple | None = None) -> float | np.ndarray:
    """A bipolar converter's reading over ±full_scale; lsb = 0 means ideal (only the range clips).

    riser 0 (mid-tread): the nearest code, 0 V is a code, within [-full_scale, full_scale - lsb].
    riser 1 (mid-riser): (floor(v / lsb) + ½)·lsb, no code at 0 V, within
    [-full_scale + lsb/2, full_scale - lsb/2]. lsb, full_scale and riser may be (B,) arrays,
    one converter per variant; conv: their `converter`, when known (an array reading's per-call
    constants). One python float: `quantize_kernel`."""
    low, high, any_riser, kind = conv or converter(lsb, full_scale, riser)
    if kind != "ideal":
        step = lsb if kind == "coded" else np.where(lsb > 0, lsb, 1.0)
        x = np.asarray(volts) / step
        codes = x.round() if not any_riser else np.where(riser, np.floor(x) + 0.5, x.round())
        volts = codes * step if kind == "coded" else np.where(lsb > 0, codes * step, volts)
    return np.minimum(np.maximum(volts, low), high)


# -- the scalar chain: plain Python that numba compiles as it is (`srarm_twin.plant.fused`), so the
# per-tick path and the compiled chunks share one definition; each a leaf (calls no other).

def quantize_kernel(volts: float, lsb: float, full_scale: float, riser: float) -> float:
    """`quantize` of one python float (lsb 0: ideal). A NaN reading stays NaN (the loop's
    finite check trips on it) and ±inf goes to the rail, as no code is computed for them."""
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
    """The dcmotor control for one DAC output volts (already quantised): offset, dead zone,
    the gain on that side of zero and, with pwm, the bridge's duty stage (see the module docstring)."""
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
    counts (wrapped to [−wrap/2, wrap/2) where wrap > 0), as rad; `SignalChain.angle_to_volts`'s for arrays."""
    c = math.floor(angle * counts_per_rad)
    if wrap:
        half = wrap // 2
        return ((c + half) % wrap - half) / counts_per_rad
    return c / counts_per_rad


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
    """DAQ volts <-> MuJoCo control and joint angle, for one parameter set."""

    def __init__(self, params: TwinParams) -> None:
        daq, amp, sensor, motor = params.daq, params.amplifier, params.sensor, params.motor
        self.full_scale = daq.dac_full_scale
        self.adc_full_scale = daq.adc_full_scale
        self.dac_lsb = daq.dac_lsb
        self.adc_lsb = daq.adc_lsb
        self.riser = 1.0 if daq.transfer == "mid-riser" else 0.0
        # amplifier: ctrl = ctrl_gain * (u + offset); current mode hands K·i to the dcmotor;
        # pwm mode: ctrl_gain is duty per volt and the duty stage below makes it volts
        pwm = amp.mode == "pwm"
        unit = motor.k if amp.mode == "current" else 1.0 / daq.dac_full_scale if pwm else 1.0
        self.ctrl_gain = amp.gain * unit
        self.amp_offset = amp.offset
        # direction asymmetry and dead zone of the drive (neutral by default)
        negative = amp.gain if amp.gain_negative is None else amp.gain_negative
        self.ctrl_gain_negative = negative * unit
        self.deadband = amp.deadband
        # the PWM bridge's duty stage (pwm = 0: none)
        self.pwm = 1.0 if pwm else 0.0
        self.pwm_counts = float(amp.pwm_counts)
        self.duty_dead_zone = amp.duty_dead_zone
        self.supply = amp.supply if pwm else 0.0
        # a coasting bridge: the back-EMF acts only during the pulse (see `coast_drive`)
        self.coast = 1.0 if pwm and amp.off_phase == "coast" else 0.0
        self.emf_per_joint_velocity = motor.k * params.gear.ratio
        self.volts_per_rad = sensor.volts_per_rad
        self.sensor_offset = sensor.offset
        self.sensor_range = sensor.range
        self.noise_std = sensor.noise
        # an encoder on the motor shaft: counts per rad at the load, the register's wrap (0: none)
        self.encoder = 1.0 if sensor.kind == "encoder" else 0.0
        self.counts_per_rad = (sensor.cpr * params.gear.ratio / (2.0 * math.pi)) if sensor.cpr else 1.0
        self.wrap = float(sensor.wrap or 0)
        self._kinds()

    def _kinds(self) -> None:
        self._dac = converter(self.dac_lsb, self.full_scale, self.riser)
        self._adc = converter(self.adc_lsb, self.adc_full_scale, self.riser)
        self._symmetric = bool(np.all(self.ctrl_gain == self.ctrl_gain_negative))
        self._has_deadband = bool(np.any(self.deadband))
        self._any_pwm, self._any_encoder = bool(np.any(self.pwm)), bool(np.any(self.encoder))
        self._coasts = bool(np.any(self.coast))

    @property
    def coasts(self) -> bool:
        """Whether any variant's bridge coasts (its drive then needs `coast_drive` every physics step)."""
        return self._coasts

    @classmethod
    def stack(cls, chains: Sequence[SignalChain]) -> SignalChain:
        """One chain whose coefficients are (B,) arrays, one entry per variant."""
        stacked = object.__new__(cls)
        for name in vars(chains[0]):
            if not name.startswith("_"):
                setattr(stacked, name, np.array([getattr(c, name) for c in chains], dtype=float))
        stacked._kinds()
        return stacked

    def command_to_ctrl(self, volts: float | np.ndarray) -> float | np.ndarray:
        """The dcmotor control for a DAQ output command in volts (V, or N·m in current mode)."""
        if isinstance(volts, float):
            u = quantize_kernel(volts, self.dac_lsb, self.full_scale, self.riser)
            return drive_kernel(u, *self.drive_coefficients())
        u = quantize(volts, self.dac_lsb, self.full_scale, self.riser, self._dac)
        v = np.asarray(u + self.amp_offset, dtype=float)
        if self._has_deadband:
            v = np.sign(v) * np.maximum(np.abs(v) - self.deadband, 0.0)
        gain = self.ctrl_gain if self._symmetric else np.where(v >= 0.0, self.ctrl_gain, self.ctrl_gain_negative)
        ctrl = gain * v
        if self._any_pwm:  # `drive_kernel`'s duty stage
            d = np.minimum(np.abs(ctrl), 1.0)
            counts = np.where(self.pwm_counts > 0, self.pwm_counts, 1.0)
            d = np.where(self.pwm_counts > 0, np.round(d * counts) / counts, d)
            ctrl = np.where(self.pwm > 0, np.sign(ctrl) * np.maximum(d - self.duty_dead_zone, 0.0) * self.supply, ctrl)
        return ctrl

    def drive_coefficients(self) -> tuple[float, ...]:
        """`drive_kernel`'s arguments after volts, for one chain."""
        return (self.amp_offset, self.deadband, self.ctrl_gain, self.ctrl_gain_negative, self.pwm,
                self.pwm_counts, self.duty_dead_zone, self.supply)

    def coast_drive(self, drive: float | np.ndarray, joint_velocity: float | np.ndarray) -> float | np.ndarray:
        """The dcmotor's voltage for a coasting PWM bridge: drive (the brake-mode mean volts
        |d|·supply·sign, as `command_to_ctrl` gives it, after any delay) plus the back-EMF of
        the off phase, (1 − |drive|/supply)·K·r·q̇, so that the mean current is
        |d|·(±supply − K·ω_m)/R. joint_velocity: the motor's hinge, rad/s. Other variants: drive."""
        if isinstance(drive, float):
            return drive + (1.0 - abs(drive) / self.supply) * self.emf_per_joint_velocity * joint_velocity
        supply = np.where(self.coast > 0, self.supply, 1.0)
        off = self.coast * (1.0 - np.abs(drive) / supply)
        return drive + off * self.emf_per_joint_velocity * joint_velocity

    def command_slope(self, volts: float) -> float:
        """d ctrl / d volts at a command (ideal converters; the gain on that side of zero)."""
        gain = self.ctrl_gain if volts + self.amp_offset >= 0 else self.ctrl_gain_negative
        return gain * self.supply if self.pwm else gain

    def angle_to_volts(self, angle: float | np.ndarray, noise: float | np.ndarray = 0.0) -> float | np.ndarray:
        """The sensor's reading, volts, for a link angle in rad (an encoder: the gear output
        angle, without backlash play; `encoder_kernel`); noise: standard normal draws."""
        if isinstance(angle, float):
            if self.encoder:
                c = encoder_kernel(angle, self.counts_per_rad, self.wrap)
                return self.volts_per_rad * c + self.sensor_offset + self.noise_std * noise
            v = potentiometer_kernel(angle, noise, self.volts_per_rad, self.sensor_offset, self.noise_std,
                                     self.sensor_range)
            return quantize_kernel(v, self.adc_lsb, self.adc_full_scale, self.riser)
        a = np.asarray(angle, dtype=float)
        if self._any_encoder:
            c = np.floor(a * self.counts_per_rad)
            if np.any(self.wrap):
                w = np.where(self.wrap > 0, self.wrap, 1.0)
                half = np.floor(w / 2)
                c = np.where(self.wrap > 0, np.mod(c + half, w) - half, c)
            enc = self.volts_per_rad * (c / self.counts_per_rad) + self.sensor_offset + self.noise_std * noise
            if np.all(self.encoder):
                return enc
        r = self.sensor_range
        v = np.minimum(np.maximum(self.volts_per_rad * a + self.sensor_offset + self.noise_std * noise, -r), r)
        v = quantize(v, self.adc_lsb, self.adc_full_scale, self.riser, self._adc)
        return np.where(self.encoder > 0, enc, v) if self._any_encoder else v


class HeldSignal:
    """Piecewise-constant signals values[b, i] held on [times[i], times[i+1]), one row per
    variant; `before[b]` before times[0] (default: values[:, 0]), values[:, -1] after the last.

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
        """(B, J) mean of each row's signal s(t − delay[b]) over [starts[j], starts[j] + width).

        starts: (J,) s. width: s (> 0). delay: scalar or (B,) s (>= 0). Exactly the held
        value where an interval lies within one hold (to a tolerance of 1e-9·width)."""
        starts = np.asarray(starts, dtype=float)
        d = np.broadcast_to(np.asarray(delay, dtype=float), self.before.shape)[:, None]
        a = starts[None, :] - d
        b = a + width
        tol = _TOL * width
        ia = self._index(a + tol)
        ib = self._index(b - tol)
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
    """The input delay on the twin's tick grid: `HeldSignal.average` of the commands held one
    period each, delayed by d, over each physics substep, in closed form.

    delay: (B,) s (>= 0: AmplifierParams checks it). period: the control period, s; substeps: physics steps a period.
    before: (B,) the drive before the first tick (the DAQ's 0 V through the chain).
    write(ctrl) sets tick k's drive (B,) (a later write in the same tick replaces it: the
    output held when physics advances is the one that acts); block() is (B, substeps): the
    drive over substep j of tick k, ctrl(k − m) or ctrl(k − m − 1) (d = m·period + f) or their
    mean where a step straddles the delayed hold boundary; tick() moves to tick k + 1, the
    command held.
    """

    def __init__(self, delay: npt.ArrayLike, period: float, substeps: int, before: npt.ArrayLike) -> None:
        d = np.atleast_1d(np.asarray(delay, dtype=float))
        h = period / substeps
        self._m = np.floor(d / period + _TOL).astype(int)                       # (B,) whole periods
        a = np.arange(substeps)[None, :] * h - (d - self._m * period)[:, None]   # (B, J) step start − f
        tol = _TOL * h
        self._w = np.where(a + tol >= 0, 0.0, np.where(a + h - tol <= 0, 1.0, -a / h))  # weight of ctrl(k−m−1)
        self._depth = int(self._m.max(initial=0)) + 2
        self._rows = np.arange(d.size)
        self._before = np.broadcast_to(np.asarray(before, dtype=float), d.shape).copy()
        # once every variant is past its delay (k > max m): the flat history indices of ctrl(k − m)
        # by k mod depth, and whether every substep takes it whole (whole-step delays)
        phase = np.arange(self._depth)[:, None]
        self._cur_at = ((phase - self._m) % self._depth) * d.size + self._rows      # (depth, B)
        self._whole = not self._w.any()
        self.reset()

    def reset(self) -> None:
        """Tick 0, no command yet: the drive is `before` until the first command arrives."""
        self._hist = np.tile(self._before, (self._depth, 1))
        self._k = 0

    def write(self, ctrl: npt.ArrayLike) -> np.ndarray:
        """Tick k's drive is ctrl (B,); returns `block()`."""
        self._hist[self._k % self._depth] = ctrl
        return self.block()

    def tick(self) -> None:
        self._k += 1
        self._hist[self._k % self._depth] = self._hist[(self._k - 1) % self._depth]

    def write_one(self, ctrl: float, out: np.ndarray) -> None:
        """`write` for a line of one variant (a `Twin`'s): tick k's drive ctrl, its block into out (J,)."""
        self._hist[self._k % self._depth, 0] = ctrl
        self.block_one(out)

    def block_one(self, out: np.ndarray) -> None:
        """`block` for a line of one variant, into out (J,) (`delay_block_kernel`)."""
        delay_block_kernel(self._hist[:, 0], self._k, int(self._m[0]), self._w[0], float(self._before[0]), out)

    def block(self) -> np.ndarray:
        k, depth, m = self._k, self._depth, self._m
        if self._whole and k > depth - 2:  # past every delay, whole steps: ctrl(k − m) over the period
            return np.repeat(self._hist.ravel()[self._cur_at[k % depth]][:, None], self._w.shape[1], axis=1)
        cur = np.where(k - m >= 0, self._hist[(k - m) % depth, self._rows], self._before)
        prev = np.where(k - m - 1 >= 0, self._hist[(k - m - 1) % depth, self._rows], self._before)
        w = self._w
        mixed = w * prev[:, None] + (1.0 - w) * cur[:, None]
        return np.where(w == 0.0, cur[:, None], np.where(w == 1.0, prev[:, None], mixed))
