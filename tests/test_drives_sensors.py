"""Drives and sensors of the one plant (issue 18): a PWM H-bridge, separate DAC/ADC ranges, the
converter transfer, a motor-shaft encoder — each against an independent reference (closed-form
DC motor, textbook quantiser definitions, the encoder's count formula)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from srarm_twin.plant.chain import SignalChain, quantize_kernel
from srarm_twin.core.params import ParameterError, TwinParams, load_params
from srarm_twin.plant.twin import BatchTwin, Twin
from srarm_twin.plant.daq import TwinDAQ

K, R, R_ON, B_M, GEAR = 0.05, 2.0, 0.5, 1e-4, 10.0


def _pwm_rig(**amplifier) -> TwinParams:
    amp = {"amplifier.mode": "pwm", "amplifier.supply": 12.0, "amplifier.pwm_counts": 255,
           "amplifier.bridge_resistance": R_ON, "amplifier.duty_dead_zone": 0.02}
    amp.update({f"amplifier.{k}": v for k, v in amplifier.items()})
    return TwinParams().with_values({
        "motor.resistance": R, "motor.kt": K, "motor.ke": K, "motor.viscous": B_M, "motor.rotor_inertia": 1e-5,
        "gear.ratio": GEAR, "sim.gravity": 0.0, **amp})


# --------------------------------------------------------------------------- the PWM bridge
@pytest.mark.parametrize("command", [5.3, -7.9])
def test_pwm_bridge_steady_speed_is_the_dc_motors_closed_form(command):
    """Averaged over the PWM period the winding sees d·supply less R_on·i: at steady state
    K·i = B·ω and d·V_s = (R + R_on)·i + K·ω, so ω = K·d·V_s / (K² + (R + R_on)·B)."""
    params = _pwm_rig()
    duty = round(abs(command) / 10.0 * 255) / 255 - 0.02          # counts, then the dead time
    volts = math.copysign(duty * 12.0, command)
    expected = K * volts / (K**2 + (R + R_ON) * B_M) / GEAR          # link side, rad/s
    without_drop = K * volts / (K**2 + R * B_M) / GEAR
    twin = Twin(params, control_period=0.005)
    twin.apply_command(command)
    twin.advance(200)                                                # 1 s, ~15 time constants
    assert twin.velocity == pytest.approx(expected, rel=1e-5)
    assert abs(without_drop - expected) > 100 * 1e-5 * abs(expected)  # the drop is what the test sees
    # the current the twin reports is the averaged winding current of the same law
    assert twin.truth()["current"] == pytest.approx(B_M * twin.velocity * GEAR / K, rel=1e-3)


def test_pwm_duty_is_clipped_counted_and_eaten_by_the_dead_time():
    chain = SignalChain(_pwm_rig(duty_dead_zone=0.0, pwm_counts=4))
    # 4 counts of 1/4 duty: 0.3 -> 1 count, 0.4 -> 2, 0.64 -> 3, a command past full scale -> full duty
    assert [chain.command_to_ctrl(u) for u in (3.0, 4.0, -6.4, 15.0)] == [3.0, 6.0, -9.0, 12.0]
    dz = SignalChain(_pwm_rig(duty_dead_zone=0.1, pwm_counts=0))
    assert dz.command_to_ctrl(0.9) == 0.0 and dz.command_to_ctrl(-3.0) == pytest.approx(-0.2 * 12.0)
    assert dz.command_slope(3.0) == pytest.approx(12.0 / 10.0)


def test_pwm_batch_equals_twin_bit_for_bit():
    variants = [_pwm_rig(), _pwm_rig(pwm_counts=0, duty_dead_zone=0.0), load_params("thesis-square")]
    variants[2] = variants[2].with_values({"sim.gravity": 0.0})
    u = np.array([3.3, -8.1, 12.0, -0.1, 0.04])
    stacked = SignalChain.stack([SignalChain(p) for p in variants[:2]])
    for v in u:
        assert stacked.command_to_ctrl(np.full(2, v)).tolist() == [SignalChain(p).command_to_ctrl(float(v))
                                                                  for p in variants[:2]]
    batch = BatchTwin(variants[:2], control_period=0.005)
    twins = [Twin(p, control_period=0.005) for p in variants[:2]]
    for v in u:
        batch.apply_command(v)
        batch.advance()
        for t in twins:
            t.apply_command(float(v))
            t.advance()
    assert batch.angle.tolist() == [t.angle for t in twins]


# --------------------------------------------------------------------------- converters
def test_mid_tread_and_mid_riser_are_the_textbook_quantisers():
    """Mid-tread Q(x) = Δ·floor(x/Δ + ½) (a level at 0); mid-riser Q(x) = Δ·(floor(x/Δ) + ½) (none)."""
    rng = np.random.default_rng(3)
    x = rng.uniform(-9.99, 9.99, 4000)
    bits, fs = 4, 10.0
    lsb = 2 * fs / 2**bits
    quantize = np.vectorize(quantize_kernel, otypes=[float])  # the kernel on every element
    tread = quantize(x, lsb, fs, 0.0)
    riser = quantize(x, lsb, fs, 1.0)
    assert np.array_equal(tread, np.minimum(lsb * np.floor(x / lsb + 0.5), fs - lsb))
    assert np.array_equal(riser, lsb * (np.floor(x / lsb) + 0.5))
    assert 0.0 in set(tread) and 0.0 not in set(riser)
    assert len(set(riser)) == 2**bits and min(riser) == -fs + lsb / 2 and max(riser) == fs - lsb / 2
    assert [quantize_kernel(float(v), lsb, fs, 1.0) for v in x[:50]] == riser[:50].tolist()


def test_adc_transfer_reaches_the_measurement():
    params = TwinParams().with_values({"daq.adc_bits": 3, "daq.transfer": "mid-riser", "sim.gravity": 0.0})
    twin = Twin(params)
    lsb = 2 * 10.0 / 8
    readings = set()
    for q in np.linspace(-3.1, 3.1, 97):
        twin.reset(angle=float(q))
        readings.add(twin.measure())
    assert readings == {lsb * (k + 0.5) for k in range(-4, 4)}


def test_dac_and_adc_ranges_are_separate_and_default_to_range():
    old = TwinParams.from_toml("[daq]\nadc_bits = 12\ndac_bits = 12\nrange = 5.0\n")
    assert (old.daq.adc_full_scale, old.daq.dac_full_scale, old.daq.adc_lsb) == (5.0, 5.0, 10.0 / 4096)
    split = TwinParams().with_values({"daq.dac_range": 2.5, "daq.adc_range": 10.0, "daq.dac_bits": 8})
    chain = SignalChain(split)
    assert chain.command_to_ctrl(4.0) == pytest.approx(2.5 - 5.0 / 256)       # DAC clips at its own span
    assert chain.angle_to_volts(3.0) == pytest.approx(3.0 * 10 / math.pi)     # the ADC does not
    daq = TwinDAQ(Twin(split))
    assert (daq.output_range.high, daq.input_range.high) == (2.5, 10.0)


# --------------------------------------------------------------------------- the encoder
def _encoder(cpr=1024, wrap=None, **extra) -> TwinParams:
    return TwinParams().with_values({"sensor.kind": "encoder", "sensor.cpr": cpr, "sensor.wrap": wrap,
                                     "gear.ratio": 7.0, "sensor.offset": 0.25, "sim.gravity": 0.0, **extra})


def test_encoder_reads_whole_motor_counts_at_the_load_and_never_clips():
    params = _encoder()
    twin = Twin(params)
    vpr = params.sensor.volts_per_rad
    for q in (0.0, 1e-4, -1e-4, 0.3, -2.71, 9.0, -25.0):               # 25 rad: far past the ±10 V rails
        twin.reset(angle=q)
        counts = math.floor(q * 1024 * 7.0 / (2 * math.pi))
        assert twin.measure() == pytest.approx(vpr * counts * 2 * math.pi / (1024 * 7.0) + 0.25, abs=1e-12)
    pot = Twin(params.with_values({"sensor.kind": "potentiometer", "sensor.cpr": None}))
    pot.reset(angle=-25.0)
    assert pot.measure() == -10.0                                         # a potentiometer's rail


def test_encoder_wraps_as_a_signed_counter():
    params = _encoder(cpr=100, wrap=256)
    twin = Twin(params)
    vpr = params.sensor.volts_per_rad
    for q in (0.5, 2.1, -2.1, 5.0, -11.0):
        twin.reset(angle=q)
        c = math.floor(q * 100 * 7.0 / (2 * math.pi))
        c = (c + 128) % 256 - 128
        assert twin.measure() == pytest.approx(vpr * c * 2 * math.pi / 700.0 + 0.25, abs=1e-12)


def test_encoder_on_the_motor_does_not_see_the_backlash_and_batch_matches():
    enc = _encoder(**{"gear.backlash": 0.02})
    pot = enc.with_values({"sensor.kind": "potentiometer", "sensor.cpr": None})
    twins = [Twin(p) for p in (enc, pot)]
    for t in twins:
        t.reset(angle=0.4)
        t.data.qpos[t.model.joint("backlash").qposadr[0]] = 0.009  # the link sits 9 mrad into the play
    y_enc, y_pot = (t.measure() for t in twins)
    vpr = enc.sensor.volts_per_rad
    assert y_enc == pytest.approx(vpr * math.floor(0.4 * 7168 / (2 * math.pi)) * 2 * math.pi / 7168 + 0.25, abs=1e-12)
    assert y_pot == pytest.approx(vpr * 0.409 + 0.25, abs=1e-12)
    batch = BatchTwin([enc, pot], control_period=0.001)
    batch.reset(angle=0.4)
    batch._qpos[:, batch.models[0].joint("backlash").qposadr[0]] = 0.009
    assert batch.measure().tolist() == [y_enc, y_pot]


# --------------------------------------------------------------------------- files and errors
def test_a_rig_round_trips_through_toml():
    rig = _pwm_rig().with_values({"sensor.kind": "encoder", "sensor.cpr": 4096, "sensor.wrap": 65536,
                                  "daq.dac_range": 5.0, "daq.adc_range": 2.0, "daq.transfer": "mid-riser"})
    assert TwinParams.from_toml(rig.to_toml()) == rig


@pytest.mark.parametrize("change,match", [
    ({"amplifier.mode": "pwm"}, r"amplifier.supply must be the bridge supply"),
    ({"amplifier.mode": "pwm", "amplifier.supply": 12.0, "amplifier.rail": 12.0}, r"amplifier.rail must be left out"),
    ({"amplifier.supply": 12.0}, r"amplifier.supply must be left at None unless mode = \"pwm\""),
    ({"amplifier.mode": "pwm", "amplifier.supply": 12.0, "amplifier.pwm_counts": 2.5}, r"amplifier.pwm_counts must be an integer"),
    ({"amplifier.mode": "pwm", "amplifier.supply": 12.0, "amplifier.duty_dead_zone": 1.0}, r"duty_dead_zone must be a duty fraction in \[0, 1\)"),
    ({"amplifier.mode": "pwm", "amplifier.supply": 12.0, "amplifier.bridge_resistance": -0.1}, r"bridge_resistance must be a finite number >= 0"),
    ({"sensor.kind": "encoder"}, r"sensor.cpr must be the encoder's counts per motor revolution"),
    ({"sensor.kind": "encoder", "sensor.cpr": 1024, "sensor.wrap": 1}, r"sensor.wrap must be None or an integer"),
    ({"sensor.cpr": 1024}, r"sensor.cpr must be left out unless kind = \"encoder\""),
    ({"sensor.kind": "optical"}, r"sensor.kind must be \"potentiometer\" or \"encoder\""),
    ({"daq.transfer": "mid-step"}, r"daq.transfer must be \"mid-tread\" or \"mid-riser\""),
    ({"daq.dac_range": 0.0}, r"daq.dac_range must be a finite number > 0 V"),
])
def test_bad_drive_and_sensor_values_say_what_was_expected(change, match):
    with pytest.raises(ParameterError, match=match):
        TwinParams().with_values(change)


# --------------------------------------------------------------------------- a coasting bridge
def _coasting(duty_command: float = 5.0) -> tuple[TwinParams, float]:
    params = _pwm_rig(off_phase="coast", pwm_counts=0, duty_dead_zone=0.0)
    return params, abs(duty_command) / 10.0


def test_coasting_bridge_steady_speed_is_the_closed_form():
    """Coast, no inductance: current flows only in the pulse, i = |d|·(V_s − K·ω)/(R + R_on); with
    K·i = B·ω at steady state, ω = K·|d|·V_s / (K²·|d| + (R + R_on)·B) — far from brake's."""
    params, d = _coasting()
    twin = Twin(params, control_period=0.005)
    twin.apply_command(5.0)
    twin.advance(400)
    expected = K * d * 12.0 / (K**2 * d + (R + R_ON) * B_M) / GEAR
    brake = K * d * 12.0 / (K**2 + (R + R_ON) * B_M) / GEAR
    assert twin.velocity == pytest.approx(expected, rel=1e-6)
    assert expected > 1.5 * brake


def test_coasting_bridge_transient_matches_an_ode_solver():
    from scipy.integrate import solve_ivp

    params, d = _coasting(-6.0)
    j_link = params.link.inertia_hinge + GEAR**2 * params.motor.rotor_inertia
    rt = R + R_ON

    def rhs(_t, x):  # link side: J q̈ = r·K·|d|·(−V_s − K·r·q̇)/R_t − r²·B_m·q̇
        return [GEAR * K * d * (-12.0 - K * GEAR * x[0]) / rt / j_link - GEAR**2 * B_M * x[0] / j_link]

    times = np.arange(1, 61) * 0.005
    ref = solve_ivp(rhs, (0, times[-1]), [0.0], t_eval=times, rtol=1e-10, atol=1e-12).y[0]
    twin = Twin(params.with_values({"sim.timestep": 0.0005}), control_period=0.005)
    twin.apply_command(-6.0)
    got = []
    for _ in times:
        twin.advance()
        got.append(twin.velocity)
    assert np.max(np.abs(np.array(got) - ref)) < 2e-3 * np.max(np.abs(ref))


def test_coasting_batch_and_rollout_equal_the_twin():
    coast, _ = _coasting()
    variants = [coast, _pwm_rig()]                                   # a coasting and a braking bridge
    u = [5.0, -3.0, 8.5, 0.0, -9.0]
    twins = [Twin(p, control_period=0.005) for p in variants]
    batch = BatchTwin(variants, control_period=0.005)
    for v in u:
        batch.apply_command(v)
        batch.advance()
        for t in twins:
            t.apply_command(v)
            t.advance()
    assert batch.angle.tolist() == [t.angle for t in twins]
    assert batch.truth()["current"].tolist() == pytest.approx([t.truth()["current"] for t in twins], rel=1e-12)
    again = BatchTwin(variants, control_period=0.005)
    drive = np.repeat(np.stack([again._chain.command_to_ctrl(np.full(2, v)) for v in u], axis=1), 5, axis=1)
    assert again.rollout(drive)[:, -1].tolist() == [t.angle for t in twins]


def test_coast_needs_a_pwm_bridge_and_no_inductance():
    with pytest.raises(ParameterError, match=r"amplifier.off_phase must be left at 'brake' unless mode = \"pwm\""):
        TwinParams().with_values({"amplifier.off_phase": "coast"})
    with pytest.raises(ParameterError, match=r"coast.*needs motor.inductance = 0, got 0.001 H"):
        _pwm_rig(off_phase="coast").with_values({"motor.inductance": 1e-3})
