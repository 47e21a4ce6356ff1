"""What a validation run puts around the one loop: an in-memory recorder and a safety stage
that remembers the raw commands.

  run = run_variants(variants, "afir", None, refs, period=1e-3)   # one BatchTwin (single=True: a Twin)
  run.recorder.y, .u, .raw, .q      # (n, B) arrays, volts and rad
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from controllers import make_controller
from hardware import DAQ, SafetyStage

from srarm_twin.experiments.loop import LoopResult, TickArrays, run_loop
from srarm_twin.plant.twin import BatchTwin, Twin
from srarm_twin.plant.daq import TwinDAQ
from srarm_twin.validate.spreads import Variant, check_variant_layout


class ArrayRecorder(TickArrays):
    """The loop's recorder for validation: `TickArrays` (y, u, q, stop) and raw: the
    controller's command before the safety stage, V (filled by RecordingSafety). state_max: per
    state key but "error", the largest |value| per variant over ticks k ≡ 0 (mod every) and the
    last tick; nonfinite_state: per variant, whether any sampled state value was not finite."""

    def __init__(self, n: int, batch: int | None = None, *, every: int = 10) -> None:
        super().__init__(n, batch)
        self.every = max(1, int(every))
        self.raw = np.full((n, self.batch), np.nan)
        self.state_max: dict[str, np.ndarray] = {}
        self.nonfinite_state = np.zeros(self.batch, dtype=bool)

    def record(self, tick: int, reference: Any, measurement: Any, command: Any,
               controller_state: Mapping[str, Any], truth: Mapping[str, Any] | None) -> None:
        super().record(tick, reference, measurement, command, controller_state, truth)
        if tick % self.every != 0 and tick != self.n - 1:
            return
        b = self.batch
        for key, value in controller_state.items():
            if key == "error":  # an input of the law, bounded by the sensor; not a state
                continue
            a = np.abs(np.asarray(value, dtype=float)).reshape(b, -1) if np.size(value) else np.zeros((b, 1))
            finite = np.isfinite(a).all(axis=1)
            self.nonfinite_state |= ~finite
            m = np.where(finite, a.max(axis=1, initial=0.0), np.inf)
            self.state_max[key] = np.maximum(self.state_max.get(key, m), m)


class RecordingSafety(SafetyStage):
    """The loop's safety stage (clamp to the DAQ range), noting each raw command first."""

    def __init__(self, daq: DAQ, recorder: ArrayRecorder) -> None:
        super().__init__(daq.output_range)
        self._raw = recorder.raw

    def filter_command(self, tick: int, volts: npt.ArrayLike) -> float | np.ndarray:
        self._raw[tick] = volts
        return super().filter_command(tick, volts)


@dataclass
class BatchRun:
    """The arrays of one validation run over B variants (B = 1 for a single run).

    references: (n,) or (n, B) volts. final_weights: the controller's weights after the last
    update, (B, N), where it has them (AFIR), else None."""

    variants: list[Variant]
    period: float
    references: np.ndarray
    recorder: ArrayRecorder
    result: LoopResult
    final_weights: np.ndarray | None


def with_loop_delay(variants: Sequence[Variant], period: float) -> list[Any]:
    """Each variant's parameters with its loop delay (ticks of `period` s) added to amplifier.delay,
    the plant's one input delay (`plant.chain.DelayLine`)."""
    return [v.params if not v.loop_delay else
            v.params.with_values({"amplifier.delay": v.params.amplifier.delay + v.loop_delay * period})
            for v in variants]


def run_variants(variants: Sequence[Variant], controller_name: str, controller_config: Any,
                 references: np.ndarray, *, period: float, single: bool = False) -> BatchRun:
    """Run the variants through `run_loop` together (one BatchTwin, the controller's batched
    step) or, with single=True, the one variant on a `Twin` with a single-copy controller (the
    same numbers bit for bit). references: (n,) volts for every variant, or (n, B)."""
    variants = list(variants)
    refs = np.asarray(references, dtype=float)
    if single:
        if len(variants) != 1:
            raise ValueError(f"single=True runs one variant, got {len(variants)}")
        twin, batch = Twin(with_loop_delay(variants, period)[0], control_period=period), None
        refs = refs[:, 0] if refs.ndim == 2 else refs
    else:
        check_variant_layout(variants)
        twin, batch = BatchTwin(with_loop_delay(variants, period), control_period=period, nthread=1), len(variants)
        if refs.ndim == 2 and refs.shape[1] != batch:
            raise ValueError(f"references must be (n,) or (n, {batch}), got {refs.shape}")
    controller = make_controller(controller_name, controller_config, dt=period, batch=batch)
    rec = ArrayRecorder(refs.shape[0], batch)
    with TwinDAQ(twin, url="twin://validation", truth="angle") as daq:
        result = run_loop(controller, daq, daq.native_clock(period), refs,
                          safety=RecordingSafety(daq, rec), recorder=rec)
    weights = getattr(controller, "weights", None)
    final = None if weights is None else np.atleast_2d(np.asarray(weights, dtype=float))
    return BatchRun(variants, period, refs, rec, result, final)
