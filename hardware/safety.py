"""The safety stage between controller and DAQ, in the loop for twin and hardware alike.

  stage = SafetyStage(daq.output_range)
  stage.check_measurement(k, y)        # raises SafetyTrip on an implausible or unsafe reading
  u = stage.filter_command(k, u)       # clamp into the DAQ's output range

  limits = SafetyLimits.for_hardware(daq.output_range, daq.input_range, soft_limits=(-8.0, 8.0))
  sup = SafetySupervisor(limits, period=1e-3, on_event=logger.event, estop=estop)

A trip ends the run: the loop puts the output at 0 V, logs the reason and stops.
`SafetyStage` is the command policy of every run (twin, validation, hardware): NaN, ±inf
and commands beyond ±`SafetyLimits.command_bound` trip, finite commands beyond the output
range are clamped and counted; `SafetySupervisor` is the full supervisor of a
hardware run: clamp and slew limit (also on (B,) batches), soft angle limits in sensor volts,
sensor plausibility (NaN, out of range, stuck at a rail, a jump no arm can make in one tick),
a deadline watchdog on the time between measurements, and an e-stop.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np
import numpy.typing as npt

from .daq import VoltageRange

EventHook = Callable[[int, str, str, str], None]

#: The supervisor limits of a hardware run unless the user sets them (`SafetyLimits.for_hardware`,
#: `srarm-twin hw run`'s defaults and help, and validation's slew threshold read these):
#: slew V/s (the thesis bench's), stuck_ticks ticks, max_rate V/s (2 V per 1 ms tick), watchdog s,
#: max_loss_rate (a fraction of the link's frames) over loss_window ticks.
HARDWARE_DEFAULTS: Mapping[str, float | int] = MappingProxyType(
    {"slew": 50.0, "stuck_ticks": 200, "max_rate": 2000.0, "watchdog": 0.05, "max_loss_rate": 0.05,
     "loss_window": 1000})

#: Default soft limits: this share of the way from 0 rad to each hard stop (or to ±π, the
#: potentiometer's span, where the plant has none); validation checks the same limits.
SOFT_LIMIT_FRACTION = 0.9


def default_soft_limits(hard_stops: tuple[float, float] | None) -> tuple[float, float]:
    """The default soft limits (low, high), rad: SOFT_LIMIT_FRACTION of the hard stops
    (low < 0 < high, rad), or of ±π where there are none (None)."""
    lo, hi = hard_stops if hard_stops is not None else (-math.pi, math.pi)
    return (SOFT_LIMIT_FRACTION * lo, SOFT_LIMIT_FRACTION * hi)


#: `soft_limits_volts`'s request for the default soft limits of the plant's hard stops
SOFT_LIMITS_FROM_PARAMS = "params"


def soft_limits_volts(requested: tuple[float, float] | str | None, hard_stops: tuple[float, float] | None,
                      volts_per_rad: float, offset: float = 0.0, *,
                      plant: str = "the plant") -> tuple[float, float] | None:
    """A run's soft limits, sensor volts. requested: None (off); SOFT_LIMITS_FROM_PARAMS
    (`default_soft_limits` of hard_stops, rad, through the sensor's scale, V/rad, and offset, V:
    what validation checks); or (low, high) V, which must lie inside the hard stops (the
    sensor's ±π span where there are none), else ValueError: a limit past a stop never trips."""
    if requested is None:
        return None
    if isinstance(requested, str):
        if requested != SOFT_LIMITS_FROM_PARAMS:
            raise ValueError(f"soft limits must be (low, high) V, None or {SOFT_LIMITS_FROM_PARAMS!r}, "
                             f"got {requested!r}")
        return angles_to_sensor_volts(default_soft_limits(hard_stops), volts_per_rad, offset)
    lo, hi = (float(v) for v in requested)
    stops = hard_stops or (-math.pi, math.pi)
    hard = angles_to_sensor_volts(stops, volts_per_rad, offset)
    if not (hard[0] < lo < hi < hard[1]):
        where = "hard stops" if hard_stops else "sensor's ±π span (no hard stops)"
        raise ValueError(f"--soft-limits {lo:g},{hi:g} V must lie inside the {where} of {plant}: "
                         f"[{stops[0]:g}, {stops[1]:g}] rad = [{hard[0]:.4g}, {hard[1]:.4g}] V "
                         "(a soft limit past a stop never trips)")
    return (lo, hi)


def angles_to_sensor_volts(angles: tuple[float, float], volts_per_rad: float,
                           offset: float = 0.0) -> tuple[float, float]:
    """(low, high) angles, rad, as (low, high) sensor volts (y = volts_per_rad·q + offset,
    either sign of scale)."""
    a, b = (volts_per_rad * q + offset for q in angles)
    return (min(a, b), max(a, b))


class SafetyTrip(RuntimeError):
    """The supervisor stopped the run; `reason` says why, `tick` when."""

    def __init__(self, reason: str, tick: int, detail: str = "") -> None:
        self.reason = reason
        self.tick = tick
        self.detail = detail
        super().__init__(f"safety stop at tick {tick}: {reason}" + (f" ({detail})" if detail else ""))


#: `command_kernel`'s verdicts
COMMAND_OK, COMMAND_CLAMPED, COMMAND_REFUSED = 0, 1, 2


def command_kernel(volts: float, low: float, high: float, bound: float) -> tuple[int, float]:
    """SafetyStage's policy for one float command, V: (COMMAND_REFUSED, volts) when NaN, ±inf
    or beyond ±bound; (COMMAND_CLAMPED, the nearer end) beyond [low, high]; else (COMMAND_OK,
    volts). Plain Python that numba compiles as it is (`srarm_twin.plant.fused`): the one definition
    of the policy for the per-tick path and the compiled chunks."""
    if not (-bound <= volts <= bound):  # NaN fails too
        return COMMAND_REFUSED, volts
    if volts < low:
        return COMMAND_CLAMPED, low
    if volts > high:
        return COMMAND_CLAMPED, high
    return COMMAND_OK, volts


def command_batch_kernel(volts: np.ndarray, out: np.ndarray, low: float, high: float, bound: float) -> int:
    """`command_kernel` over (B,) float64 commands, V, into out: the number of copies clamped, or
    -1 at the first copy refused (out then partly written). Plain Python that numba compiles."""
    clamped = 0
    for b in range(volts.shape[0]):
        verdict, out[b] = command_kernel(volts[b], low, high, bound)
        if verdict == COMMAND_REFUSED:
            return -1
        clamped += verdict == COMMAND_CLAMPED
    return clamped


def finite_kernel(volts: np.ndarray) -> bool:
    """Whether every one of (B,) float64 readings is finite (no NaN, no ±inf)."""
    for b in range(volts.shape[0]):
        if not math.isfinite(volts[b]):
            return False
    return True


@functools.cache
def _batch_kernels() -> tuple[Callable[..., int], Callable[..., bool]]:
    """(command_batch_kernel, finite_kernel) compiled by numba (imported here, on a run's first
    (B,) array: a bench's float path never pays for it; cached beside this module), or as they
    are without numba."""
    try:
        import numba
        from numba.extending import register_jitable
    except ImportError:
        return command_batch_kernel, finite_kernel
    register_jitable(command_kernel)
    jit = functools.partial(numba.njit, cache=True, nogil=True)
    return (jit("int64(float64[::1], float64[::1], float64, float64, float64)")(command_batch_kernel),
            jit("boolean(float64[::1])")(finite_kernel))


class SafetyStage:
    """The command policy of every run, twin and hardware alike, and the finite-reading check.

    A command that is not a number, infinite, or beyond ±command_bound V (a broken law, not a
    saturated one) trips: the run stops at 0 V with the reason. A finite command beyond the
    output range is clamped into it, counted (`clamped`, ticks) and, the first time, reported
    to on_event (kind "safety"). command_bound: V, default `SafetyLimits.command_bound`.
    on_event: hook(tick, kind, reason, detail), e.g. RunLogger.event; each trip is reported
    there (kind "trip") before it is raised.
    """

    def __init__(self, output_range: VoltageRange = VoltageRange(), *, command_bound: float | None = None,
                 on_event: EventHook | None = None) -> None:
        self.output_range = output_range
        self.command_bound = SafetyLimits.command_bound if command_bound is None else float(command_bound)
        if not (self.command_bound >= max(abs(output_range.low), abs(output_range.high))):
            raise ValueError(f"command_bound must be a number of volts >= the output range's largest |end| "
                             f"({max(abs(output_range.low), abs(output_range.high)):g} V), got {command_bound!r}")
        self.on_event = on_event
        self.reset()

    def reset(self) -> None:
        self.clamped = 0  # ticks on which a command was clamped
        self.trips: list[SafetyTrip] = []

    def counts(self) -> dict[str, int]:
        """What the stage did: ticks clamped, trips."""
        return {"clamped": self.clamped, "trips": len(self.trips)}

    def trip(self, tick: int, reason: str, detail: str = "") -> SafetyTrip:
        """Record and report a trip; the caller raises what this returns."""
        trip = SafetyTrip(reason, tick, detail)
        self.trips.append(trip)
        if self.on_event is not None:
            self.on_event(tick, "trip", reason, detail)
        return trip

    def _event(self, tick: int, kind: str, reason: str, detail: str) -> None:
        if self.on_event is not None:
            self.on_event(tick, kind, reason, detail)

    def check_measurement(self, tick: int, volts: float | np.ndarray) -> None:
        """Raise SafetyTrip when the reading is not a finite number."""
        if not (volts - volts == 0.0 if isinstance(volts, float) else _batch_kernels()[1](_flat(volts))):
            raise self.trip(tick, "sensor reading is not finite", f"read {volts!r}")  # NaN or ±inf

    def _refuse(self, tick: int, volts: npt.ArrayLike) -> SafetyTrip:
        """The trip for a command outside ±command_bound (NaN and ±inf included)."""
        v = np.asarray(volts, dtype=float)
        bad = v[~(np.abs(v) <= self.command_bound)] if v.ndim else v.reshape(1)
        first = float(bad[0])
        which = "NaN" if first != first else "infinite" if not np.isfinite(first) else "absurd"
        return self.trip(tick, f"controller command is {which}",
                         f"{first:g} V; a command must be finite and within ±{self.command_bound:g} V "
                         f"(one beyond [{self.output_range.low:g}, {self.output_range.high:g}] V within that is clamped)")

    def note_clamps(self, tick: int, volts: npt.ArrayLike, count: int = 1) -> None:
        """Count count clamped ticks, the first at tick with the command volts (reported to
        on_event when it is the run's first clamp)."""
        first = self.clamped == 0
        self.clamped += count
        if first:
            self._event(tick, "safety", "command clamped", f"{_fmt(volts)} V into "
                        f"[{self.output_range.low:g}, {self.output_range.high:g}] V (first time; counted after)")

    def filter_command(self, tick: int, volts: npt.ArrayLike) -> float | np.ndarray:
        """Return the command clamped into the output range; trips on NaN, ±inf and beyond
        ±command_bound."""
        low, high = self.output_range.low, self.output_range.high
        if isinstance(volts, float):
            verdict, u = command_kernel(volts, low, high, self.command_bound)
            if verdict == COMMAND_REFUSED:
                raise self._refuse(tick, volts)
            if verdict == COMMAND_CLAMPED:
                self.note_clamps(tick, volts)
            return u
        v = np.ascontiguousarray(volts, dtype=np.float64)
        out = np.empty_like(v)
        clamped = _batch_kernels()[0](v.reshape(-1), out.reshape(-1), low, high, self.command_bound)
        if clamped < 0:
            raise self._refuse(tick, v)
        if clamped:
            self.note_clamps(tick, v)
        return out


@dataclass(frozen=True)
class SafetyLimits:
    """What the supervisor enforces. Volts at the DAQ seam, seconds, ticks.

    output_range: commands are clamped into it.
    slew: max command slew, V/s (None: off); a hardware run's default is the thesis bench's
        (HARDWARE_DEFAULTS, as stuck_ticks, max_rate and watchdog).
    soft_limits: (low, high) sensor volts; a reading beyond trips (output to 0 V, stop).
    input_range: plausible readings; beyond by more than `range_margin` trips.
    rail_margin, stuck_ticks: a reading within rail_margin of an input_range end for
        stuck_ticks consecutive ticks trips (open wiper, unplugged sensor); None: off.
    max_rate: the fastest sensor change any arm can make, V/s; a larger jump between
        two readings trips (None: off). The hardware default 2000 V/s is 2 V per 1 ms tick:
        630 rad/s at the link at 3.18 V/rad, twice a 3200 rpm motor with no gear at all.
    watchdog: the longest wall time between two measurements, s (None: off).
    command_bound: a command beyond ±command_bound V (or NaN, ±inf) is a broken controller,
        not a saturated one: it trips, on the twin as on hardware (`SafetyStage`). 1000 V is
        100× the ±10 V seam, far above any law that merely saturates.
    max_loss_rate, loss_window: stop when more than max_loss_rate of the frames of the last
        loss_window device ticks were lost, in either direction (a DAQ with a link: serial://;
        host -> device as the device counts it); None: off. The hardware default, 5 % of 1000
        ticks: a link that loses one command in 20 no longer controls the arm it claims to.
    """

    output_range: VoltageRange = VoltageRange()
    slew: float | None = None
    soft_limits: tuple[float, float] | None = None
    input_range: VoltageRange | None = None
    range_margin: float = 0.05
    rail_margin: float = 0.02
    stuck_ticks: int | None = None
    max_rate: float | None = None
    watchdog: float | None = None
    command_bound: float = 1000.0
    max_loss_rate: float | None = None
    loss_window: int = int(HARDWARE_DEFAULTS["loss_window"])

    def __post_init__(self) -> None:
        if not (self.command_bound > 0 and np.isfinite(self.command_bound)):
            raise ValueError(f"command_bound must be a finite number of volts > 0, got {self.command_bound!r}")
        if self.max_loss_rate is not None and not (0 < self.max_loss_rate < 1):
            raise ValueError(f"max_loss_rate must be a fraction in (0, 1) or None, got {self.max_loss_rate!r}")
        if not (isinstance(self.loss_window, int) and self.loss_window >= 10):
            raise ValueError(f"loss_window must be an integer >= 10 ticks, got {self.loss_window!r}")
        if self.slew is not None and not (self.slew > 0):
            raise ValueError(f"slew limit must be > 0 V/s or None, got {self.slew!r}")
        if self.soft_limits is not None:
            lo, hi = self.soft_limits
            if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
                raise ValueError(f"soft limits must be finite with low < high, got {self.soft_limits!r}")
            object.__setattr__(self, "soft_limits", (float(lo), float(hi)))
        if self.stuck_ticks is not None and self.stuck_ticks < 1:
            raise ValueError(f"stuck_ticks must be >= 1 or None, got {self.stuck_ticks!r}")
        if self.max_rate is not None and not (self.max_rate > 0):
            raise ValueError(f"max_rate must be > 0 V/s or None, got {self.max_rate!r}")
        if self.watchdog is not None and not (self.watchdog > 0):
            raise ValueError(f"watchdog must be > 0 s or None, got {self.watchdog!r}")
        if self.range_margin < 0 or self.rail_margin < 0:
            raise ValueError(f"margins must be >= 0 V, got range {self.range_margin!r}, rail {self.rail_margin!r}")

    @classmethod
    def for_hardware(cls, output_range: VoltageRange, input_range: VoltageRange, **overrides: object) -> SafetyLimits:
        """The defaults of a hardware run (HARDWARE_DEFAULTS: slew limit, plausibility, watchdog),
        with `overrides` (None turns one off). Soft limits come from the plant's parameters
        (`default_soft_limits`), so the caller passes them."""
        base = dict(output_range=output_range, input_range=input_range, **HARDWARE_DEFAULTS)
        base.update(overrides)
        return cls(**base)  # type: ignore[arg-type]

    def disabled(self) -> list[str]:
        """The names of the supervisor's limits that are off (None): slew, soft_limits,
        stuck_ticks, max_rate, watchdog, max_loss_rate, and input_range (the out-of-range check)."""
        return [name for name in ("slew", "soft_limits", "input_range", "stuck_ticks", "max_rate", "watchdog",
                                  "max_loss_rate") if getattr(self, name) is None]

    def to_dict(self) -> dict[str, object]:
        rng = lambda r: None if r is None else [r.low, r.high]  # noqa: E731
        return {"output_range": rng(self.output_range), "slew": self.slew,
                "soft_limits": list(self.soft_limits) if self.soft_limits else None,
                "input_range": rng(self.input_range), "range_margin": self.range_margin,
                "rail_margin": self.rail_margin, "stuck_ticks": self.stuck_ticks,
                "max_rate": self.max_rate, "watchdog": self.watchdog, "command_bound": self.command_bound,
                "max_loss_rate": self.max_loss_rate, "loss_window": self.loss_window}


class SafetySupervisor(SafetyStage):
    """The full supervisor: a SafetyStage with slew, soft limits, plausibility, watchdog, e-stop.

    period: the loop's period, s (slew and jump limits scale with the ticks elapsed).
    on_event: hook(tick, kind, reason, detail), e.g. RunLogger.event; each trip is reported
    there (kind "trip") before it is raised, and the first clamp / slew limit of a run too.
    estop: anything with a `triggered` attribute (str reason or "") checked every tick.
    now: the wall-time source of the watchdog (seconds, injectable for tests).
    """

    def __init__(self, limits: SafetyLimits, *, period: float, on_event: EventHook | None = None,
                 estop: object | None = None, now: Callable[[], float] = time.monotonic) -> None:
        if not (period > 0):
            raise ValueError(f"period must be > 0 s, got {period!r}")
        self.limits = limits
        self.period = float(period)
        self.estop = estop
        self.now = now
        super().__init__(limits.output_range, command_bound=limits.command_bound, on_event=on_event)

    def reset(self) -> None:
        super().reset()
        self.slew_limited = 0
        self._last_y: np.ndarray | float | None = None
        self._last_k: int | None = None
        self._last_t: float | None = None
        self._last_u: np.ndarray | float | None = None
        self._last_uk: int | None = None
        self._rail_run = 0

    def counts(self) -> dict[str, int]:
        return {**super().counts(), "slew_limited": self.slew_limited}

    # -- the loop's calls -------------------------------------------------------------------
    def check_measurement(self, tick: int, volts: float | np.ndarray) -> None:
        lim = self.limits
        now = self.now()
        if self.estop is not None and getattr(self.estop, "triggered", ""):
            raise self.trip(tick, "e-stop", str(self.estop.triggered))
        if lim.watchdog is not None and self._last_t is not None and now - self._last_t > lim.watchdog:
            raise self.trip(tick, "deadline watchdog",
                            f"{(now - self._last_t) * 1e3:.1f} ms since the last measurement "
                            f"(limit {lim.watchdog * 1e3:.1f} ms)")
        if isinstance(volts, float) and (self._last_y is None or isinstance(self._last_y, float)):
            self._check_scalar(tick, volts, now)
            return
        y = np.asarray(volts, dtype=float)
        if not _batch_kernels()[1](_flat(y)):
            raise self.trip(tick, "sensor reading is not finite", f"read {volts!r}")
        if lim.input_range is not None:
            lo, hi = lim.input_range.low - lim.range_margin, lim.input_range.high + lim.range_margin
            if np.any(y < lo) or np.any(y > hi):
                raise self.trip(tick, "sensor reading out of range",
                                f"read {_fmt(y)} V, plausible [{lim.input_range.low:g}, {lim.input_range.high:g}] V")
            if lim.stuck_ticks is not None:
                at_rail = (np.any(y >= lim.input_range.high - lim.rail_margin)
                           or np.any(y <= lim.input_range.low + lim.rail_margin))
                self._rail_run = self._rail_run + 1 if at_rail else 0
                if self._rail_run >= lim.stuck_ticks:
                    raise self.trip(tick, "sensor stuck at a rail",
                                    f"read {_fmt(y)} V for {self._rail_run} ticks (limit {lim.stuck_ticks}); "
                                    "open wiper or unplugged sensor?")
        if lim.soft_limits is not None:
            lo, hi = lim.soft_limits
            if np.any(y < lo) or np.any(y > hi):
                raise self.trip(tick, "soft angle limit exceeded", f"read {_fmt(y)} V, limits [{lo:g}, {hi:g}] V")
        if lim.max_rate is not None and self._last_y is not None:
            ticks = max(1, tick - (self._last_k or 0))
            jump = np.max(np.abs(y - self._last_y))
            if jump > lim.max_rate * self.period * ticks:
                raise self.trip(tick, "implausible sensor jump",
                                f"{jump:.3f} V in {ticks} tick(s), limit {lim.max_rate * self.period * ticks:.3f} V "
                                f"({lim.max_rate:g} V/s)")
        self._last_y, self._last_k, self._last_t = y, tick, now

    def _check_scalar(self, tick: int, y: float, now: float) -> None:
        """check_measurement's checks for one float reading, in plain Python (the loop's hot
        path: numpy on a Python float costs ~20 µs a tick). The same trips, in the same order,
        at the same thresholds as the array path."""
        lim = self.limits
        if y - y != 0.0:  # NaN or ±inf
            raise self.trip(tick, "sensor reading is not finite", f"read {y!r}")
        rng = lim.input_range
        if rng is not None:
            if y < rng.low - lim.range_margin or y > rng.high + lim.range_margin:
                raise self.trip(tick, "sensor reading out of range",
                                f"read {_fmt(y)} V, plausible [{rng.low:g}, {rng.high:g}] V")
            if lim.stuck_ticks is not None:
                at_rail = y >= rng.high - lim.rail_margin or y <= rng.low + lim.rail_margin
                self._rail_run = self._rail_run + 1 if at_rail else 0
                if self._rail_run >= lim.stuck_ticks:
                    raise self.trip(tick, "sensor stuck at a rail",
                                    f"read {_fmt(y)} V for {self._rail_run} ticks (limit {lim.stuck_ticks}); "
                                    "open wiper or unplugged sensor?")
        if lim.soft_limits is not None:
            lo, hi = lim.soft_limits
            if y < lo or y > hi:
                raise self.trip(tick, "soft angle limit exceeded", f"read {_fmt(y)} V, limits [{lo:g}, {hi:g}] V")
        if lim.max_rate is not None and self._last_y is not None:
            ticks = max(1, tick - (self._last_k or 0))
            jump = abs(y - self._last_y)
            if jump > lim.max_rate * self.period * ticks:
                raise self.trip(tick, "implausible sensor jump",
                                f"{jump:.3f} V in {ticks} tick(s), limit {lim.max_rate * self.period * ticks:.3f} V "
                                f"({lim.max_rate:g} V/s)")
        self._last_y, self._last_k, self._last_t = y, tick, now

    def filter_command(self, tick: int, volts: npt.ArrayLike) -> float | np.ndarray:
        """Clamp into the output range, then limit the slew from the last command written."""
        if isinstance(volts, float) and (self._last_u is None or isinstance(self._last_u, float)):
            return self._filter_scalar(tick, volts)
        u = super().filter_command(tick, volts)
        slew = self.limits.slew
        if slew is not None:
            if self._last_u is None:
                prev = 0.0  # the output sits at 0 V before the first command
                ticks = 1
            else:
                prev, ticks = self._last_u, max(1, tick - (self._last_uk or 0))
            step = slew * self.period * ticks
            if isinstance(u, float) and isinstance(prev, float):
                limited = min(max(u, prev - step), prev + step)
                changed = limited != u
            else:
                limited = np.clip(u, np.asarray(prev) - step, np.asarray(prev) + step)
                changed = bool(np.any(limited != u))
            if changed:
                self.slew_limited += 1
                if self.slew_limited == 1:
                    self._event(tick, "safety", "command slew limited",
                                f"{_fmt(u)} V after {_fmt(prev)} V, limit {slew:g} V/s (first time; counted after)")
            u = limited
        self._last_u, self._last_uk = u, tick
        return u

    def _filter_scalar(self, tick: int, volts: float) -> float:
        """filter_command for one float command in plain Python; the same result and events."""
        low, high = self.output_range.low, self.output_range.high
        if not (-self.command_bound <= volts <= self.command_bound):  # NaN fails too
            raise self._refuse(tick, volts)
        u = volts
        if u < low or u > high:
            self.note_clamps(tick, volts)
            u = low if u < low else high
        slew = self.limits.slew
        if slew is not None:
            if self._last_u is None:
                prev, ticks = 0.0, 1  # the output sits at 0 V before the first command
            else:
                prev, ticks = self._last_u, max(1, tick - (self._last_uk or 0))
            step = slew * self.period * ticks
            limited = min(max(u, prev - step), prev + step)
            if limited != u:
                self.slew_limited += 1
                if self.slew_limited == 1:
                    self._event(tick, "safety", "command slew limited",
                                f"{_fmt(u)} V after {_fmt(prev)} V, limit {slew:g} V/s (first time; counted after)")
            u = limited
        self._last_u, self._last_uk = u, tick
        return u


def _flat(volts: npt.ArrayLike) -> np.ndarray:
    """Readings or commands as one (B,) C-contiguous float64 array (a view where they are one)."""
    return np.ascontiguousarray(volts, dtype=np.float64).reshape(-1)


def _fmt(v: object) -> str:
    a = np.asarray(v, dtype=float)
    return f"{float(a):.4g}" if a.ndim == 0 else np.array2string(a, precision=4, threshold=6)
