"""The `srarm-twin bench` rows of the live view: the loop's cost with a viewer connected and without.

  rows = benchmark_live(quick=True)    # live.without, live.viewer (µs/tick), live.ratio, live.behind_*

Both run the closed loop of `srarm-twin run --live` (AFIR on the twin, paced to the wall clock
at 1 kHz by WallPaced), interleaved repeat by repeat: once with a recorder that keeps nothing
(the loop still pays truth() and the controller state each tick, as with any recorder), once
with a LiveView at 50 Hz and one viewer (a websockets client in its own process) subscribed
to every channel. The loop's cost is its busy time per tick: the run's wall time less what
the clock slept. `behind`: ticks that began a whole period late (what a real-time clock
would have missed).
"""

from __future__ import annotations

import subprocess
import sys
import time
from typing import Any

import numpy as np

class _Nothing:
    def record(self, *args: Any) -> None:
        pass

    def stopped(self, *args: Any) -> None:
        pass


def _run(recorder: Any, duration: float) -> tuple[float, int]:
    """(busy s, ticks behind) of `duration` s of the thesis square wave (AFIR, thesis-square),
    paced to the wall clock."""
    from hardware import SafetyStage

    from srarm_twin.experiments.experiment import RunConfig, prepare
    from srarm_twin.experiments.loop import run_loop
    from srarm_twin.plant.daq import open_twin_daq
    from srarm_twin.live.pacing import WallPaced

    prep = prepare(RunConfig(scenario="square", params="thesis-square", duration=duration, seed=0, plots=False,
                             command_line="srarm-twin bench"))
    with open_twin_daq(prep.params, prep.period) as daq:
        clock = WallPaced(daq.native_clock(prep.period))
        result = run_loop(prep.controller, daq, clock, prep.references,
                          safety=SafetyStage(daq.output_range), recorder=recorder)
    if not result.completed:
        raise RuntimeError(f"bench run stopped early: {result.reason} ({result.detail})")
    return result.wall_time - clock.stats.slept_s, clock.stats.behind


def benchmark_live(*, quick: bool = False) -> list[dict[str, Any]]:
    """Busy µs per tick without and with a live view and a subscribed viewer; their ratio;
    ticks behind in each."""
    import io

    from srarm_twin.live.options import LiveOptions
    from srarm_twin.live.view import LiveView

    duration, repeats = (1.0, 2) if quick else (5.0, 3)
    ticks = round(duration * 1000)
    from srarm_twin.experiments.experiment import RunConfig, prepare
    from srarm_twin.plant.daq import open_twin_daq

    prep = prepare(RunConfig(scenario="square", params="thesis-square", plots=False, command_line="srarm-twin bench"))
    with open_twin_daq(prep.params, prep.period) as daq:
        view = LiveView(LiveOptions(port=0), period=1e-3, params=prep.params, state=prep.controller.state,
                        truth=daq.ground_truth(), stream=io.StringIO())
    viewer = subprocess.Popen([sys.executable, "-m", "benchmarks.live_client", view.url], stdout=subprocess.PIPE,
                              text=True)
    try:
        if viewer.stdout.readline().strip() != "connected":
            raise RuntimeError(f"the benchmark's viewer did not connect to {view.url}")
        deadline = time.monotonic() + 10.0
        while not view.report()["viewers"] and time.monotonic() < deadline:
            time.sleep(0.05)
        if not view.report()["viewers"]:
            raise RuntimeError("the benchmark's viewer never subscribed")
        busy: dict[str, list[float]] = {"without": [], "viewer": []}
        behind: dict[str, list[float]] = {"without": [], "viewer": []}
        for i in range(repeats):
            pair = [("without", _Nothing()), ("viewer", view)]
            for name, recorder in pair if i % 2 == 0 else pair[::-1]:
                seconds, late = _run(recorder, duration)
                busy[name].append(seconds / ticks * 1e6)
                behind[name].append(float(late))
    finally:
        view.close()
        report = view.report()
        try:
            received = int(viewer.communicate(timeout=30)[0].split()[-1])
        except (subprocess.TimeoutExpired, ValueError, IndexError):
            viewer.kill()
            received = -1
    run = f"square on thesis-square, {duration:g} s = {ticks} ticks at 1 kHz wall-paced, AFIR, {repeats} repeats"
    return [
        {"key": "live.without", "label": "paced loop, no live view: busy", "unit": "µs/tick",
         "values": busy["without"], "what": f"run_loop with a recorder that keeps nothing (truth() each tick); {run}"},
        {"key": "live.viewer", "label": "paced loop, live view + 1 viewer: busy", "unit": "µs/tick",
         "values": busy["viewer"],
         "what": f"LiveView at 50 Hz, one websockets viewer process on every channel; {report['frames']} frames, "
                 f"{report['published']} published, {report['dropped']} dropped, {received} messages received"},
        {"key": "live.ratio", "label": "  with the viewer / without", "unit": "×",
         "values": list(np.array(busy["viewer"]) / np.array(busy["without"])), "what": "repeat by repeat"},
        {"key": "live.behind_without", "label": "ticks a period behind, no live view", "unit": "ticks",
         "values": behind["without"], "what": f"WallPaced.stats.behind per run of {ticks} ticks"},
        {"key": "live.behind_viewer", "label": "ticks a period behind, live view + viewer", "unit": "ticks",
         "values": behind["viewer"], "what": f"WallPaced.stats.behind per run of {ticks} ticks"},
    ]
