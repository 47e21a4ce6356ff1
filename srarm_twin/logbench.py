"""How much logging slows a twin run: the same run with and without the MCAP logger.

  result = logging_overhead(duration=20.0)        # {"bare_s", "logged_s", "ratio", ...}
  python -m srarm_twin.logbench --duration 20     # prints the table

Each repeat runs the same scenario on the same preset three ways in this process: no
recorder (bare), a recorder that does nothing (the loop's own cost of handing the tick to
a recorder: controller.state and the twin's ground truth), and the RunLogger in each writer
mode asked for. Times are the minimum over repeats of the loop's wall time plus closing the
log (so the writer's last chunk and summary count); ratio = logged / bare.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any


class _NullRecorder:
    def record(self, *args: Any) -> None:
        pass

    def stopped(self, *args: Any) -> None:
        pass


def _one(scenario: str, duration: float, recorder_factory) -> tuple[float, float]:
    from .experiment import RunConfig, prepare
    from .loop import run_loop
    from .twin_daq import open_twin_daq

    prep = prepare(RunConfig(scenario=scenario, duration=duration, plots=False, command_line="logbench"))
    with open_twin_daq(prep.params, prep.period) as daq:
        clock = daq.native_clock(prep.period)
        start, cpu = time.perf_counter(), time.thread_time()
        recorder = recorder_factory(prep)
        try:
            run_loop(prep.controller, daq, clock, prep.references, recorder=recorder)
        finally:
            if hasattr(recorder, "close"):
                recorder.close()
        return time.perf_counter() - start, time.thread_time() - cpu


def logging_overhead(*, scenario: str = "square", duration: float = 10.0, repeats: int = 3,
                     modes: Sequence[str] = ("process", "thread", "inline")) -> dict[str, Any]:
    """Times (s) of the same twin run bare, with a null recorder and logged per writer mode.

    Returns {"bare_s", "null_s", "null_ratio", "logged_s": {mode: s}, "ratio": {mode: logged/bare},
    "cpu": {case: s}, "cpu_ratio": {case: cpu/bare cpu}, "ticks", "scenario", "duration"}: wall
    times, and the CPU time of the loop's own thread (what a hardware loop feels: in "process"
    mode the encoding runs on another core; on a loaded machine wall ratios mislead).
    """
    from .runlog import RunLogger

    best: dict[str, float] = {}
    cpu: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="srarm-logbench-") as tmp:
        def logger(mode: str):
            return lambda prep: RunLogger(Path(tmp) / f"{mode}.mcap", period=prep.period, params=prep.params,
                                          writer=mode)

        for _ in range(repeats):
            cases = {"bare": lambda prep: None, "null": lambda prep: _NullRecorder()}
            cases.update({m: logger(m) for m in modes})
            for name, factory in cases.items():
                elapsed, used = _one(scenario, duration, factory)
                best[name] = min(best.get(name, float("inf")), elapsed)
                cpu[name] = min(cpu.get(name, float("inf")), used)
    bare = best.pop("bare")
    null = best.pop("null")
    return {"scenario": scenario, "duration": duration, "ticks": round(duration * 1000), "bare_s": bare,
            "null_s": null, "null_ratio": null / bare, "logged_s": best,
            "ratio": {m: t / bare for m, t in best.items()},
            "cpu": cpu, "cpu_ratio": {m: t / cpu["bare"] for m, t in cpu.items()}}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m srarm_twin.logbench", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", default="square", help="scenario to run (default: square)")
    p.add_argument("--duration", type=float, default=10.0, help="simulated seconds per run (default: 10)")
    p.add_argument("--repeats", type=int, default=3, help="repeats; the minimum counts (default: 3)")
    p.add_argument("--modes", default="process,thread,inline", help="writer modes, comma separated")
    args = p.parse_args(argv)
    r = logging_overhead(scenario=args.scenario, duration=args.duration, repeats=args.repeats,
                         modes=[m.strip() for m in args.modes.split(",") if m.strip()])
    print(f"{r['scenario']}, {r['duration']:g} s simulated, best of {args.repeats}"
          " (wall; and CPU of the loop's thread):")
    c, cr = r["cpu"], r["cpu_ratio"]
    print(f"  bare loop             {r['bare_s']:.3f} s             cpu {c['bare']:.3f} s")
    print(f"  null recorder         {r['null_s']:.3f} s  ratio {r['null_ratio']:.2f}  cpu {c['null']:.3f} s"
          f"  ratio {cr['null']:.2f}  (the loop's hand-off: controller.state, ground truth)")
    for mode, t in r["logged_s"].items():
        print(f"  RunLogger {mode:<8}    {t:.3f} s  ratio {r['ratio'][mode]:.2f}  cpu {c[mode]:.3f} s"
              f"  ratio {cr[mode]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
