"""Live view: a run's channels on a Foxglove WebSocket server while the run goes.

  live = LiveView(LiveOptions.parse("8765"), period=1e-3, params=params)   # listens now
  run_loop(controller, daq, WallPaced(clock), refs, recorder=Tee(log, live))
  live.close(); live.report()    # {"url", "rate_hz", "frames", "published", "dropped", "viewers", ...}

Channels and schemas are the log's (srarm_twin.runlog): /srarm/reference, /srarm/measurement,
/srarm/command, /srarm/controller, /srarm/twin, /srarm/transform(_true), /srarm/scene and
/srarm/event, JSON with the same JSON schemas, each message stamped k·period ns like the log's,
so foxglove/srarm-layout.json shows a live run as it shows a log. Only every `stride`-th tick
is published (rate_hz, 50 by default: what a browser draws); the scene once a second.

Off the hot path: on the loop thread, record() only compares the tick with the next one due
and, on a due tick, copies its numbers into a bounded queue (`QUEUE_FRAMES` frames). A
publisher thread takes them from there, encodes them and hands them to the foxglove-sdk
server (whose own threads do the sending). A frame that finds the queue full replaces
nothing and is dropped (counted in `dropped`): the loop never waits for the view. A viewer
that reads too slowly is the SDK's business: its server keeps at most `backlog` messages per
viewer and drops the oldest (the SDK does not say how many). Neither ever delays a tick or
touches the log.

Security: nothing listens unless a LiveView is made; it binds 127.0.0.1 unless a host is
named, and says so loudly when it listens beyond this machine. It is read-only: no client
publishing, no services, no parameters.

Twin runs are faster than real time; `WallPaced` holds each lockstep tick until its
wall-clock time, so a viewer sees the arm move at the speed it would on the bench. It never
skips a tick (the run is the same as without --live, bit for bit); ticks that come late are
counted in its stats.
"""

from __future__ import annotations

import argparse
import ipaddress
import math
import sys
import threading
import time
from array import array
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, TextIO

import numpy as np
import orjson

from hardware import Clock, ClockStats

from . import foxglove
from .runlog import (EVENT_SCHEMA, EVENT_TOPIC, SCENE_TOPIC, TOPICS, TRANSFORM_TOPIC, TRUE_TRANSFORM_TOPIC,
                     VOLTS_SCHEMA, controller_schema, truth_schema)

DEFAULT_PORT = 8765
DEFAULT_RATE = 50.0
#: frames the loop may queue ahead of the publisher before it drops them (~0.3 s at 50 Hz)
QUEUE_FRAMES = 16
_LOOPBACK_NAMES = ("localhost", "ip6-localhost")
_NUMPY = orjson.OPT_SERIALIZE_NUMPY


@dataclass(frozen=True)
class LiveOptions:
    """Where and how fast to publish. host: the address to bind (127.0.0.1: this machine only);
    port: TCP port (0: any free one); rate: frames per second, Hz; backlog: messages the
    server keeps per viewer before it drops that viewer's oldest."""

    host: str = "127.0.0.1"
    port: int = DEFAULT_PORT
    rate: float = DEFAULT_RATE
    backlog: int = 1024

    def __post_init__(self) -> None:
        if not (isinstance(self.port, int) and 0 <= self.port <= 65535):
            raise ValueError(f"live view port must be 0-65535, got {self.port!r}")
        if not (isinstance(self.rate, (int, float)) and math.isfinite(self.rate) and self.rate > 0):
            raise ValueError(f"live view rate must be > 0 Hz, got {self.rate!r}")
        if not (isinstance(self.backlog, int) and self.backlog >= 1):
            raise ValueError(f"live view backlog must be >= 1 message, got {self.backlog!r}")

    @classmethod
    def parse(cls, address: str, *, rate: float = DEFAULT_RATE, backlog: int = 1024) -> LiveOptions:
        """From "[HOST:]PORT" ("8765", "0.0.0.0:8765", "[::1]:8765"); ValueError when it is not one."""
        text = address.strip()
        host, sep, port = text.rpartition(":")
        host = host.strip("[]") if sep else "127.0.0.1"
        if not port.isdigit() or (sep and not host):
            raise ValueError(f"--live expects [HOST:]PORT (e.g. 8765 or 0.0.0.0:8765), got {address!r}")
        return cls(host=host, port=int(port), rate=rate, backlog=backlog)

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
def add_live_options(p: argparse.ArgumentParser) -> None:
    """--live [HOST:]PORT and --live-rate HZ, for the commands that run something."""
    g = p.add_argument_group("live view (Foxglove WebSocket; see foxglove/README.md)")
    g.add_argument("--live", metavar="[HOST:]PORT", type=_address,
                   help=f"publish the run live on ws://HOST:PORT (HOST default 127.0.0.1; e.g. {DEFAULT_PORT}); "
                        "twin runs then go at wall-clock pace")
    g.add_argument("--live-rate", type=float, default=DEFAULT_RATE, metavar="HZ",
                   help=f"frames per second published (default {DEFAULT_RATE:g})")


def _address(text: str) -> str:
    try:
        LiveOptions.parse(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def live_from_args(args: argparse.Namespace) -> LiveOptions | None:
    """The LiveOptions of --live/--live-rate; None without --live (nothing listens)."""
    if getattr(args, "live", None) is None:
        return None
    return LiveOptions.parse(args.live, rate=args.live_rate)


def live_summary_line(report: Mapping[str, Any]) -> str:
    """One line for the end of a run from LiveView.report() (summary.json's "live")."""
    line = (f"live view {report['url']}: {report['published']} of {report['frames']} frames published, "
            f"{report['dropped']} dropped, {report['viewers']} viewer(s)")
    behind = report.get("pacing", {}).get("behind")
    if behind:
        line += f"; {behind} tick(s) a period or more behind wall-clock time"
    return line + (f"; the publisher failed: {report['error']}" if report.get("error") else "")


# --------------------------------------------------------------------------- pacing
@dataclass
class PacingStats(ClockStats):
    """ClockStats of a WallPaced clock: missed stays 0 (no tick is skipped); lateness_ns: how
    long after its wall-clock time each tick began (0 when on time); behind: ticks that began a
    whole period or more late (ticks a real-time clock would have skipped)."""

    lateness_ns: array = field(default_factory=lambda: array("q"))
    behind: int = 0

    def to_dict(self) -> dict[str, float | int]:
        late = np.frombuffer(self.lateness_ns, dtype=np.int64) / 1e3 if self.lateness_ns else np.zeros(1)
        return {"ticks": self.ticks, "missed": self.missed, "behind": self.behind,
                "lateness_p50_us": float(np.percentile(late, 50)), "lateness_p99_us": float(np.percentile(late, 99)),
                "lateness_max_us": float(late.max())}


class WallPaced(Clock):
    """`inner`'s ticks (a lockstep twin's: each advances physics one period), each held until
    its wall-clock time t0 + k·period (time.monotonic_ns). Never skips a tick; one that comes
    late runs at once and is counted (stats.behind when a whole period late)."""

    def __init__(self, inner: Clock, *, now_ns: Any = time.monotonic_ns, sleep: Any = time.sleep) -> None:
        super().__init__(inner.period)
        self.inner = inner
        self.period_ns = round(inner.period * 1e9)
        self.now_ns, self.sleep = now_ns, sleep
        self.stats: PacingStats = PacingStats()
        self._t0 = 0

    @property
    def index(self) -> int:
        return self.inner.index

    def start(self) -> None:
        self.inner.start()
        self.stats = PacingStats()
        self._t0 = self.now_ns()

    def tick(self) -> int:
        k = self.inner.tick()
        deadline = self._t0 + k * self.period_ns
        now = self.now_ns()
        if now < deadline:
            self.sleep((deadline - now) / 1e9)
            late = 0
        else:
            late = now - deadline
            if late >= self.period_ns:
                self.stats.behind += 1
        self.stats.ticks += 1
        self.stats.lateness_ns.append(late)
        return k

    def stop(self) -> None:
        self.inner.stop()


def wall_clock_paced(clock: Clock) -> Clock:
    """clock at wall-clock pace: a lockstep twin clock wrapped in WallPaced; any other clock
    (a real-time or device clock) waits on time already and is returned as it is."""
    from .twin_daq import LockstepClock

    return WallPaced(clock) if isinstance(clock, LockstepClock) else clock


# --------------------------------------------------------------------------- the view
class _Listener:
    """The server's callbacks: only which viewers subscribed (read-only: nothing else is served)."""

    def __init__(self) -> None:
        self.viewers: set[int] = set()

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self.viewers.add(client.id)


def _copy(value: Any) -> Any:
    return value.copy() if isinstance(value, np.ndarray) else value


class LiveView:
    """A loop Recorder that publishes the run on a Foxglove WebSocket server (module docstring).

    options: where and how fast. period: the loop's tick period, s. params: the TwinParams of
    the run (the arm's geometry and the measured angle; None: the default arm). stream: where
    the "listening on" line goes. name: the server's name shown in Foxglove.
    Starts listening when made; close() (or the with block's end) stops it; harmless twice.
    """

    def __init__(self, options: LiveOptions, *, period: float, params: Any | None = None,
                 stream: TextIO | None = None, name: str = "srarm-twin") -> None:
        import foxglove as fox_sdk  # the SDK loads only where a live view is asked for

        self.options = options
        self.period = float(period)
        self.period_ns = round(self.period * 1e9)
        self.stride = max(1, round(1.0 / (options.rate * self.period)))
        self.scene_every = max(self.stride, round(1.0 / self.period))   # ticks between scene messages
        self.geometry = foxglove.ArmGeometry.from_params(params)
        self._sdk = fox_sdk
        self._context = fox_sdk.Context()
        self._listener = _Listener()
        self._server = fox_sdk.start_server(name=name, host=options.host, port=options.port, context=self._context,
                                            server_listener=self._listener, capabilities=[],
                                            message_backlog_size=options.backlog)
        self.port = self._server.port
        self.url = f"ws://{options.host if ':' not in options.host else f'[{options.host}]'}:{self.port}"
        stream = sys.stderr if stream is None else stream
        if not options.loopback:
            stream.write(f"!!! live view listening on {self.url} BEYOND THIS MACHINE: anyone who can reach "
                         "this address can watch the run (read-only). Use 127.0.0.1 to keep it local.\n")
        stream.write(f"live view: {self.url} at {1.0 / (self.period * self.stride):g} Hz "
                     "(Foxglove: Open connection > Foxglove WebSocket)\n")
        stream.flush()
        self._queue: deque[tuple] = deque()
        self._lock = threading.Lock()
        self._next = 0
        self.frames = self.dropped = self.published = 0
        self._channels: dict[str, Any] | None = None
        self._has_true = False
        self._next_scene = 0
        self._closed = False
        self._done = threading.Event()
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._publish_forever, name="srarm-live", daemon=True)
        self._thread.start()

    # -- Recorder (the loop thread) -------------------------------------------------------------
    def due(self, tick: int) -> bool:
        """Whether record() at this tick would publish a frame. Ticks that start again from a
        lower count (a second run on the same emulated device) start the decimation again."""
        if tick + self.stride < self._next:
            self._next = self._next_scene = 0
        return tick >= self._next

    def record(self, tick: int, reference: Any, measurement: Any, command: Any,
               controller_state: Mapping[str, Any], truth: Mapping[str, Any] | None) -> None:
        """One tick: nothing unless a frame is due; then copy its numbers into the queue (or drop it)."""
        if tick < self._next:
            return
        self._next = (tick // self.stride + 1) * self.stride
        frame = (tick, reference, measurement, command, {k: _copy(v) for k, v in controller_state.items()},
                 None if truth is None else {k: _copy(v) for k, v in truth.items()})
        with self._lock:
            self.frames += 1
            if len(self._queue) >= QUEUE_FRAMES:
                self.dropped += 1
            else:
                self._queue.append(frame)

    def stopped(self, tick: int, reason: str, detail: str) -> None:
        """The run ended at tick: 0 V on /srarm/command and the stop on /srarm/event, as the log has them."""
        with self._lock:
            self._queue.append(("stop", tick, reason, detail))

    # -- the publisher thread -------------------------------------------------------------------
    def _publish_forever(self) -> None:
        interval = self.period * self.stride
        try:
            while True:
                finished = self._done.wait(interval)
                with self._lock:
                    items = list(self._queue)
                    self._queue.clear()
                for item in items:
                    self._publish(item)
                if finished:
                    return
        except BaseException as exc:  # noqa: BLE001 - kept for report(); the run goes on
            self.error = exc

    def _open(self, frame: tuple) -> dict[str, Any]:
        """Advertise the channels the first frame has data for, with the log's schemas."""
        _, reference, measurement, command, state, truth = frame
        Channel = self._sdk.Channel
        ctx = self._context
        chans: dict[str, Any] = {}
        for topic, value in zip(TOPICS[:3], (reference, measurement, command)):
            if value is not None:
                chans[topic] = Channel(topic, schema=VOLTS_SCHEMA, context=ctx)
        if state:
            chans[TOPICS[3]] = Channel(TOPICS[3], schema=controller_schema(state), context=ctx)
        if truth:
            chans[TOPICS[4]] = Channel(TOPICS[4], schema=truth_schema(truth), context=ctx)
        chans[EVENT_TOPIC] = Channel(EVENT_TOPIC, schema=EVENT_SCHEMA, context=ctx)
        if np.ndim(measurement) == 0:
            tf = foxglove.frame_transform_schema()
            chans[TRANSFORM_TOPIC] = Channel(TRANSFORM_TOPIC, schema=tf, context=ctx)
            self._has_true = bool(truth) and np.ndim(truth.get("q", ())) == 0 and "q" in truth
            if self._has_true:
                chans[TRUE_TRANSFORM_TOPIC] = Channel(TRUE_TRANSFORM_TOPIC, schema=tf, context=ctx)
            chans[SCENE_TOPIC] = Channel(SCENE_TOPIC, schema=foxglove.scene_update_schema(), context=ctx)
        return chans

    def _log(self, topic: str, message: Any, t_ns: int) -> None:
        channel = self._channels.get(topic) if self._channels else None
        if channel is not None:
            channel.log(orjson.dumps(message, option=_NUMPY), log_time=t_ns)

    def _publish(self, item: tuple) -> None:
        if item[0] == "stop":
            _, tick, reason, detail = item
            t = tick * self.period_ns
            self._log(TOPICS[2], {"volts": 0.0}, t)
            self._log(EVENT_TOPIC, {"tick": tick, "kind": "stop", "reason": reason, "detail": detail}, t)
            return
        if self._channels is None:
            self._channels = self._open(item)
        tick, reference, measurement, command, state, truth = item
        t = tick * self.period_ns
        for topic, value in zip(TOPICS[:3], (reference, measurement, command)):
            if value is not None:
                self._log(topic, {"volts": value}, t)
        if state:
            self._log(TOPICS[3], state, t)
        if truth:
            self._log(TOPICS[4], truth, t)
        if TRANSFORM_TOPIC in self._channels:
            g = self.geometry
            q = float(g.angle(measurement))
            self._log(TRANSFORM_TOPIC, foxglove.frame_transform(t, "world", "link", g.hinge,
                                                                foxglove.quaternion_about_y(q)), t)
            if self._has_true:
                self._log(TRUE_TRANSFORM_TOPIC, foxglove.frame_transform(
                    t, "world", "link_true", g.hinge, foxglove.quaternion_about_y(float(truth["q"]))), t)
            if tick >= self._next_scene:
                self._log(SCENE_TOPIC, foxglove.arm_scene(t, g, truth=self._has_true), t)
                self._next_scene = (tick // self.scene_every + 1) * self.scene_every
        self.published += 1

    # -- lifecycle ------------------------------------------------------------------------------
    #: s the server stays up after the last message, so it reaches the viewers (the SDK has no flush)
    LINGER = 0.25

    def close(self) -> None:
        """Publish what is queued (the stop included), stop the publisher and, LINGER s later
        when a viewer is connected, the server; harmless twice."""
        if self._closed:
            return
        self._closed = True
        self._done.set()
        self._thread.join(timeout=5.0)
        if self._listener.viewers:
            time.sleep(self.LINGER)
        self._server.stop()

    def report(self) -> dict[str, Any]:
        """What the view did: frames due, published, dropped (the publisher was QUEUE_FRAMES
        behind), viewers that subscribed; the SDK drops a slow viewer's oldest messages itself
        and does not count them."""
        return {"url": self.url, "rate_hz": 1.0 / (self.period * self.stride), "stride": self.stride,
                "frames": self.frames, "published": self.published, "dropped": self.dropped,
                "viewers": len(self._listener.viewers), "backlog": self.options.backlog,
                "error": None if self.error is None else f"{type(self.error).__name__}: {self.error}"}

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
