"""The twin's physical parameters: one tree of frozen, validated dataclasses, loaded from TOML.

  params = load_params("lab-arm")                    # a shipped preset, or a path to a TOML file
  heavier = params.with_values({"link.mass": 0.3})   # dotted names, as calibration and validation use
  print(params.to_toml())

SI units throughout (m, kg, s, rad, V, A, Ohm, H); each field's unit is in its class's
docstring. Bad values raise ParameterError naming the field and the value."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import tomli_w

from srarm_twin.core.userinput import did_you_mean, finite_number, load_toml, read_text, refuse_unknown


class ParameterError(ValueError):
    """A parameter file or value is not what the twin can build."""


# --------------------------------------------------------------------------- validation helpers
def _check(ok: bool, where: str, value: Any, expected: str) -> None:
    if not ok:
        raise ParameterError(f"{where} must be {expected}, got {value!r}")


def _numbers(obj: Any, op: str, **units: str) -> None:
    """Each named field of obj a finite number, op "> 0", ">= 0" or "" (any); "?" before op: None allowed too.
    units: field name -> its unit, for the message."""
    optional, op = op.startswith("?"), op.lstrip("?")
    for name, unit in units.items():
        v = getattr(obj, name)
        if optional and v is None:
            continue
        ok = finite_number(v) and (v > 0 if op == "> 0" else v >= 0 if op == ">= 0" else True)
        _check(ok, f"{obj._section}.{name}", v, " ".join(w for w in ("a finite number", op, unit) if w))


def _count(x: Any, low: int, high: int) -> bool:
    """An integer (not a bool) within low..high."""
    return isinstance(x, int) and not isinstance(x, bool) and low <= x <= high


# --------------------------------------------------------------------------- the tree
@dataclass(frozen=True)
class LinkParams:
    """The rigid link: a bar hanging from the hinge, with an optional tip mass. m, kg, kg·m².

    length: hinge to tip. mass: bar. com: hinge to the bar's centre of mass (None: length/2).
    inertia_com: about the centre of mass, axis parallel to the hinge (None: m·(length² +
    thickness²)/12). width, thickness: along the hinge axis, in the swing plane. tip_mass, tip_radius."""

    _section = "link"
    length: float = 0.30
    mass: float = 0.20
    com: float | None = None
    inertia_com: float | None = None
    width: float = 0.025
    thickness: float = 0.006
    tip_mass: float = 0.0
    tip_radius: float = 0.015

    def __post_init__(self) -> None:
        _numbers(self, "> 0", length="m", mass="kg", width="m", thickness="m", tip_radius="m")
        _numbers(self, ">= 0", tip_mass="kg")
        _numbers(self, "?> 0", com="m", inertia_com="kg·m²")
        if self.com is not None:
            _check(self.com <= self.length, "link.com", self.com, f"<= link.length ({self.length} m)")

    @property
    def com_distance(self) -> float:
        """Hinge to the bar's centre of mass, m."""
        return self.length / 2 if self.com is None else self.com

    @property
    def bar_inertia_com(self) -> float:
        """Bar inertia about its centre of mass, kg·m²."""
        if self.inertia_com is not None:
            return self.inertia_com
        return self.mass * (self.length**2 + self.thickness**2) / 12.0

    @property
    def inertia_hinge(self) -> float:
        """Link inertia about the hinge (bar and tip mass), kg·m²."""
        return self.bar_inertia_com + self.mass * self.com_distance**2 + self.tip_mass * self.length**2

    @property
    def gravity_moment(self) -> float:
        """Sum of mass × distance to the hinge, kg·m (times g: the gravity torque at 90°)."""
        return self.mass * self.com_distance + self.tip_mass * self.length


@dataclass(frozen=True)
class JointParams:
    """The hinge, link side. damping: viscous friction B_l, N·m·s/rad. frictionloss:
    Coulomb friction, N·m. range: hard stops (low, high), rad, or None for none."""

    _section = "joint"
    damping: float = 0.0
    frictionloss: float = 0.0
    range: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        _numbers(self, ">= 0", damping="N·m·s/rad", frictionloss="N·m")
        if self.range is not None:
            r = tuple(self.range)
            _check(len(r) == 2 and all(finite_number(x) for x in r) and r[0] < 0.0 < r[1], "joint.range", self.range,
                   "two finite angles (low, high) in rad with low < 0 < high")
            object.__setattr__(self, "range", (float(r[0]), float(r[1])))


@dataclass(frozen=True)
class GearParams:
    """The gearbox. ratio: motor turns per link turn (r). backlash: total play at the output, rad
    (0: rigid; an unsprung range-limited hinge). output_inertia: the stage carrying it, kg·m²."""

    _section = "gear"
    ratio: float = 1.0
    backlash: float = 0.0
    output_inertia: float = 1e-5

    def __post_init__(self) -> None:
        _numbers(self, "> 0", ratio="")
        _numbers(self, ">= 0", backlash="rad")
        _numbers(self, "> 0", output_inertia="kg·m²")
        _check(self.backlash < 0.5, "gear.backlash", self.backlash, "< 0.5 rad")


@dataclass(frozen=True)
class MotorParams:
    """The permanent-magnet DC motor, motor side (MuJoCo reflects inertia and damping by r²).

    resistance: R, Ohm. kt: N·m/A. ke: back-EMF, V·s/rad. inductance: L, H (0: current
    algebraic). rotor_inertia: J_m, kg·m². viscous: B_m, N·m·s/rad. current_limit: A (None: none).
    torque_limit: N·m at the motor shaft (None: none; takes precedence over current_limit).
    lugre: (stiffness N·m/rad, damping N·m·s/rad, coulomb N·m, static N·m, stribeck rad/s), or None."""

    _section = "motor"
    resistance: float = 1.0
    kt: float = 0.01
    ke: float = 0.01
    inductance: float = 0.0
    rotor_inertia: float = 1e-6
    viscous: float = 0.0
    current_limit: float | None = None
    torque_limit: float | None = None
    lugre: tuple[float, float, float, float, float] | None = None

    def __post_init__(self) -> None:
        _numbers(self, "> 0", resistance="Ohm", kt="N·m/A", ke="V·s/rad")
        _numbers(self, ">= 0", inductance="H", rotor_inertia="kg·m²", viscous="N·m·s/rad")
        _numbers(self, "?> 0", current_limit="A", torque_limit="N·m")
        if self.lugre is not None:
            v = tuple(self.lugre)
            _check(len(v) == 5 and all(finite_number(x) and x >= 0 for x in v) and v[0] > 0, "motor.lugre", self.lugre,
                   "five numbers >= 0 (stiffness > 0, damping, coulomb, static, stribeck)")
            object.__setattr__(self, "lugre", tuple(float(x) for x in v))

    @property
    def k(self) -> float:
        """The effective motor constant MuJoCo uses, sqrt(kt·ke), N·m/A."""
        return math.sqrt(self.kt * self.ke)


@dataclass(frozen=True)
class AmplifierParams:
    """The servo amplifier between the DAQ output and the motor terminals.

    mode "voltage": motor volts = gain·(u + offset), gain V/V, clipped at ±rail V.
    mode "current": motor current = gain·(u + offset), gain A/V, clipped at ±current_limit A,
    output voltage limited to ±rail V. rail None: unlimited.
    mode "pwm" (sign-magnitude H-bridge): duty d = gain·(u + offset) / daq.dac_full_scale, clipped
    at ±1, |d| rounded to pwm_counts (0: ideal), dead time d → sign(d)·max(|d| − duty_dead_zone, 0);
    mean winding voltage d·supply, motor resistance + bridge_resistance. No ripple.
    off_phase "brake": mean terminal voltage d·supply exactly. "coast" (needs motor.inductance = 0):
    current only during the pulse, mean voltage V + (1 − |V|/supply)·K·ω for the brake-mode V,
    ω at each physics step's start. Not modelled: diode conduction and drop, regeneration.
    delay: input transport delay, s (>= 0, `chain.DelayLine`). gain_negative: gain where
    u + offset < 0 (None: gain). deadband: V, sign(v)·max(|v| − deadband, 0). supply: V (pwm only,
    required). pwm_counts: counts for 100 % duty (0: ideal). bridge_resistance: R_on, Ohm (pwm).
    duty_dead_zone: fraction in [0, 1). off_phase: "brake" | "coast" (pwm)."""

    _section = "amplifier"
    mode: Literal["voltage", "current", "pwm"] = "voltage"
    gain: float = 1.0
    offset: float = 0.0
    rail: float | None = None
    current_limit: float | None = None
    delay: float = 0.0
    gain_negative: float | None = None
    deadband: float = 0.0
    supply: float | None = None
    pwm_counts: int = 0
    bridge_resistance: float = 0.0
    duty_dead_zone: float = 0.0
    off_phase: Literal["brake", "coast"] = "brake"

    def __post_init__(self) -> None:
        _check(self.mode in ("voltage", "current", "pwm"), "amplifier.mode", self.mode,
               '"voltage", "current" or "pwm"')
        _check(finite_number(self.gain) and self.gain != 0, "amplifier.gain", self.gain, "a finite nonzero number")
        _numbers(self, "", offset="V")
        _numbers(self, "?> 0", rail="V", current_limit="A")
        _numbers(self, ">= 0", delay="s")
        if self.gain_negative is not None:
            _check(finite_number(self.gain_negative) and self.gain_negative != 0 and (self.gain_negative > 0) == (self.gain > 0),
                   "amplifier.gain_negative", self.gain_negative, "None or a finite nonzero number of the sign of gain")
        _numbers(self, ">= 0", deadband="V")
        _numbers(self, "?> 0", supply="V")
        _check(_count(self.pwm_counts, 0, 2**24), "amplifier.pwm_counts", self.pwm_counts,
               "an integer in 0..16777216 (0: ideal duty)")
        _numbers(self, ">= 0", bridge_resistance="Ohm")
        _check(finite_number(self.duty_dead_zone) and 0 <= self.duty_dead_zone < 1, "amplifier.duty_dead_zone",
               self.duty_dead_zone, "a duty fraction in [0, 1)")
        _check(self.off_phase in ("brake", "coast"), "amplifier.off_phase", self.off_phase, '"brake" or "coast"')
        if self.mode == "pwm":
            _check(self.supply is not None, "amplifier.supply", self.supply,
                   'the bridge supply in V (> 0) with mode = "pwm"')
            for name, what in (("rail", "the bridge's limit is amplifier.supply"),
                               ("current_limit", "a PWM bridge commands voltage; use motor.current_limit")):
                _check(getattr(self, name) is None, f"amplifier.{name}", getattr(self, name),
                       f'left out with mode = "pwm" ({what})')
        else:
            for name, default in (("supply", None), ("pwm_counts", 0), ("bridge_resistance", 0.0),
                                  ("duty_dead_zone", 0.0), ("off_phase", "brake")):
                _check(getattr(self, name) == default, f"amplifier.{name}", getattr(self, name),
                       f'left at {default!r} unless mode = "pwm" (mode is {self.mode!r})')

    @property
    def winding_resistance_extra(self) -> float:
        """Resistance the drive adds in series with the winding, Ohm (the bridge's R_on in pwm mode)."""
        return self.bridge_resistance if self.mode == "pwm" else 0.0


@dataclass(frozen=True)
class SensorParams:
    """The angle sensor and its signal conditioning, angle to volts.

    kind "potentiometer" (on the link): volts_per_rad·q + offset + noise, clipped at ±range V,
    then the ADC. kind "encoder" (motor shaft): count c = floor(q_m·cpr / 2π), q_m = gear.ratio ×
    the gear output angle (no backlash play), read as c·2π/(cpr·gear.ratio) rad, then
    volts_per_rad·(that) + offset + noise; no rails, no ADC.
    volts_per_rad: V/rad (10/π: ±π rad ↔ ±10 V). offset: V at q = 0. noise: std, V. range: ±V
    (potentiometer). seed: noise seed. cpr: counts per motor revolution (encoder). wrap: the count
    wraps to a signed [−wrap/2, wrap/2) (None: never; encoder)."""

    _section = "sensor"
    volts_per_rad: float = 10.0 / math.pi
    offset: float = 0.0
    noise: float = 0.0
    range: float = 10.0
    seed: int = 0
    kind: Literal["potentiometer", "encoder"] = "potentiometer"
    cpr: int | None = None
    wrap: int | None = None

    def __post_init__(self) -> None:
        _check(finite_number(self.volts_per_rad) and self.volts_per_rad != 0, "sensor.volts_per_rad", self.volts_per_rad,
               "a finite nonzero number of V/rad")
        _numbers(self, "", offset="V")
        _numbers(self, ">= 0", noise="V")
        _numbers(self, "> 0", range="V")
        _check(isinstance(self.seed, int) and not isinstance(self.seed, bool), "sensor.seed", self.seed, "an integer")
        _check(self.kind in ("potentiometer", "encoder"), "sensor.kind", self.kind, '"potentiometer" or "encoder"')
        if self.kind == "encoder":
            _check(_count(self.cpr, 1, 2**31), "sensor.cpr", self.cpr,
                   'the encoder\'s counts per motor revolution, an integer >= 1, with kind = "encoder"')
            if self.wrap is not None:
                _check(_count(self.wrap, 2, 2**63), "sensor.wrap", self.wrap, "None or an integer number of counts >= 2")
        else:
            for name in ("cpr", "wrap"):
                _check(getattr(self, name) is None, f"sensor.{name}", getattr(self, name),
                       f'left out unless kind = "encoder" (kind is {self.kind!r})')


@dataclass(frozen=True)
class DAQParams:
    """The DAQ card's converters (Advantech PCI-1711: 12-bit, ±10 V in and out).

    adc_bits, dac_bits: resolution (0: ideal). range: ±V for both, unless adc_range / dac_range
    (V; the DAC's also the PWM command full scale). transfer: "mid-tread" (codes
    −full_scale + k·lsb, nearest code) or "mid-riser" ((floor(v / lsb) + ½)·lsb);
    lsb = 2·full_scale / 2**bits."""

    _section = "daq"
    adc_bits: int = 0
    dac_bits: int = 0
    range: float = 10.0
    adc_range: float | None = None
    dac_range: float | None = None
    transfer: Literal["mid-tread", "mid-riser"] = "mid-tread"

    def __post_init__(self) -> None:
        for name in ("adc_bits", "dac_bits"):
            v = getattr(self, name)
            _check(_count(v, 0, 24), f"daq.{name}", v, "an integer in 0..24")
        _numbers(self, "> 0", range="V")
        _numbers(self, "?> 0", adc_range="V", dac_range="V")
        _check(self.transfer in ("mid-tread", "mid-riser"), "daq.transfer", self.transfer,
               '"mid-tread" or "mid-riser"')

    @property
    def adc_full_scale(self) -> float:
        """The ADC spans ±adc_full_scale V."""
        return self.range if self.adc_range is None else self.adc_range

    @property
    def dac_full_scale(self) -> float:
        """The DAC (or the PWM's command) spans ±dac_full_scale V."""
        return self.range if self.dac_range is None else self.dac_range

    @property
    def adc_lsb(self) -> float:
        """One ADC count, V (0.0 when ideal)."""
        return 0.0 if self.adc_bits == 0 else 2.0 * self.adc_full_scale / 2**self.adc_bits

    @property
    def dac_lsb(self) -> float:
        """One DAC count, V (0.0 when ideal)."""
        return 0.0 if self.dac_bits == 0 else 2.0 * self.dac_full_scale / 2**self.dac_bits


@dataclass(frozen=True)
class SimParams:
    """Physics settings. timestep: MuJoCo step, s (the control period must be a whole
    number of them). integrator: MuJoCo's integrator. gravity: m/s², downward."""

    _section = "sim"
    timestep: float = 0.001
    integrator: Literal["RK4", "implicitfast", "implicit", "Euler"] = "RK4"
    gravity: float = 9.81

    def __post_init__(self) -> None:
        _numbers(self, "> 0", timestep="s")
        _check(self.integrator in ("RK4", "implicitfast", "implicit", "Euler"), "sim.integrator",
               self.integrator, '"RK4", "implicitfast", "implicit" or "Euler"')
        _numbers(self, ">= 0", gravity="m/s²")


_SECTIONS: dict[str, type] = {k._section: k for k in (LinkParams, JointParams, GearParams, MotorParams, AmplifierParams,
                                                     SensorParams, DAQParams, SimParams)}


@dataclass(frozen=True)
class TwinParams:
    """Every parameter of one bench, twin or real. name and description identify it;
    sources maps a dotted field name to where its value came from (catalogue, thesis)."""

    name: str = "custom"
    description: str = ""
    link: LinkParams = field(default_factory=LinkParams)
    joint: JointParams = field(default_factory=JointParams)
    gear: GearParams = field(default_factory=GearParams)
    motor: MotorParams = field(default_factory=MotorParams)
    amplifier: AmplifierParams = field(default_factory=AmplifierParams)
    sensor: SensorParams = field(default_factory=SensorParams)
    daq: DAQParams = field(default_factory=DAQParams)
    sim: SimParams = field(default_factory=SimParams)
    sources: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.amplifier.off_phase == "coast" and self.motor.inductance > 0:
            raise ParameterError(
                'amplifier.off_phase = "coast" is modelled with the current dying out within each PWM '
                f"period, which needs motor.inductance = 0, got {self.motor.inductance!r} H (use \"brake\")")

    # ---------------------------------------------------------------- construction
    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], *, origin: str = "parameters") -> TwinParams:
        """Build from nested mappings as TOML gives them; unknown names are refused."""
        data = dict(data)
        top = {"name", "description", "sources", *_SECTIONS}
        refuse_unknown(data, sorted(top), where=origin, error=ParameterError)
        kwargs: dict[str, Any] = {k: data[k] for k in ("name", "description") if k in data}
        kwargs["sources"] = dict(data.get("sources", {}))
        for section, klass in _SECTIONS.items():
            values = {k: tuple(v) if isinstance(v, list) else v for k, v in dict(data.get(section, {})).items()}
            refuse_unknown(values, sorted(f.name for f in fields(klass)), where=f"{origin} [{section}]",
                           error=ParameterError)
            try:
                kwargs[section] = klass(**values)
            except TypeError as exc:  # wrong value types reaching the comparisons
                raise ParameterError(f"{origin} [{section}]: {exc}") from None
        return cls(**kwargs)

    @classmethod
    def from_toml(cls, text: str, *, origin: str = "parameters") -> TwinParams:
        """From TOML text; an empty table is refused (it would mean the defaults, no bench's plant)."""
        data = load_toml(text, origin=origin, error=ParameterError)
        if not data:
            raise ParameterError(f"{origin} is empty: it would mean the built-in defaults, not your plant; "
                                 "start from a preset (`srarm-twin presets`, models/presets/*.toml)")
        return cls.from_mapping(data, origin=origin)

    def to_mapping(self) -> dict[str, Any]:
        """Nested plain dict (None values left out, as TOML has no null)."""
        out: dict[str, Any] = {"name": self.name, "description": self.description}
        for section in _SECTIONS:
            sub = getattr(self, section)
            out[section] = {f.name: (list(v) if isinstance(v, tuple) else v) for f in fields(sub)
                            if (v := getattr(sub, f.name)) is not None}
        if self.sources:
            out["sources"] = dict(self.sources)
        return out

    def to_toml(self) -> str:
        return tomli_w.dumps(self.to_mapping())

    # ---------------------------------------------------------------- dotted access
    def value(self, dotted: str) -> Any:
        """The value of e.g. "link.mass"."""
        section, name = _split_dotted(dotted)
        return getattr(getattr(self, section), name)

    def with_values(self, values: Mapping[str, Any]) -> TwinParams:
        """A copy with dotted fields replaced, validated again."""
        by_section: dict[str, dict[str, Any]] = {}
        for dotted, v in values.items():
            section, name = _split_dotted(dotted)
            by_section.setdefault(section, {})[name] = v
        changes = {s: dataclasses.replace(getattr(self, s), **kv) for s, kv in by_section.items()}
        return dataclasses.replace(self, **changes)

    @staticmethod
    def field_names() -> list[str]:
        """Every dotted parameter name ("link.mass", ...)."""
        return [f"{s}.{f.name}" for s, k in _SECTIONS.items() for f in fields(k)]


def _split_dotted(dotted: str) -> tuple[str, str]:
    section, _, name = dotted.partition(".")
    if section not in _SECTIONS or name not in {f.name for f in fields(_SECTIONS[section])}:
        raise ParameterError(f"unknown parameter {dotted!r}{did_you_mean(dotted, TwinParams.field_names())}")
    return section, name


# --------------------------------------------------------------------------- presets
_PRESETS = resources.files("srarm_twin.models.presets")


def preset_names() -> list[str]:
    """Names of the shipped presets."""
    return sorted(p.name[:-5] for p in _PRESETS.iterdir() if p.name.endswith(".toml"))


def load_params(preset_or_path: str | Path) -> TwinParams:
    """A shipped preset by name, or a TOML file by path."""
    text_name = str(preset_or_path)
    if text_name.endswith(".toml") or Path(text_name).exists():
        text = read_text(Path(text_name), what="parameter", error=ParameterError)
        return TwinParams.from_toml(text, origin=text_name)
    names = preset_names()
    if text_name not in names:
        hint = did_you_mean(text_name, names)
        raise ParameterError(f"unknown preset {text_name!r}{hint} (presets: {', '.join(names)})")
    return TwinParams.from_toml((_PRESETS / f"{text_name}.toml").read_text(), origin=f"preset {text_name!r}")
