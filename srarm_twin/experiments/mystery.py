"""A bench to practise on without hardware: `twin://mystery`, lab-arm with undisclosed parameters.

  hw run --daq twin://mystery --preset lab-arm ...      # (?seed=N: another mystery arm)
  true = mystery_params(seed=0)                          # what a test compares a calibration with
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

from srarm_twin.core.params import TwinParams, load_params
from srarm_twin.plant.twin import Twin
from srarm_twin.plant.daq import TwinDAQ

MYSTERY_BASE = "lab-arm"   # the preset a mystery arm is drawn around (the twin a user starts from)
#: The parameters a mystery arm differs in: those the README's bench day calibrates, which a step identifies.
MYSTERY_NAMES = ("amplifier.gain", "joint.frictionloss")


def mystery_values(seed: int = 0) -> dict[str, float]:
    """The mystery arm's values of MYSTERY_NAMES, by dotted name (the fields' units): lab-arm's·(1 ± d),
    d uniform in [w/2, w], w the name's relative validation spread, from default_rng([seed, 7])."""
    from srarm_twin.validate.spreads import default_spreads

    base = load_params(MYSTERY_BASE)
    spreads = default_spreads()
    rng = np.random.default_rng([int(seed), 7])
    out: dict[str, float] = {}
    for name in MYSTERY_NAMES:
        spread = spreads[name]
        if spread.kind != "relative":
            raise ValueError(f"a mystery parameter needs a relative validation spread; {name} has {spread.kind!r}")
        sign = 1.0 if rng.random() < 0.5 else -1.0
        d = rng.uniform(0.5, 1.0) * spread.width
        out[name] = float(base.value(name)) * (1.0 + sign * d)
    return out


def mystery_params(seed: int = 0) -> TwinParams:
    """The mystery arm: lab-arm with `mystery_values(seed)`, named "mystery", no description or sources."""
    arm = load_params(MYSTERY_BASE).with_values(mystery_values(seed))
    return dataclasses.replace(arm, name="mystery", description="", sources={})


class MysteryDAQ(TwinDAQ):
    """A TwinDAQ that tells no more than a bench: no ground truth, no preset in its metadata."""

    def ground_truth(self) -> None:
        return None

    def metadata(self) -> Mapping[str, object]:
        return {"url": self.url, "type": type(self).__name__}


def open_mystery_daq(seed: int, period: float) -> MysteryDAQ:
    """The `twin://mystery[?seed=N]` DAQ: `mystery_params(seed)` at control period `period` (s)."""
    url = "twin://mystery" + (f"?seed={seed}" if seed else "")
    return MysteryDAQ(Twin(mystery_params(seed), control_period=period), url=url)
