"""Live view: watch a run in Foxglove while it goes (`--live [HOST:]PORT`).

  live = LiveView(LiveOptions.parse("8765"), period=1e-3, params=params)   # ws://127.0.0.1:8765
  run_loop(controller, daq, wall_clock_paced(clock), refs, recorder=Tee(log, live))
  live.close(); live.report()

view: the Recorder; options: where it listens; pacing: twin runs at wall-clock pace.
foxglove-sdk is imported only when a LiveView is made."""

from srarm_twin.live.options import (DEFAULT_PORT, DEFAULT_RATE, LiveOptions, add_live_options, live_from_args,
                      live_summary_line)
from srarm_twin.live.pacing import PacingStats, WallPaced, wall_clock_paced
from srarm_twin.live.view import QUEUE_FRAMES, LiveView

__all__ = ["DEFAULT_PORT", "DEFAULT_RATE", "QUEUE_FRAMES", "LiveOptions", "LiveView", "PacingStats", "WallPaced",
           "add_live_options", "live_from_args", "live_summary_line", "wall_clock_paced"]
