"""One run, one MCAP file: the log contract, written by a loop `Recorder`.

  with RunLogger("runs/x/run.mcap", period=1e-3, metadata=meta, attachments={"srarm.xml": xml}) as log:
      run_loop(controller, daq, clock, refs, recorder=log)

Topics (JSON messages, each channel with a registered JSON schema; log_time = k·period in ns):
  /srarm/reference       {"volts"}                 r(k)
  /srarm/measurement     {"volts"}                 y(k), what the controller received
  /srarm/command         {"volts"}                 u(k), what was written to the DAQ; one more
                                                   message at the stop tick: the 0 V safe state
  /srarm/controller      the controller's state    AFIR: {"error", "weights": [...]}, the
                                                   weights that computed u(k) (θ(0) first)
  /srarm/twin            {"q","qdot","current","torque"}  ground truth (twin runs only)
  /srarm/transform       foxglove.FrameTransform   world → "link", rotated about +y by the
                                                   measured angle (y(k) - offset)/volts_per_rad
  /srarm/transform_true  foxglove.FrameTransform   world → "link_true" at the twin's q (twin only)
  /srarm/scene           foxglove.SceneUpdate      base and link drawn for the 3D panel; sent at
                                                   the first tick of every chunk (entities persist)
  /srarm/event           {"tick","kind","reason","detail"}  how the run ended, safety trips
Metadata records: "srarm" (the caller's: scenario, parameters, controller config, rate,
versions, ...) and "srarm.log" (this logger's format facts). Batch runs ((B,) values) log
lists per message and no transforms.

Off the hot path: `record()` only stores the tick's numbers into preallocated arrays. Every
`flush_every` ticks (default: about 1 s) the batch is handed to a sink (srarm_twin.logsink)
that formats it in one go and writes it as one MCAP chunk (srarm_twin.logwriter): by
default in a child process ("process"), else on a thread ("thread") or right there
("inline"). A killed process loses at most the chunk in progress (see logsink for the
exact guarantees); SIGINT/SIGTERM end the run through the loop, whose stop this logger
records (0 V at the stop tick) before the summary is written.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import threading
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from . import foxglove
from .logsink import MODES, open_sink
from .logwriter import FLOAT, LogWriteError

TOPICS = ("/srarm/reference", "/srarm/measurement", "/srarm/command", "/srarm/controller", "/srarm/twin")
TRANSFORM_TOPIC = "/srarm/transform"
TRUE_TRANSFORM_TOPIC = "/srarm/transform_true"
SCENE_TOPIC = "/srarm/scene"
EVENT_TOPIC = "/srarm/event"
FORMAT = "srarm-log/2"

VOLTS_SCHEMA = {
    "type": "object",
    "title": "srarm.Volts",
    "properties": {"volts": {"type": "number", "description": "volts at the DAQ seam"}},
    "required": ["volts"],
}
TWIN_SCHEMA = {
    "type": "object",
    "title": "srarm.TwinTruth",
    "properties": {
        "q": {"type": "number", "description": "link angle, rad (0 hanging down)"},
        "qdot": {"type": "number", "description": "link angular velocity, rad/s"},
        "current": {"type": "number", "description": "motor current, A"},
        "torque": {"type": "number", "description": "motor torque at the link, N m"},
    },
    "required": ["q", "qdot", "current", "torque"],
}
EVENT_SCHEMA = {
    "type": "object",
    "title": "srarm.Event",
    "properties": {
        "tick": {"type": "integer"},
        "kind": {"type": "string"},
        "reason": {"type": "string"},
        "detail": {"type": "string"},
    },
    "required": ["tick", "kind", "reason"],
}
_MEDIA = {".xml": "application/xml", ".toml": "application/toml", ".json": "application/json",
          ".txt": "text/plain", ".csv": "text/csv", ".png": "image/png"}


def _number_schema(shape: tuple[int, ...]) -> dict[str, Any]:
    schema: dict[str, Any] = {"type": "number"}
    for _ in shape:
        schema = {"type": "array", "items": schema}
    return schema


def _state_schema(layout: list[tuple[str, tuple[int, ...] | None]]) -> dict[str, Any]:
    props = {key: (_number_schema(shape) if shape is not None else {}) for key, shape in layout}
    return {"type": "object", "title": "srarm.ControllerState", "properties": props}


def _field(shape: tuple[int, ...]) -> bytes:
    """A fixed-width JSON number (or nested list of them) of that shape."""
    if not shape:
        return FLOAT
    inner = _field(shape[1:])
    return b"[" + b",".join([inner] * shape[0]) + b"]"


def _template(layout: list[tuple[str, tuple[int, ...]]]) -> bytes:
    parts = []
    for key, shape in layout:
        parts.append(json.dumps(key).replace("%", "%%").encode() + b":" + _field(shape))
    return b"{" + b",".join(parts) + b"}"


def _numeric_shape(value: Any) -> tuple[int, ...] | None:
    """The shape of a number or numeric array; None for anything else (logged the slow way)."""
    if isinstance(value, bool) or isinstance(value, np.bool_):
        return None
    if isinstance(value, (int, float, np.integer, np.floating)):
        return ()
    if isinstance(value, (np.ndarray, list, tuple)):
        arr = np.asarray(value)
        if arr.dtype.kind in "iuf" and arr.size:
            return arr.shape
    return None


def _plain(value: Any) -> Any:
    """JSON-ready: floats and (nested) lists of floats."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    return value


def _media_type(name: str, data: str | bytes) -> str:
    return _MEDIA.get(Path(name).suffix.lower(), "text/plain" if isinstance(data, str) else "application/octet-stream")


@contextlib.contextmanager
def _signals_deferred():
    """SIGINT and SIGTERM that arrive in the block take effect when it is done, so a chunk is
    handed over whole: the loop turns them into an exception, which could otherwise strike
    between taking the buffers and handing them over. (Main thread only; elsewhere a no-op.)"""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    previous: dict[int, Any] = {}
    try:
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda signum, _frame: caught.append(signum))
    except BaseException:  # a signal handled just now: nothing was touched yet
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        raise
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        for sig in caught[:1]:  # now act on it as the handler in place would have
            handler = previous[sig]
            if callable(handler):
                handler(sig, None)
            elif handler == signal.SIG_DFL:
                os.kill(os.getpid(), sig)


def default_writer_mode() -> str:
    """The writer mode: $SRARM_LOG_WRITER if set (inline, thread, process), else "process"."""
    mode = os.environ.get("SRARM_LOG_WRITER", "process").strip().lower() or "process"
    if mode not in MODES:
        raise ValueError(f"SRARM_LOG_WRITER must be one of {', '.join(MODES)}, got {mode!r}")
    return mode


class RunLogger:
    """Writes one run's MCAP file; a loop Recorder and a context manager.

    path: the .mcap to write (its folder is created). period: the tick period, s.
    metadata: the "srarm" metadata record (values become strings). attachments: name ->
    text or bytes (e.g. the compiled MJCF as "srarm.xml"). flush_every: ticks per chunk
    (default: about 1 s of ticks). params: the TwinParams of the run, for the Foxglove
    geometry and the measured angle (default: parsed from metadata["params"], else the
    default arm). writer: "process" | "thread" | "inline" (default: $SRARM_LOG_WRITER or
    "process").
    """

    def __init__(self, path: str | Path, *, period: float, metadata: Mapping[str, Any] | None = None,
                 attachments: Mapping[str, str | bytes] | None = None, flush_every: int | None = None,
                 params: Any | None = None, writer: str | None = None) -> None:
        if not (isinstance(period, (int, float)) and math.isfinite(period) and period > 0):
            raise ValueError(f"period must be a positive number of seconds, got {period!r}")
        if flush_every is not None and not (isinstance(flush_every, int) and flush_every >= 1):
            raise ValueError(f"flush_every must be a whole number of ticks >= 1, got {flush_every!r}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.period = float(period)
        self.period_ns = round(period * 1e9)
        self.flush_every = flush_every or max(1, round(1.0 / period))
        self.writer = writer or default_writer_mode()
        if params is None and metadata and "params" in metadata:
            from .params import TwinParams
            params = TwinParams.from_toml(str(metadata["params"]), origin="metadata['params']")
        self.geometry = foxglove.ArmGeometry.from_params(params)
        self._sink = open_sink(self.path, mode=self.writer)
        self._closed = False
        self._ids = {"schema": 0, "channel": 0}
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._layout: dict[str, Any] | None = None
        self._loose: list[tuple[int, int, bytes]] = []
        self._n = 0
        for topic in TOPICS[:3]:
            self._channel(topic, VOLTS_SCHEMA)
        self._channel(EVENT_TOPIC, EVENT_SCHEMA)
        self._sink.submit("metadata", "srarm.log", {
            "format": FORMAT, "period_ns": str(self.period_ns), "ticks_per_chunk": str(self.flush_every),
            "writer": self.writer})
        if metadata:
            self._sink.submit("metadata", "srarm", {str(k): str(v) for k, v in metadata.items()})
        for name, data in (attachments or {}).items():
            payload = data.encode() if isinstance(data, str) else bytes(data)
            self._sink.submit("attachment", name, _media_type(name, data), payload, 0, 0)

    # -- registration ---------------------------------------------------------------------------
    def _channel(self, topic: str, schema: Mapping[str, Any]) -> int:
        if topic not in self._channels:
            title = schema["title"]
            data = json.dumps(schema).encode()
            key = f"{title}\0{data!r}"
            if key not in self._schemas:
                self._ids["schema"] += 1
                self._schemas[key] = self._ids["schema"]
                self._sink.submit("schema", self._schemas[key], title, "jsonschema", data)
            self._ids["channel"] += 1
            self._channels[topic] = self._ids["channel"]
            self._sink.submit("channel", self._ids["channel"], topic, self._schemas[key], "json", {})
        return self._channels[topic]

    def _setup(self, reference: Any, measurement: Any, command: Any, state: Mapping[str, Any],
               truth: Mapping[str, Any] | None) -> None:
        """Learn the shapes from the first tick; allocate the buffers; register the channels."""
        values = {"reference": reference, "measurement": measurement, "command": command}
        shapes = {name: _numeric_shape(v) for name, v in values.items()}
        for name, shape in shapes.items():
            if shape is None:
                raise LogWriteError(f"{name} must be a number or an array of numbers, got {values[name]!r}")
        state_layout = [(k, _numeric_shape(v)) for k, v in state.items()]
        truth_layout = [(k, _numeric_shape(v)) for k, v in truth.items()] if truth is not None else None
        if truth_layout and any(shape is None for _, shape in truth_layout):
            raise LogWriteError(f"ground truth values must be numbers, got {dict(truth)!r}")
        cap = self.flush_every
        lay: dict[str, Any] = {
            "shapes": shapes,
            "state": [(k, s) for k, s in state_layout if s is not None],
            "state_other": [k for k, s in state_layout if s is None],
            "truth": truth_layout,
            "scalar": shapes["measurement"] == (),
        }
        lay["volts_tpl"] = {n: b'{"volts":' + _field(s) + b"}" for n, s in shapes.items()}
        lay["state_tpl"] = _template(lay["state"])
        lay["truth_tpl"] = _template(truth_layout) if truth_layout else b""
        lay["buffers"] = lambda: {
            "tick": np.empty(cap, np.int64),
            **{n: np.empty((cap,) + s) for n, s in shapes.items()},
            **{"s." + k: np.empty((cap,) + s) for k, s in lay["state"]},
            **({"t." + k: np.empty((cap,) + s) for k, s in truth_layout} if truth_layout else {}),
        }
        self._channel("/srarm/controller", _state_schema(state_layout))
        if truth_layout is not None:
            self._channel("/srarm/twin", TWIN_SCHEMA if {k for k, _ in truth_layout} == set(TWIN_SCHEMA["properties"])
                          else _state_schema(truth_layout) | {"title": "srarm.TwinTruth"})
        if lay["scalar"]:
            g = self.geometry
            self._channel(TRANSFORM_TOPIC, foxglove.frame_transform_schema())
            lay["tf_tpl"] = foxglove.frame_transform_template("world", "link", g.hinge)
            if truth_layout is not None and dict(truth_layout).get("q") == ():
                self._channel(TRUE_TRANSFORM_TOPIC, foxglove.frame_transform_schema())
                lay["tf_true_tpl"] = foxglove.frame_transform_template("world", "link_true", g.hinge)
            self._channel(SCENE_TOPIC, foxglove.scene_update_schema())
        self._layout = lay
        self._alloc()

    def _alloc(self) -> None:
        lay = self._layout
        bufs = lay["buffers"]()
        self._bufs = bufs
        self._b_tick, self._b_r = bufs["tick"], bufs["reference"]
        self._b_y, self._b_u = bufs["measurement"], bufs["command"]
        self._b_state = [(bufs["s." + k], k) for k, _ in lay["state"]]
        self._b_truth = [(bufs["t." + k], k) for k, _ in lay["truth"]] if lay["truth"] else []
        self._state_other = lay["state_other"]
        self._state_json: list[bytes] = []

    # -- Recorder -------------------------------------------------------------------------------
    def record(self, tick: int, reference: Any, measurement: Any, command: Any,
               controller_state: Mapping[str, Any], truth: Mapping[str, Any] | None) -> None:
        """One tick: store the numbers (the encoding happens per chunk, elsewhere)."""
        if self._layout is None or self._closed:
            if self._closed:
                raise LogWriteError(f"{self.path}: record() after close()")
            self._setup(reference, measurement, command, controller_state, truth)
        i = self._n
        if i >= self.flush_every:  # full: the flush after the last tick was cut short
            self.flush()
            i = 0
        try:
            self._b_tick[i] = tick
            self._b_r[i] = reference
            self._b_y[i] = measurement
            self._b_u[i] = command
            for buf, key in self._b_state:
                buf[i] = controller_state[key]
            if truth is not None:
                for buf, key in self._b_truth:
                    buf[i] = truth[key]
        except (KeyError, ValueError, TypeError) as exc:
            raise LogWriteError(f"tick {tick}: cannot log this tick like the first one "
                                f"({type(exc).__name__}: {exc})") from None
        if self._state_other:  # a state with text in it: this topic is encoded message by message
            self._state_json.append(json.dumps({k: _plain(v) for k, v in controller_state.items()},
                                               default=str).encode())
        self._n = i = i + 1
        if i >= self.flush_every:
            self.flush()

    def stopped(self, tick: int, reason: str, detail: str) -> None:
        """Log the output's safe state (0 V) at tick and how the run ended, and close the chunk."""
        t = tick * self.period_ns
        self._loose.append((self._channels["/srarm/command"], t, b'{"volts":0.0}'))
        self._loose.append((self._channels[EVENT_TOPIC], t, json.dumps(
            {"tick": tick, "kind": "stop", "reason": reason, "detail": detail}).encode()))
        self.flush()

    def event(self, tick: int, kind: str, reason: str, detail: str = "") -> None:
        """Note something that happened at tick (a missed deadline, a clamp, a trip)."""
        self._loose.append((self._channels[EVENT_TOPIC], tick * self.period_ns, json.dumps(
            {"tick": tick, "kind": kind, "reason": reason, "detail": detail}).encode()))

    # -- writing --------------------------------------------------------------------------------
    def flush(self) -> None:
        """Hand the buffered ticks (and pending events) to the writer as one MCAP chunk."""
        with _signals_deferred():
            self._flush()

    def _flush(self) -> None:
        n, loose = self._n, self._loose
        if not n and not loose:
            return
        self._loose = []
        batch: dict[str, Any] = {"blocks": [], "first": [], "last": loose}
        if n:
            lay, bufs, state_json = self._layout, self._bufs, self._state_json
            self._n = 0
            self._alloc()
            ticks = bufs["tick"][:n]
            times = ticks * self.period_ns
            batch["log_times"], batch["sequence"] = times, ticks
            ch = self._channels
            blocks = batch["blocks"]
            for topic, name in zip(TOPICS[:3], ("reference", "measurement", "command")):
                blocks.append((ch[topic], lay["volts_tpl"][name], bufs[name][:n].reshape(n, -1)))
            if lay["state_other"]:
                blocks.append((ch["/srarm/controller"], None, state_json))
            elif lay["state"]:
                blocks.append((ch["/srarm/controller"], lay["state_tpl"],
                               np.column_stack([bufs["s." + k][:n].reshape(n, -1) for k, _ in lay["state"]])))
            if lay["truth"]:
                blocks.append((ch["/srarm/twin"], lay["truth_tpl"],
                               np.column_stack([bufs["t." + k][:n].reshape(n, -1) for k, _ in lay["truth"]])))
            if lay["scalar"]:
                sec, nsec = np.divmod(times, 1_000_000_000)
                q = self.geometry.angle(bufs["measurement"][:n])
                blocks.append((ch[TRANSFORM_TOPIC], lay["tf_tpl"],
                               np.column_stack([sec, nsec, np.sin(q / 2), np.cos(q / 2)])))
                if "tf_true_tpl" in lay:
                    qt = bufs["t.q"][:n]
                    blocks.append((ch[TRUE_TRANSFORM_TOPIC], lay["tf_true_tpl"],
                                   np.column_stack([sec, nsec, np.sin(qt / 2), np.cos(qt / 2)])))
                scene = foxglove.arm_scene(int(times[0]), self.geometry, truth="tf_true_tpl" in lay)
                batch["first"].append((ch[SCENE_TOPIC], int(times[0]), json.dumps(scene).encode()))
        self._sink.submit("batch", batch)

    def close(self) -> None:
        """Write what is buffered, the summary and the index; harmless twice."""
        if self._closed:
            return
        self._closed = True
        with _signals_deferred():
            try:
                self._flush()
            finally:
                self._sink.close()

    def __enter__(self) -> RunLogger:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
