"""A bench to practise on without hardware: `twin://mystery`, lab-arm with undisclosed parameters.

  hw run --daq twin://mystery --preset lab-arm ...      # (?seed=N: another mystery arm)
  true = mystery_params(seed=0)                          # what a test compares a calibration with

lab-arm with MYSTERY_NAMES moved by half to all of their validation spread, drawn from
`seed`. No ground truth, no preset in its metadata."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

from srarm_twin.core.params import TwinParams, load_params
from srarm_twin.plant.twin import Twin
from srarm_twin.plant.daq import TwinDAQ

MYSTERY_BASE = "lab-arm"
"""The preset a mystery arm is drawn around (the twin a user starts from)."""

MYSTERY_NAMES = ("amplifier.gain", "joint.frictionloss")
"""The parameters a mystery arm differs in: the ones the README's bench day calibrates, and a
step on lab-arm identifies (its bearing damping, 1e-3 N·m·s/rad against 0.7 N·m of Coulomb
friction, does not show in any run; nor, without a current measurement, does the motor's
resistance apart from the amplifier gain)."""


def mystery_values(seed: int = 0, base: TwinParams | None = None) -> dict[str, float]:
    """The mystery arm's values of MYSTERY_NAMES, by dotted name (the fields' units): base·(1 ± d),
    d uniform in [w/2, w], w the name's relative validation spread, from default_rng([seed, 7])."""
    from srarm_twin.validate.spreads import default_spreads

    base = load_params(MYSTERY_BASE) if base is None else base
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


def mystery_params(seed: int = 0, base: TwinParams | None = None) -> TwinParams:
    """The mystery arm: base (default: the lab-arm preset) with `mystery_values(seed)`, named "mystery"
    and without its description and sources (they would describe the preset, not this arm)."""
    base = load_params(MYSTERY_BASE) if base is None else base
    arm = base.with_values(mystery_values(seed, base))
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
