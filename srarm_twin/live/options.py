"""Where a live view listens and how fast it publishes; the --live options of the CLI.

  opts = LiveOptions.parse("0.0.0.0:8765", rate=50.0)   # [HOST:]PORT; HOST defaults to 127.0.0.1
  opts.loopback                                          # False: reachable beyond this machine
"""

from __future__ import annotations

import argparse
import dataclasses
import ipaddress
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

DEFAULT_PORT = 8765
DEFAULT_RATE = 50.0
_LOOPBACK_NAMES = ("localhost", "ip6-localhost")


@dataclass(frozen=True)
class LiveOptions:
    """Where and how fast to publish. host: bind address (127.0.0.1: this machine only); port: TCP
    (0: any free); rate: frames/s, Hz; stop: a viewer may stop the run (0 V) with the parameter
    "srarm.stop" (default: read-only)."""

    host: str = "127.0.0.1"
    port: int = DEFAULT_PORT
    rate: float = DEFAULT_RATE
    stop: bool = False

    def __post_init__(self) -> None:
        if not (isinstance(self.port, int) and 0 <= self.port <= 65535):
            raise ValueError(f"live view port must be 0-65535, got {self.port!r}")
        if not (isinstance(self.rate, (int, float)) and math.isfinite(self.rate) and self.rate > 0):
            raise ValueError(f"live view rate must be > 0 Hz, got {self.rate!r}")

    @classmethod
    def parse(cls, address: str) -> LiveOptions:
        """From "[HOST:]PORT" ("8765", "0.0.0.0:8765", "[::1]:8765"); ValueError when it is not one."""
        text = address.strip()
        host, sep, port = text.rpartition(":")
        host = host.strip("[]") if sep else "127.0.0.1"
        if not port.isdigit() or (sep and not host):
            raise ValueError(f"--live expects [HOST:]PORT (e.g. 8765 or 0.0.0.0:8765), got {address!r}")
        return cls(host=host, port=int(port))

    @property
    def loopback(self) -> bool:
        """True when only this machine can connect."""
        if self.host.lower() in _LOOPBACK_NAMES:
            return True
        try:
            return ipaddress.ip_address(self.host).is_loopback
        except ValueError:  # a host name: it may resolve to anything
            return False


# --------------------------------------------------------------------------- CLI
def add_live_options(p: argparse.ArgumentParser, *, stop: bool = True) -> None:
    """--live [HOST:]PORT, --live-rate HZ and (stop: for commands that run the loop) --live-stop."""
    g = p.add_argument_group("live view (Foxglove WebSocket; see foxglove/README.md)")
    g.add_argument("--live", metavar="[HOST:]PORT", type=_address,
                   help=f"publish the run live on ws://HOST:PORT (HOST default 127.0.0.1; e.g. {DEFAULT_PORT}); "
                        "twin runs then go at wall-clock pace")
    g.add_argument("--live-rate", type=float, default=DEFAULT_RATE, metavar="HZ",
                   help=f"frames per second published (default {DEFAULT_RATE:g})")
    if stop:
        g.add_argument("--live-stop", action="store_true",
                       help="let a viewer stop the run (0 V, as Ctrl-C) by setting the parameter srarm.stop "
                            "to true (default: the view is read-only)")


def _address(text: str) -> LiveOptions:
    try:
        return LiveOptions.parse(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def live_from_args(args: argparse.Namespace) -> LiveOptions | None:
    """The LiveOptions of --live/--live-rate/--live-stop; None without --live (nothing listens)."""
    stop = getattr(args, "live_stop", False)   # emulate's view is read-only
    return None if args.live is None else dataclasses.replace(args.live, rate=args.live_rate, stop=stop)


def live_summary_line(report: Mapping[str, Any]) -> str:
    """One line for the end of a run from LiveView.report() (summary.json's "live")."""
    line = (f"live view {report['url']}: {report['published']} of {report['frames']} frames published, "
            f"{report['dropped']} dropped, {report['viewers']} viewer(s)")
    if report.get("stuck_viewer"):
        line += "; a viewer stopped reading (the server dropped its oldest messages)"
    behind = report.get("pacing", {}).get("behind")
    if behind:
        line += f"; {behind} tick(s) a period or more behind wall-clock time"
    return line + (f"; the publisher failed: {report['error']}" if report.get("error") else "")
