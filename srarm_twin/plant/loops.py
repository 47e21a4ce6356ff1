"""The plant's scalar kernels compiled (numba), and the loops that run them over B variants.

`drive`, `reading` and `coast` compose `plant.chain`'s kernels for one coefficient row c (K,)
(`SignalChain.coefficients`, columns `chain.COLUMNS`); the loops call them with row b for variant b.
Cached beside this module (numba cache=True); without numba they run as plain Python (the same numbers).
"""

from __future__ import annotations

from srarm_twin.plant.chain import (COLUMNS, coast_kernel, delay_block_kernel, drive_kernel, encoder_kernel,
                                    potentiometer_kernel, quantize_kernel)
from srarm_twin.plant.twin import motor_current_kernel

try:
    import numba

    _jit = numba.njit(cache=True, nogil=True)
except ImportError:  # pragma: no cover - test_fused's no-numba subprocess: the kernels interpreted
    def _jit(f):
        return f

_quantize, _drive, _pot, _encoder, _coast, motor_current, delay_block = map(_jit, (
    quantize_kernel, drive_kernel, potentiometer_kernel, encoder_kernel, coast_kernel, motor_current_kernel,
    delay_block_kernel))
_ENCODER, _COAST = COLUMNS.index("encoder"), COLUMNS.index("coast")


@_jit
def drive(volts, c):
    """The dcmotor control for a DAQ command, volts, through the chain of coefficients c (K,)."""
    return _drive(_quantize(volts, c[0], c[1], c[2]), c[3], c[4], c[5], c[6], c[7], c[8], c[9], c[10])


@_jit
def reading(angle, noise, c):
    """The sensor's volts for a link angle, rad (an encoder's: the gear output), noise a N(0, 1) draw, c (K,)."""
    if c[_ENCODER]:
        return c[13] * _encoder(angle, c[17], c[18]) + c[14] + c[15] * noise
    return _quantize(_pot(angle, noise, c[13], c[14], c[15], c[16]), c[11], c[12], c[2])


@_jit
def coast(ctrl, joint_velocity, c):
    """The dcmotor's voltage for a drive ctrl at the hinge's velocity, rad/s: `coast_kernel` where
    the chain c (K,) has a coasting bridge, else ctrl."""
    return _coast(ctrl, joint_velocity, c[10], c[21]) if c[_COAST] else ctrl


@_jit
def drives(volts, c, out):
    """out[i, b] = drive(volts[i, b], c[b]); volts, out (n, B), c (B, K)."""
    for i in range(volts.shape[0]):
        for b in range(volts.shape[1]):
            out[i, b] = drive(volts[i, b], c[b])


@_jit
def readings(angle, noise, c, out):
    """out[i, b] = reading(angle[i, b], noise[i, b], c[b]); angle, noise, out (n, B), c (B, K)."""
    for i in range(angle.shape[0]):
        for b in range(angle.shape[1]):
            out[i, b] = reading(angle[i, b], noise[i, b], c[b])


@_jit
def measure(qpos, hinge, play, noise, c, out):
    """out (B,): each variant's reading of its link angle, qpos (B, nq) at hinge plus at play (the
    backlash, where play >= 0; not for an encoder, which reads the gear output); noise (B,) draws."""
    for b in range(out.shape[0]):
        angle = qpos[b, hinge] if play < 0 or c[b, _ENCODER] else qpos[b, hinge] + qpos[b, play]
        out[b] = reading(angle, noise[b], c[b])


@_jit
def delay_write(d, hist, k, m, w, before, block):
    """`DelayLine.write` for one chain: tick k's drive d into its ring hist (depth,), the drive over
    each substep into block (J,) (`delay_block_kernel`: m whole periods, w (J,), before)."""
    hist[k % hist.shape[0]] = d
    delay_block(hist, k, m, w, before, block)


@_jit
def delay_hold(hist, k, m, w, before, block):
    """`DelayLine.tick` for one chain: tick k + 1 holds tick k's drive in the ring hist (depth,),
    and block (J,) is tick k + 1's drive over each substep (`delay_block_kernel`)."""
    hist[(k + 1) % hist.shape[0]] = hist[k % hist.shape[0]]
    delay_block(hist, k + 1, m, w, before, block)


@_jit
def delay_holds(hist, k, m, w, before, out):
    """`delay_hold` for each variant: hist (B, depth), m (B,), w (B, J), before (B,), out (B, J)."""
    for b in range(out.shape[0]):
        delay_hold(hist[b], k, m[b], w[b], before[b], out[b])


@_jit
def apply(u, c, hist, k, m, w, before, block, ctrl, qvel, dof):
    """Tick k's commands u (B,) volts: each chain's drive into the delay line's ring hist
    (B, depth), block (B, J) the drive over each substep (`delay_block_kernel`: m (B,) whole
    periods, w (B, J), before (B,)); ctrl[b, 0] what acts now (coasting: at qvel[b, dof])."""
    for b in range(u.shape[0]):
        delay_write(drive(u[b], c[b]), hist[b], k, m[b], w[b], before[b], block[b])
        ctrl[b, 0] = coast(block[b, 0], qvel[b, dof], c[b])


@_jit
def coasts(drive_in, c, ctrl, qvel, dof):
    """ctrl[b, 0] = coast(drive_in[b], qvel[b, dof], c[b]) for drives (B,) before one physics step."""
    for b in range(drive_in.shape[0]):
        ctrl[b, 0] = coast(drive_in[b], qvel[b, dof], c[b])


@_jit
def currents(ctrl, qvel, dof, law, act, act_at, out):
    """out (B,): motor currents, A: the activation act[b, act_at[b]] where inductance is modelled
    (act_at >= 0), else `motor_current_kernel` of ctrl[b, 0], qvel[b, dof] and law[b] (8,)."""
    for b in range(out.shape[0]):
        if act_at[b] >= 0:
            out[b] = act[b, act_at[b]]
        else:
            g = law[b]
            out[b] = motor_current(ctrl[b, 0], qvel[b, dof], g[0], g[1], g[2], g[3], g[4], g[5], g[6], g[7])
