"""What a run leaves behind, typed: `RunOutcome` holds the `RunSummary` that summary.json is.

  outcome.summary.figures.rms_error_last40, outcome.summary.stop.reason   # typed
  outcome.summary["rms_error_last40"], outcome.summary["stop"]["reason"]  # as summary.json reads
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from srarm_twin.core.jsonout import JsonRecord
from srarm_twin.core.stopsignals import signal_name
from srarm_twin.experiments.loop import LoopResult
from srarm_twin.logs.summary import Figures

__all__ = ["HardwareReport", "RunOutcome", "RunSummary", "SafetyCounts", "StopSummary"]


@dataclass(frozen=True)
class StopSummary(JsonRecord):
    """summary.json's "stop": reason, detail, ticks, the signal's name, and the 0 V's `loop.SAFE_STATES` key."""

    reason: str
    detail: str
    ticks: int
    signal: str | None
    zero_volts: str
    zero_volts_detail: str

    @classmethod
    def of(cls, result: LoopResult) -> StopSummary:
        return cls(result.reason, result.detail, result.ticks, signal_name(result.signum) if result.signum else None,
                   result.safe_state, result.safe_state_detail)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)   # signal None kept (null in summary.json)


@dataclass(frozen=True)
class SafetyCounts(JsonRecord):
    """summary.json's "safety" (`SafetyStage.counts()`): ticks clamped, trips, ticks slew-limited (hardware)."""

    clamped: int
    trips: int
    slew_limited: int | None = None

    @classmethod
    def of(cls, counts: Mapping[str, int]) -> SafetyCounts:
        return cls(int(counts["clamped"]), int(counts["trips"]),
                   None if counts.get("slew_limited") is None else int(counts["slew_limited"]))


@dataclass(frozen=True)
class HardwareReport(JsonRecord):
    """summary.json's "hardware": interlock status, tuning results, clock (`ClockStats`), supervisor
    and link counts, trips, and any error closing the DAQ."""

    interlock: str
    tuning: Mapping[str, Any]
    clock: Any
    supervisor: SafetyCounts
    trips: tuple[str, ...]
    link: Mapping[str, Any] | None = None
    close_errors: tuple[str, ...] = ()

    @property
    def missed(self) -> int:
        """Ticks the clock missed."""
        return int(self.clock.missed)

    @property
    def longest_run(self) -> int:
        """The longest run of consecutive missed ticks (0 where the clock does not count runs)."""
        return int(getattr(self.clock, "longest_run", 0))

    def counts(self) -> dict[str, Any]:
        """clock, supervisor, trips and link: the log's "hardware counts" event."""
        clock = self.clock.to_dict() if hasattr(self.clock, "to_dict") else vars(self.clock).copy()
        link = {} if self.link is None else {"link": self.link}
        return {"clock": clock, "supervisor": self.supervisor, "trips": list(self.trips), **link}

    def to_dict(self) -> dict[str, Any]:
        return {"interlock": self.interlock, "tuning": self.tuning, **self.counts(),
                "close_errors": list(self.close_errors)}


@dataclass(frozen=True)
class RunSummary(JsonRecord):
    """summary.json: figures (`Figures`), what ran, the stop, safety counts, loop wall time (s), hardware, live."""

    figures: Figures
    scenario: str
    controller: str
    preset: str | None
    stop: StopSummary
    safety: SafetyCounts
    wall_time: float
    hardware: HardwareReport | None = None
    live: Mapping[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        extra = {k: v for k, v in (("hardware", self.hardware), ("live", self.live)) if v is not None}
        return {**self.figures.to_dict(), "scenario": self.scenario, "controller": self.controller,
                "preset": self.preset, "stop": self.stop, "safety": self.safety, "wall_time": self.wall_time, **extra}


@dataclass(frozen=True)
class RunOutcome:
    """What a run left behind: folder, log, summary.json's record, plots, and the `LoopResult`."""

    out: Path
    log_path: Path
    summary: RunSummary
    result: LoopResult
    plots: list[Path] = field(default_factory=list)

    @property
    def hardware(self) -> HardwareReport | None:
        """The hardware's counts (a bench run), else None."""
        return self.summary.hardware
