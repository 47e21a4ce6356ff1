"""The electrical and sensor chain between DAQ volts and the MuJoCo model's SI quantities.

  chain = SignalChain(params)
  ctrl = chain.command_to_ctrl(u_volts)        # DAC -> amplifier -> dcmotor control
  y = chain.angle_to_volts(q_rad, noise)       # potentiometer -> conditioning -> ADC

Command path: the DAC quantises u to its resolution and range; the amplifier makes it a
terminal voltage (voltage mode, gain V/V) or a motor current (current mode, gain A/V,
handed to the dcmotor as the torque K·i), with an optional dead zone and a separate gain
for negative drive (amplifier.deadband, amplifier.gain_negative; neutral by default). Rails
and current limits are the model's `ctrlrange`, so MuJoCo clamps them, in single and
batched runs alike.
Sensor path: volts_per_rad·q + offset + noise, clipped at ±range, then the ADC.

Scalars (python floats) take a plain-float fast path; (B,) arrays are handled by numpy.
"""

from __future__ import annotations

import math

import numpy as np

from .params import TwinParams


def quantize(volts: float | np.ndarray, lsb: float | np.ndarray,
             full_scale: float | np.ndarray) -> float | np.ndarray:
    """A bipolar converter's reading: the nearest code (0 V is a code), within
    [-full_scale, full_scale - lsb]; lsb = 0 means ideal (only the range clips).
    lsb and full_scale may be (B,) arrays, one converter per variant."""
    if isinstance(volts, float):
        if lsb == 0.0:
            return min(max(volts, -full_scale), full_scale)
        v = round(volts / lsb) * lsb
        return min(max(v, -full_scale), full_scale - lsb)
    lsb = np.asarray(lsb)
    if not lsb.any():
        return np.clip(volts, -full_scale, full_scale)
    step = np.where(lsb > 0, lsb, 1.0)
    v = np.where(lsb > 0, np.round(np.asarray(volts) / step) * step, volts)
    return np.clip(v, -full_scale, full_scale - lsb)


class SignalChain:
    """DAQ volts <-> MuJoCo control and joint angle, for one parameter set."""

    def __init__(self, params: TwinParams) -> None:
        daq, amp, sensor, motor = params.daq, params.amplifier, params.sensor, params.motor
        self.full_scale = daq.range
        self.dac_lsb = daq.lsb(daq.dac_bits)
        self.adc_lsb = daq.lsb(daq.adc_bits)
        # amplifier: ctrl = ctrl_gain * (u + offset); current mode hands K·i to the dcmotor
        self.ctrl_gain = amp.gain * (motor.k if amp.mode == "current" else 1.0)
        self.amp_offset = amp.offset
        # direction asymmetry and dead zone of the drive (neutral by default)
        negative = amp.gain if amp.gain_negative is None else amp.gain_negative
        self.ctrl_gain_negative = negative * (motor.k if amp.mode == "current" else 1.0)
        self.deadband = amp.deadband
        self.volts_per_rad = sensor.volts_per_rad
        self.sensor_offset = sensor.offset
        self.sensor_range = sensor.range
        self.noise_std = sensor.noise

    def command_to_ctrl(self, volts: float | np.ndarray) -> float | np.ndarray:
        """The dcmotor control for a DAQ output command in volts (V, or N·m in current mode)."""
        u = quantize(volts, self.dac_lsb, self.full_scale)
        v = u + self.amp_offset
        if isinstance(v, float):
            if self.deadband:
                v = math.copysign(max(abs(v) - self.deadband, 0.0), v)
            return (self.ctrl_gain if v >= 0.0 else self.ctrl_gain_negative) * v
        v = np.asarray(v, dtype=float)
        if np.any(self.deadband):
            v = np.sign(v) * np.maximum(np.abs(v) - self.deadband, 0.0)
        return np.where(v >= 0.0, self.ctrl_gain, self.ctrl_gain_negative) * v

    def angle_to_volts(self, angle: float | np.ndarray, noise: float | np.ndarray = 0.0) -> float | np.ndarray:
        """The ADC reading, volts, for a link angle in rad; noise: standard normal draws."""
        r = self.sensor_range
        if isinstance(angle, float):
            v = self.volts_per_rad * angle + self.sensor_offset + self.noise_std * noise
            v = min(max(v, -r), r)
        else:
            v = np.clip(self.volts_per_rad * angle + self.sensor_offset + self.noise_std * noise, -r, r)
        return quantize(v, self.adc_lsb, self.full_scale)
