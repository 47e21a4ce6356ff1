"""Build the SR-ARM's MuJoCo model from a parameter set, through `mujoco.MjSpec`.

  model = compile_model(load_params("thesis-square"))            # the arm alone
  model = compile_model(params, scene=True)                        # on its bench, for rendering
  print(plant_coefficients(params))                                # J, B, M g l_c and torque per volt

The MJCF template (`models/srarm.xml`, included by `models/scene.xml`) is edited by element name
(a missing one, or a failed compile, is a ValueError). The input delay is the twin's
(`chain.DelayLine`), not the model's. Backlash: `_add_backlash`.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from importlib import resources

import mujoco
import numpy as np

from srarm_twin.core.params import TwinParams
from srarm_twin.core.userinput import did_you_mean


def build_spec(params: TwinParams, *, scene: bool = False) -> mujoco.MjSpec:
    """The MJCF template with params applied (checked to compile); compile it with `spec.compile()`."""
    return _built(params, scene)[0]


def compile_model(params: TwinParams, *, scene: bool = False) -> mujoco.MjModel:
    """The compiled model of params (the arm alone, or with scene=True on its bench)."""
    return _built(params, scene)[1]


def _built(params: TwinParams, scene: bool) -> tuple[mujoco.MjSpec, mujoco.MjModel]:
    """(spec, its model): the spec edited and compiled once (ValueError where it does not compile)."""
    spec = _template(scene).copy()
    spec.option.timestep = params.sim.timestep
    spec.option.integrator = getattr(mujoco.mjtIntegrator, "mjINT_" + params.sim.integrator.upper())
    spec.option.gravity = [0.0, 0.0, -params.sim.gravity]

    def named(kind: str, name: str):
        element = getattr(spec, kind)(name)
        if element is None:
            names = [e.name for e in getattr(spec, kind + "s")]
            raise ValueError(f"MJCF has no {kind} named {name!r}{did_you_mean(name, names)}")
        return element

    link, hinge = named("body", "link"), named("joint", "hinge")
    _apply_link(params, link, named("geom", "bar"), named("site", "tip"))
    hinge.damping = [params.joint.damping, 0.0, 0.0]
    hinge.frictionloss = params.joint.frictionloss
    if params.joint.range is not None:
        hinge.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        hinge.range = list(params.joint.range)
    if params.link.tip_mass > 0:
        link.add_geom(name="tip_mass", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[params.link.tip_radius, 0, 0],
                      pos=[0, 0, -params.link.length], contype=0, conaffinity=0, group=1, material="tip")
    if params.gear.backlash > 0:
        _add_backlash(spec, params, link, hinge)
    _apply_motor(params, named("actuator", "motor"))

    try:
        return spec, spec.compile()
    except ValueError as exc:
        raise ValueError(f"the MJCF did not compile with parameters {params.name!r}: {exc}") from None


@functools.cache
def _template(scene: bool) -> mujoco.MjSpec:
    """The MJCF template, parsed once per process (`_built` edits a copy)."""
    with resources.as_file(resources.files("srarm_twin.models") / ("scene.xml" if scene else "srarm.xml")) as path:
        return mujoco.MjSpec.from_file(str(path))


def _apply_link(params: TwinParams, link, bar, tip) -> None:
    lp = params.link
    total = lp.mass + lp.tip_mass
    com = (lp.mass * lp.com_distance + lp.tip_mass * lp.length) / total
    # inertia about the combined centre of mass, hinge axis (y); parallel-axis theorem
    iyy = lp.bar_inertia_com + lp.mass * (lp.com_distance - com) ** 2 + lp.tip_mass * (lp.length - com) ** 2
    izz = lp.mass * (lp.width**2 + lp.thickness**2) / 12.0
    ixx = iyy + lp.mass * (lp.width**2 - lp.thickness**2) / 12.0
    link.explicitinertial = True
    link.mass = total
    link.ipos = [0.0, 0.0, -com]
    link.inertia = [max(ixx, izz), iyy, izz]
    bar.size = [lp.thickness / 2, lp.width / 2, lp.length / 2]
    bar.pos = [0.0, 0.0, -lp.length / 2]
    tip.pos = [0.0, 0.0, -lp.length]


def _add_backlash(spec: mujoco.MjSpec, params: TwinParams, link, hinge) -> None:
    """A second hinge "backlash" on the link's axis: the link turns ±backlash/2 against the gear output
    ("hinge", carrying the gear output inertia as armature), unsprung. The link angle is the tendon
    ``link_angle`` = hinge + backlash; the hard stops and the angle sensors move onto it."""
    half = params.gear.backlash / 2
    link.add_joint(name="backlash", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0],
                   limited=mujoco.mjtLimited.mjLIMITED_TRUE, range=[-half, half])
    hinge.armature = params.gear.output_inertia
    tendon = spec.add_tendon(name="link_angle")
    tendon.wrap_joint("hinge", 1.0)
    tendon.wrap_joint("backlash", 1.0)
    if params.joint.range is not None:
        hinge.limited = mujoco.mjtLimited.mjLIMITED_FALSE
        tendon.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        tendon.range = list(params.joint.range)
    for name, kind in (("angle", mujoco.mjtSensor.mjSENS_TENDONPOS), ("velocity", mujoco.mjtSensor.mjSENS_TENDONVEL)):
        sensor = spec.sensor(name)
        sensor.type, sensor.objtype, sensor.objname = kind, mujoco.mjtObj.mjOBJ_TENDON, "link_angle"


def _apply_motor(params: TwinParams, act) -> None:
    mp, ap = params.motor, params.amplifier
    current_mode = ap.mode == "current"
    act.set_to_dcmotor(
        motorconst=[mp.kt, mp.ke],
        resistance=mp.resistance + ap.winding_resistance_extra,  # a PWM bridge's R_on in series
        inductance=[mp.inductance, 0.0],
        saturation=[mp.torque_limit or 0.0, mp.current_limit or 0.0, 0.0],
        lugre=list(mp.lugre) if mp.lugre is not None else [0.0] * 5,
        # current mode: the dcmotor's controller makes a torque command volts (v = R/K τ + K l̇) within the rail
        controller=[0.0, 0.0, 0.0, 0.0, 0.0, (ap.rail or 0.0) if current_mode else 0.0],
        ctrlspec=int(mujoco.mjtCtrlInput.mjINPUT_FF if current_mode else mujoco.mjtCtrlInput.mjINPUT_VOLTAGE))
    act.gear = [params.gear.ratio, 0, 0, 0, 0, 0]
    act.armature = mp.rotor_inertia
    act.damping = [mp.viscous, 0.0, 0.0]
    limit = (ap.supply if ap.mode == "pwm" else ap.rail if not current_mode
             else None if ap.current_limit is None else mp.k * ap.current_limit)
    act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE if limit is None else mujoco.mjtLimited.mjLIMITED_TRUE
    if limit is not None:
        act.ctrlrange = [-limit, limit]


@dataclass(frozen=True)
class PlantCoefficients:
    """q'' + λ1 q' + λ2 sin q = b u (+ friction), u in DAQ volts, q in rad, with λ1 = damping/inertia,
    λ2 = gravity/inertia, b = torque_per_volt/inertia.

    inertia: J = J_link + r² J_m, kg·m². damping: B = B_l + r² B_m (+ r² Kt Ke / R in voltage
    mode), N·m·s/rad. gravity: M g l_c, N·m. torque_per_volt: link torque per DAQ volt, N·m/V."""

    inertia: float
    damping: float
    gravity: float
    torque_per_volt: float


def plant_coefficients(params: TwinParams) -> PlantCoefficients:
    """The thesis's eq. 3.2 coefficients (`PlantCoefficients`) from the parameters alone (no
    MuJoCo), the motor reflected through the gear by r² (backlash, friction and limits ignored)."""
    r, mp, ap = params.gear.ratio, params.motor, params.amplifier
    inertia = params.link.inertia_hinge + r**2 * mp.rotor_inertia
    damping = params.joint.damping + r**2 * mp.viscous
    if ap.mode in ("voltage", "pwm"):
        resistance = mp.resistance + ap.winding_resistance_extra
        volts_per_volt = ap.gain if ap.mode == "voltage" else ap.gain * ap.supply / params.daq.dac_full_scale
        damping += r**2 * mp.k**2 / resistance
        torque_per_volt = r * mp.k * volts_per_volt / resistance
    else:
        torque_per_volt = r * mp.k * ap.gain
    gravity = params.link.gravity_moment * params.sim.gravity
    return PlantCoefficients(inertia, damping, gravity, torque_per_volt)


def linearize(model: mujoco.MjModel, qpos: float = 0.0, ctrl: float = 0.0, *,
              timestep: float = 1e-5) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time (A, B) of the arm at qpos (rad) and ctrl, from MuJoCo's `mjd_transitionFD` of one
    semi-implicit Euler step of `timestep` s (the model's integrator and timestep put back after):
    A = (A_d − I)/dt, B = B_d/dt (error O(λ·dt)). State (qpos, qvel, act); shapes (nx, nx), (nx, nu)."""
    kept = model.opt.integrator, model.opt.timestep
    model.opt.integrator, model.opt.timestep = mujoco.mjtIntegrator.mjINT_EULER, timestep
    try:
        data = mujoco.MjData(model)
        data.qpos[:] = qpos
        data.ctrl[:] = ctrl
        mujoco.mj_forward(model, data)
        nx = 2 * model.nv + model.na
        a = np.zeros((nx, nx))
        bm = np.zeros((nx, model.nu))
        mujoco.mjd_transitionFD(model, data, 1e-6, True, a, bm, None, None)
    finally:
        model.opt.integrator, model.opt.timestep = kept
    return (a - np.eye(nx)) / timestep, bm / timestep
