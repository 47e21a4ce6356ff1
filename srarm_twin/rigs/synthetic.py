"""The synthetic rig of issue 18, made by the twin: recordings of a rig whose truth is known.

  python -m srarm_twin.rigs.synthetic runs/synthetic-rig   # its four recordings as CSV files
  srarm-twin calibrate examples/campaigns/synthetic-rig.campaign.toml --out runs/rig.toml

The rig: examples/rigs/pwm-encoder-rig.toml as built (TRUE), firmware
examples/controllers/rig_firmware.py at 200 Hz. Rows per 5 ms tick: t_ms, setpoint deg,
encoder angle deg (offset, noise, 5 decimals), duty in counts of ±255, excitation in duty
counts; examples/mappings/synthetic_rig.toml maps them."""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from srarm_twin.core.params import TwinParams, load_params

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"   # the repository's: the rig file, its firmware
RIG = EXAMPLES / "rigs" / "pwm-encoder-rig.toml"
FIRMWARE = f"{EXAMPLES / 'controllers' / 'rig_firmware.py'}:RigFirmware"
MAPPING = EXAMPLES / "mappings" / "synthetic_rig.toml"   # the logs' columns
PERIOD = 0.005        # s, the firmware's tick (200 Hz)
DUTY_VOLTS = 10.0 / 255   # V at the DAQ seam per duty count (±255 = ±10 V = ±100 % duty)

#: the rig as built: RIG's catalogue values 15-40 % off, plus the encoder's offset (0.05 rad from
#: the hanging rest) and noise (0.16 mrad); amplifier.bridge_resistance stays the datasheet's
TRUE = {"link.tip_mass": 0.028, "joint.frictionloss": 0.026, "motor.rotor_inertia": 3.6e-6,
        "amplifier.duty_dead_zone": 0.04, "sensor.offset": 0.05 * 10 / math.pi, "sensor.noise": 0.0005}
#: what a campaign fits, with its box (the start is RIG's own values, sensor.offset 0)
FIT = ("link.tip_mass=0.005:0.1,joint.frictionloss=0.002:0.1,motor.rotor_inertia=5e-7:2e-5,"
       "amplifier.duty_dead_zone=0:0.1,sensor.offset=-0.5:0.5")
#: the recordings: name -> (kind, seed); the first of each kind is fitted, the others held out
RUNS = {"closed_steps": ("closed", 1), "open_chirp": ("open", 2), "closed_held": ("closed", 3),
        "open_held": ("open", 4)}
DURATION = 5.0        # s per recording
STEP_RANGE = 1.2      # rad: closed runs step to random angles within ±STEP_RANGE every 0.5 s
EXCITATION = ((1.6, 0.4), (1.0, 1.1), (0.8, 3.0))   # open runs: (V, Hz) of each sine


def start_params() -> TwinParams:
    """The rig as its catalogue values say (RIG): the calibration's start."""
    return load_params(RIG)


def true_params(seed: int = 0) -> TwinParams:
    """The rig as built (TRUE), its noise drawn from seed."""
    return start_params().with_values({**TRUE, "sensor.seed": seed})


#: the firmware's fields (V, rad); gravity (0.51 V at 90°) from RIG's catalogue values, not the truth
FIRMWARE_CONFIG = {
    "closed": {"kp": 20.0, "ki": 10.0, "kd": 0.5, "gravity": 0.51, "friction": 0.3},
    "open": {"kp": 0.0, "ki": 0.0, "kd": 0.0, "gravity": 0.51, "friction": 0.0},
}


def drive(kind: str, seed: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(reference rad, excitation V), each (n,): closed runs step the reference every 0.5 s to
    a random angle within ±STEP_RANGE rad; open runs hold it at 0 and excite with three sines
    (0.4-3 Hz, random phases, about ±1.5 V)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * PERIOD
    if kind == "closed":
        hold = int(round(0.5 / PERIOD))
        levels = np.concatenate([[0.0], rng.uniform(-STEP_RANGE, STEP_RANGE, n // hold + 1)])
        return np.repeat(levels, hold)[:n], np.zeros(n)
    phases = rng.uniform(0, 2 * math.pi, len(EXCITATION))
    exc = sum(a * np.sin(2 * math.pi * f * t + ph) for (a, f), ph in zip(EXCITATION, phases))
    return np.zeros(n), exc


def record(kind: str, seed: int, duration: float = DURATION, params: TwinParams | None = None) -> dict[str, np.ndarray]:
    """One run of the firmware on the rig (params: default true_params(seed)), as the rig logs
    it: columns t_ms, setpoint_deg, angle_deg, duty, excitation (module docstring), each (n,)."""
    from controllers import make_controller

    from srarm_twin.fit.playback import rerun

    p = params or true_params(seed)
    n = int(round(duration / PERIOD))
    ref, exc = drive(kind, seed, n)
    cfg = FIRMWARE_CONFIG[kind]
    vpr = p.sensor.volts_per_rad
    # the arm starts at rest hanging down (q = 0), where the encoder reads its offset
    res = rerun([p], ref, period=PERIOD, q0=p.sensor.offset / vpr, inputs={"excitation": exc},
                controller=lambda b: make_controller(FIRMWARE, cfg, dt=PERIOD, batch=b))
    deg = 180.0 / math.pi
    return {"t_ms": res.time * 1e3, "setpoint_deg": ref * deg, "angle_deg": res.measurement[0] / vpr * deg,
            "duty": res.command[0] / DUTY_VOLTS, "excitation": exc / DUTY_VOLTS}


def write_rig(folder: str | Path, runs: Mapping[str, tuple[str, int]] = RUNS, **kwargs: Any) -> list[Path]:
    """Every run of `runs` recorded (record's kwargs) as folder/NAME.csv (a header row, 5 decimals); the paths."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for name, (kind, seed) in runs.items():
        columns = record(kind, seed, **kwargs)
        np.savetxt(folder / f"{name}.csv", np.column_stack(list(columns.values())), fmt="%.5f", delimiter=",",
                   header=",".join(columns), comments="")
    return [folder / f"{name}.csv" for name in runs]


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m srarm_twin.rigs.synthetic FOLDER", file=sys.stderr)
        return 2
    for path in write_rig(args[0]):
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
