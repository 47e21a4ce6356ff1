"""Choose lab-arm's unknowns by the thesis's chapter-6 results: a small grid through `srarm-twin thesis`'s checks.

    .venv/bin/python tools/calibrate_lab_arm.py                       # the grid below, a table on stdout
    .venv/bin/python tools/calibrate_lab_arm.py --ratio 131 --stall 0.87 --only lab-square

The thesis's text and figures are the only measurement of the real SR-ARM there is, so each
candidate bench runs the four chapter-6 experiments (srarm_twin.experiments.thesis.run_claims, i.e.
run_experiment and the report's own checks) and is scored by the headline numbers against
the thesis's statements. Fixed from the thesis: 30 cm link, 3200 rpm at the amplifier's full
output (10 V from the PCI-1711), ±10 V = ±π rad, 12-bit converters, 1 ms. Searched (all ASSUMED
in the preset): gear ratio r; stall torque at the link for 10 V (sets the winding resistance,
R = r·K·(10·G)/T); rotor inertia; link-side Coulomb friction; sensor noise. Each candidate
takes about half a minute of one core (four 100 s runs).
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys
import tempfile
from pathlib import Path

from srarm_twin.core.params import TwinParams, load_params
from srarm_twin.experiments.thesis import BENCH, EXPERIMENTS, run_claims

NO_LOAD_RPM = 3200.0  # thesis ch. 6: "a maximum speed of 3200 revolutions per minute"
GAIN = 1.2  # V/V: 10 V from the DAQ is the 12 V winding's rating (ASSUMED)


def candidate(ratio: float, stall: float, rotor: float, friction: float, noise: float,
              base: TwinParams | None = None) -> TwinParams:
    """A bench with gear `ratio`, `stall` N·m at the link for 10 V at the DAQ, rotor inertia
    kg·m², link-side Coulomb friction N·m and sensor noise V (rms); the winding's K from the
    no-load speed at the amplifier's 12 V, R from the stall torque."""
    base = base or load_params(BENCH)
    k = GAIN * 10.0 / (NO_LOAD_RPM * 2 * math.pi / 60)  # V·s/rad = N·m/A
    resistance = ratio * k * GAIN * 10.0 / stall
    return base.with_values({"gear.ratio": ratio, "motor.kt": k, "motor.ke": k, "motor.resistance": resistance,
                             "motor.rotor_inertia": rotor, "motor.viscous": 0.0, "joint.frictionloss": friction,
                             "amplifier.gain": GAIN, "amplifier.rail": GAIN * 10.0, "sensor.noise": noise})


def score(params: TwinParams, keys: list[str], work: Path) -> list[tuple[str, str, bool, float]]:
    """(experiment, figure, passed, headline value) of every chapter-6 claim for one bench."""
    path = work / "bench.toml"
    path.write_text(params.to_toml())
    rows = []
    for exp in EXPERIMENTS:
        if exp.preset != BENCH or exp.key not in keys:
            continue
        _, _, verdicts = run_claims(exp, out=work / exp.key, bench=str(path), plots=False)
        rows += [(exp.key, c.figure, v.ok, v.value) for c, v in zip(exp.claims, verdicts)]
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--ratio", type=float, nargs="+", default=[100.0, 131.0, 170.0], help="gear ratios r")
    p.add_argument("--stall", type=float, nargs="+", default=[0.7, 0.87, 1.05], help="N·m at the link for 10 V")
    p.add_argument("--rotor", type=float, nargs="+", default=[1e-6], help="rotor inertia, kg·m²")
    p.add_argument("--friction", type=float, nargs="+", default=[0.03], help="link-side Coulomb friction, N·m")
    p.add_argument("--noise", type=float, nargs="+", default=[0.002], help="sensor noise, V rms")
    p.add_argument("--only", action="append", default=None, help="experiment key (repeatable)")
    args = p.parse_args(argv)
    keys = args.only or [e.key for e in EXPERIMENTS if e.preset == BENCH]
    with tempfile.TemporaryDirectory(prefix="lab-arm-cal-") as tmp:
        for ratio, stall, rotor, friction, noise in itertools.product(args.ratio, args.stall, args.rotor,
                                                                     args.friction, args.noise):
            rows = score(candidate(ratio, stall, rotor, friction, noise), keys, Path(tmp))
            passed = sum(ok for *_, ok, _ in rows)
            cells = "  ".join(f"{key.removeprefix('lab-')}/{fig}={value:.4g}{'' if ok else '!'}"
                              for key, fig, ok, value in rows)
            print(f"r={ratio:g} stall={stall:g} N·m rotor={rotor:g} F={friction:g} noise={noise:g}: "
                  f"{passed}/{len(rows)}  {cells}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
