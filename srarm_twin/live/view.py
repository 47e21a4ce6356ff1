"""The live view: a loop Recorder publishing the run on a foxglove-sdk WebSocket server, with the
log's channels and schemas, every `stride`-th tick (options.rate) and the scene once a second.

  with LiveView(LiveOptions(port=8765), period=1e-3, params=params) as live:   # listens now
      run_loop(controller, daq, clock, refs, recorder=Tee(log, live))
  live.report()    # {"url", "rate_hz", "frames", "published", "dropped", "viewers", ...}
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from contextlib import AbstractContextManager
from typing import Any, TextIO

import numpy as np
import orjson

from srarm_twin.logs import foxglove
from srarm_twin.logs.runlog import (EVENT_SCHEMA, EVENT_TOPIC, SCENE_TOPIC, TOPICS, TRANSFORM_TOPIC,
                                    TRUE_TRANSFORM_TOPIC, VOLTS_SCHEMA, controller_schema, truth_schema)
from srarm_twin.live.options import LiveOptions

#: frames the loop may queue ahead of the publisher before it drops them (~0.3 s at 50 Hz)
QUEUE_FRAMES = 16

#: messages the server keeps per viewer before it drops that viewer's oldest
BACKLOG = 1024

#: the one parameter a viewer may set, and only with LiveOptions.stop: true requests a safe stop
STOP_PARAMETER = "srarm.stop"


def _listener(sdk: Any, *, stop: bool, running: Callable[[], bool]) -> Any:
    """The server's callbacks: which viewers subscribed; with stop, STOP_PARAMETER set true while
    running() raises SIGINT in this process (the Ctrl-C stop, 0 V), once per run."""

    class Listener(sdk.websocket.ServerListener):
        def __init__(self) -> None:
            self.viewers: set[int] = set()
            self.stop_requests: list[int] = []   # ids of the viewers that asked

        def on_subscribe(self, client: Any, channel: Any) -> None:
            self.viewers.add(client.id)

        def on_get_parameters(self, client: Any, param_names: list[str], request_id: str | None = None) -> list:
            return [sdk.Parameter(STOP_PARAMETER, value=bool(self.stop_requests))] if stop else []

        def on_set_parameters(self, client: Any, parameters: list, request_id: str | None = None) -> list:
            if not stop:
                return []
            if any(p.name == STOP_PARAMETER and p.get_value() is True for p in parameters) and running():
                if not self.stop_requests:
                    os.kill(os.getpid(), signal.SIGINT)
                self.stop_requests.append(client.id)
            return [sdk.Parameter(STOP_PARAMETER, value=bool(self.stop_requests))]

    return Listener()


def _copy(value: Any) -> Any:
    return value.copy() if isinstance(value, np.ndarray) else value


class LiveView(AbstractContextManager):
    """A loop Recorder that publishes the run on a Foxglove WebSocket server; listens when made.

    options: where and how fast. period: tick period, s. params: the run's TwinParams (None: the
    default arm). reference: False: no /srarm/reference. state, truth: a controller state and a
    ground truth like the run's (None: no /srarm/controller; no /srarm/twin, /srarm/transform_true).
    stream: the "listening on" line. close() stops it; harmless twice."""

    def __init__(self, options: LiveOptions, *, period: float, params: Any | None = None, reference: bool = True,
                 state: Mapping[str, Any] | None = None, truth: Mapping[str, Any] | None = None,
                 stream: TextIO | None = None) -> None:
        import foxglove as fox_sdk  # the SDK loads only where a live view is asked for

        self.options = options
        self.period = float(period)
        self.period_ns = round(self.period * 1e9)
        self.stride = max(1, round(1.0 / (options.rate * self.period)))
        self.scene_every = max(self.stride, round(1.0 / self.period))   # ticks between scene messages
        self.geometry = foxglove.ArmGeometry.from_params(params)
        self._sdk = fox_sdk
        self._context = fox_sdk.Context()
        self._has_true = bool(truth) and "q" in truth and np.ndim(truth["q"]) == 0
        self._channels = self._open(reference, state, truth)
        self._running = False   # between a run's first record() and its stopped()
        self._listener = _listener(fox_sdk, stop=options.stop, running=lambda: self._running)
        try:
            self._server = fox_sdk.start_server(
                name="srarm-twin", host=options.host, port=options.port, context=self._context,
                server_listener=self._listener, capabilities=[fox_sdk.Capability.Parameters] if options.stop else [],
                message_backlog_size=BACKLOG)
        except RuntimeError as exc:  # the SDK's FoxgloveError: port in use, no such address, ...
            raise OSError(f"live view: cannot listen on {options.host}:{options.port} ({exc}); "
                          "choose another --live port (0: any free one)") from None
        self.port = self._server.port
        self.url = f"ws://{options.host if ':' not in options.host else f'[{options.host}]'}:{self.port}"
        stream = sys.stderr if stream is None else stream
        if not options.loopback:
            stream.write(f"!!! live view listening on {self.url} BEYOND THIS MACHINE: anyone who can reach "
                         "this address can watch the run" + (" and stop it" if options.stop else " (read-only)")
                         + ". Use 127.0.0.1 to keep it local.\n")
        stream.write(f"live view: {self.url} at {1.0 / (self.period * self.stride):g} Hz "
                     "(Foxglove: Open connection > Foxglove WebSocket)"
                     + (f"; a viewer may stop the run (parameter {STOP_PARAMETER} = true)" if options.stop else "")
                     + "\n")
        stream.flush()
        self._queue: deque[tuple] = deque()
        self._lock = threading.Lock()
        self._next = self._next_scene = 0   # the next ticks due a frame, a scene
        self.frames = self.dropped = self.published = 0
        self._closed = self.stuck_viewer = False
        self._done = threading.Event()
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._publish_forever, name="srarm-live", daemon=True)
        self._thread.start()

    # -- Recorder (the loop thread) -------------------------------------------------------------
    def due(self, tick: int) -> bool:
        """Whether record() at this tick would publish; a tick count that starts again restarts the decimation."""
        if tick + self.stride < self._next:
            self._next = self._next_scene = 0
        return tick >= self._next

    def record(self, tick: int, reference: Any, measurement: Any, command: Any,
               controller_state: Mapping[str, Any], truth: Mapping[str, Any] | None) -> None:
        """One tick: nothing unless a frame is due; then copy its numbers into the queue (or drop it)."""
        if tick < self._next:
            return
        self._running = True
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
        """The run ended at tick: 0 V on /srarm/command and the stop on /srarm/event; next run starts at 0."""
        self._running = False
        with self._lock:
            self._queue.append(("stop", tick, reason, detail))
        self._next = self._next_scene = 0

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

    def _open(self, reference: bool, state: Mapping[str, Any] | None,
              truth: Mapping[str, Any] | None) -> dict[str, Any]:
        """The channels, with the log's schemas (single-copy runs: scalar volts)."""
        tf = foxglove.frame_transform_schema()
        schemas = {topic: VOLTS_SCHEMA for topic in TOPICS[0 if reference else 1:3]}
        if state:
            schemas[TOPICS[3]] = controller_schema(state)
        if truth:
            schemas[TOPICS[4]] = truth_schema(truth)
        schemas.update({EVENT_TOPIC: EVENT_SCHEMA, TRANSFORM_TOPIC: tf, SCENE_TOPIC: foxglove.scene_update_schema()})
        if self._has_true:
            schemas[TRUE_TRANSFORM_TOPIC] = tf
        return {topic: self._sdk.Channel(topic, schema=s, context=self._context) for topic, s in schemas.items()}

    def _log(self, topic: str, message: Any, t_ns: int) -> None:
        channel = self._channels.get(topic)
        if channel is not None:
            channel.log(orjson.dumps(message, option=orjson.OPT_SERIALIZE_NUMPY), log_time=t_ns)

    def _publish(self, item: tuple) -> None:
        if item[0] == "stop":
            _, tick, reason, detail = item
            t = tick * self.period_ns
            self._log(TOPICS[2], {"volts": 0.0}, t)
            self._log(EVENT_TOPIC, {"tick": tick, "kind": "stop", "reason": reason, "detail": detail}, t)
            return
        tick, reference, measurement, command, state, truth = item
        t = tick * self.period_ns
        for topic, value in zip(TOPICS[:3], (reference, measurement, command)):
            if value is not None:
                self._log(topic, {"volts": value}, t)
        if state:
            self._log(TOPICS[3], state, t)
        if truth:
            self._log(TOPICS[4], truth, t)
        if np.ndim(measurement) == 0:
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
    #: s close() waits for the server to stop (it waits for every viewer's queue to drain)
    STOP_WAIT = 2.0

    def close(self) -> None:
        """Publish what is queued (the stop included), then stop the publisher and the server (LINGER s
        later with a viewer; waited STOP_WAIT s at most, else report()["stuck_viewer"]). Harmless twice."""
        if self._closed:
            return
        self._closed = True
        self._done.set()
        self._thread.join(timeout=5.0)
        if self._listener.viewers:
            time.sleep(self.LINGER)
        stopping = threading.Thread(target=self._server.stop, name="srarm-live-stop", daemon=True)
        stopping.start()
        stopping.join(self.STOP_WAIT)
        self.stuck_viewer = stopping.is_alive()

    def report(self) -> dict[str, Any]:
        """Frames due, published, dropped (queue full), viewers that subscribed (the SDK's own drops of a
        slow viewer are not counted)."""
        return {"url": self.url, "rate_hz": 1.0 / (self.period * self.stride), "stride": self.stride,
                "frames": self.frames, "published": self.published, "dropped": self.dropped,
                "viewers": len(self._listener.viewers), "backlog": BACKLOG,
                "stop_requests": len(self._listener.stop_requests), "stuck_viewer": self.stuck_viewer,
                "error": None if self.error is None else f"{type(self.error).__name__}: {self.error}"}

    def __exit__(self, *exc: object) -> None:
        self.close()
