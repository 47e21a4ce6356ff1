"""Live view: watch a run in Foxglove while it goes (`--live [HOST:]PORT`). view: the Recorder;
options: where it listens; pacing: twin runs at wall-clock pace. foxglove-sdk is imported only
when a LiveView is made."""

from srarm_twin.live.options import LiveOptions, add_live_options, live_from_args, live_summary_line
from srarm_twin.live.pacing import WallPaced, wall_clock_paced
from srarm_twin.live.view import QUEUE_FRAMES, LiveView

__all__ = ["QUEUE_FRAMES", "LiveOptions", "LiveView", "WallPaced", "add_live_options", "live_from_args",
           "live_summary_line", "wall_clock_paced"]
