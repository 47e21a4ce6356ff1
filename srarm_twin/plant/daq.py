"""The twin behind the DAQ and clock seams (`twin://PRESET` opens one: `srarm_twin.experiments.twin_url`).

  daq = open_daq("twin://lab-arm")          # or twin:///path/to/params.toml
  clock = daq.native_clock(1e-3)            # lockstep: each tick advances physics one period

Volts at the seam, through the twin's chain. No wall time: the lockstep clock's tick is the physics step.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import numpy.typing as npt

from hardware import Clock, DAQ, StepClock, VoltageRange

from srarm_twin.core.params import TwinParams, load_params
from srarm_twin.plant.twin import BatchTwin, Twin


class TwinDAQ(DAQ):
    """A DAQ whose bench is a `Twin` (or a `BatchTwin`: then volts are (B,) arrays). truth: "full"
    (ground_truth is `twin.truth()`) or "angle" ({"q": link angle, rad}: no forward dynamics)."""

    def __init__(self, twin: Twin | BatchTwin, *, url: str = "twin://", truth: str = "full") -> None:
        if truth not in ("full", "angle"):
            raise ValueError(f"truth must be 'full' or 'angle', got {truth!r}")
        self.twin = twin
        self.url = url
        self._angle_only = truth == "angle"
        daq = twin.params.daq if isinstance(twin, Twin) else twin.variants[0].daq
        self.input_range = VoltageRange(-daq.adc_full_scale, daq.adc_full_scale)
        self.output_range = VoltageRange(-daq.dac_full_scale, daq.dac_full_scale)

    def _read(self) -> float | np.ndarray:
        return self.twin.measure()

    def _write(self, volts: npt.ArrayLike) -> None:
        self.twin.apply_command(volts)

    def ground_truth(self) -> Mapping[str, float | np.ndarray]:
        return {"q": self.twin.angle} if self._angle_only else self.twin.truth()

    def native_clock(self, period: float) -> Clock:
        return LockstepClock(self.twin, period)

    def compiled_ticks(self, controller: object, clock: Clock, safety: object, recorder: object,
                       feeds: object) -> object | None:
        """The run's ticks in compiled chunks (`plant.fused.FusedTicks`), or None where they do not cover it."""
        from srarm_twin.plant.fused import fused_ticks  # numba: imported for twin runs only

        return fused_ticks(controller, self, clock, safety, recorder, feeds)

    def metadata(self) -> Mapping[str, object]:
        meta = dict(super().metadata())
        if isinstance(self.twin, Twin):
            meta["preset"] = self.twin.params.name
        return meta


class LockstepClock(StepClock):
    """Each tick advances the twin's physics by exactly one period; never misses."""

    def __init__(self, twin: Twin | BatchTwin, period: float) -> None:
        super().__init__(period)
        if abs(twin.control_period - self.period) > 1e-12 * self.period:
            raise ValueError(f"lockstep clock period ({self.period:g} s) must equal the twin's control period "
                             f"({twin.control_period:g} s)")
        self.twin = twin

    def tick(self) -> int:
        self.twin.advance()
        return super().tick()


def open_twin_daq(params: TwinParams | str, period: float) -> TwinDAQ:
    """A TwinDAQ of params (or a preset name / TOML path) with its control period set."""
    params = load_params(params) if isinstance(params, str) else params
    return TwinDAQ(Twin(params, control_period=period), url=f"twin://{params.name}")
