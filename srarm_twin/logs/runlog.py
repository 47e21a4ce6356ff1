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
versions, ...), "srarm.log" (this logger's format facts) and, once closed, "srarm.log.end"
(ticks, chunks, and whether the loop ever waited for the writer). Batch runs ((B,) values)
log lists per message and no transforms. Ticks and times, the loop thread's share of the work,
the writer modes and what a crash loses: docs/ARCHITECTURE.md, "Logs".
"""

from __future__ import annotations

import contextlib
import functools
import json
import math
import os
import queue
import signal
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from srarm_twin.logs import foxglove
from srarm_twin.logs.logsink import MODES, open_sink
from srarm_twin.logs.logwriter import FLOAT, LogWriteError
from srarm_twin.core.stopsignals import stop_signals_caught

TOPICS = ("/srarm/reference", "/srarm/measurement", "/srarm/command", "/srarm/controller", "/srarm/twin")
TRANSFORM_TOPIC = "/srarm/transform"
TRUE_TRANSFORM_TOPIC = "/srarm/transform_true"
SCENE_TOPIC = "/srarm/scene"
EVENT_TOPIC = "/srarm/event"
FORMAT = "srarm-log/2"
_SCENE_SENTINEL_NS = 4_102_444_800_123_456_789  # a time no scene's other numbers look like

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
    "properties": {"tick": {"type": "integer"}, **{k: {"type": "string"} for k in ("kind", "reason", "detail")}},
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


def controller_schema(state: Mapping[str, Any]) -> dict[str, Any]:
    """/srarm/controller's JSON schema for a controller state like this one (numbers and arrays
    typed by their shapes, anything else left open)."""
    return _state_schema([(k, _numeric_shape(v)) for k, v in state.items()])


def truth_schema(truth: Mapping[str, Any]) -> dict[str, Any]:
    """/srarm/twin's JSON schema: TWIN_SCHEMA for the twin's {"q", "qdot", "current", "torque"},
    else one typed by the values' shapes."""
    if set(truth) == set(TWIN_SCHEMA["properties"]):
        return TWIN_SCHEMA
    return _state_schema([(k, _numeric_shape(v)) for k, v in truth.items()]) | {"title": "srarm.TwinTruth"}


def _field(shape: tuple[int, ...]) -> bytes:
    """A fixed-width JSON number (or nested list of them) of that shape."""
    return b"[" + b",".join([_field(shape[1:])] * shape[0]) + b"]" if shape else FLOAT


def _template(layout: list[tuple[str, tuple[int, ...]]]) -> bytes:
    return b"{" + b",".join(json.dumps(k).replace("%", "%%").encode() + b":" + _field(s) for k, s in layout) + b"}"


def _numeric_shape(value: Any) -> tuple[int, ...] | None:
    """The shape of a number or numeric array; None for anything else (logged the slow way)."""
    if isinstance(value, (bool, np.bool_)):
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
    return value.tolist() if isinstance(value, (np.ndarray, np.floating, np.integer, np.bool_)) else value


def _scene_pieces(geometry: foxglove.ArmGeometry, truth: bool) -> list[bytes]:
    """json.dumps(foxglove.arm_scene(t, geometry, truth=truth)) cut at its time stamps: the writer
    joins the pieces with the chunk's {"sec", "nsec"} (logwriter.assemble_batch)."""
    stamp = json.dumps(foxglove.stamp(_SCENE_SENTINEL_NS)).encode()
    return json.dumps(foxglove.arm_scene(_SCENE_SENTINEL_NS, geometry, truth=truth)).encode().split(stamp)


@contextlib.contextmanager
def _signals_deferred():
    """Stop signals (`stopsignals.STOP_SIGNALS`) that arrive in the block take effect when it is
    done, so the stop, the last chunk and the summary are written whole (main thread only)."""
    caught: list[int] = []
    with stop_signals_caught(lambda signum, _frame: caught.append(signum)):
        yield
    for sig in caught[:1]:  # now act on it as the handler in place would have
        signal.raise_signal(sig)


def default_writer_mode() -> str:
    """The writer mode: $SRARM_LOG_WRITER if set (inline, thread, process), else "process"."""
    mode = os.environ.get("SRARM_LOG_WRITER", "process").strip().lower() or "process"
    if mode not in MODES:
        raise ValueError(f"SRARM_LOG_WRITER must be one of {', '.join(MODES)}, got {mode!r}")
    return mode


class RunLogger(contextlib.AbstractContextManager):
    """Writes one run's MCAP file; a loop Recorder and a context manager.

    path: the .mcap to write (its folder is created). period: the tick period, s.
    metadata: the "srarm" metadata record (values become strings). attachments: name ->
    text or bytes (e.g. the compiled MJCF as "srarm.xml"). flush_every: ticks per chunk
    (default: about 1 s of ticks). params: the TwinParams of the run, for the Foxglove
    geometry and the measured angle (default: parsed from metadata["params"], else the
    default arm). writer: "process" | "thread" | "inline" (default: $SRARM_LOG_WRITER or
    "process").

    on_chunk: None, or a function on_chunk(period_ns, buffers, n) called on the loop thread with
    each chunk's buffers just before they go to the writer: buffers["tick"][:n], ["reference"],
    ["measurement"], ["command"], ["s.KEY"] (the controller state's KEY), ["t.KEY"] (ground
    truth's), or ["json"] (a text state's dicts); valid only during the call (the set is reused).
    Create it before the run (and its real-time tuning): it opens the file and starts the writer.
    """

    #: buffer sets: the one being filled and one with the writer, so at most two chunks are missing
    BUFFER_SETS = 2

    def __init__(self, path: str | Path, *, period: float, metadata: Mapping[str, Any] | None = None,
                 attachments: Mapping[str, str | bytes] | None = None, flush_every: int | None = None,
                 params: Any | None = None, writer: str | None = None,
                 on_chunk: Callable[[int, Mapping[str, Any], int], None] | None = None) -> None:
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
        self.on_chunk = on_chunk
        if params is None and metadata and "params" in metadata:
            from srarm_twin.core.params import TwinParams
            params = TwinParams.from_toml(str(metadata["params"]), origin="metadata['params']")
        self.geometry = foxglove.ArmGeometry.from_params(params)
        # what the first tick's setup needs and can be made now, before the run
        self._scenes = {truth: _scene_pieces(self.geometry, truth) for truth in (False, True)}
        self._foxglove = {
            "tf_schema": (foxglove.FRAME_TRANSFORM, json.dumps(foxglove.frame_transform_schema()).encode()),
            "scene_schema": (foxglove.SCENE_UPDATE, json.dumps(foxglove.scene_update_schema()).encode()),
            "tf": foxglove.frame_transform_template("world", "link", self.geometry.hinge),
            "tf_true": foxglove.frame_transform_template("world", "link_true", self.geometry.hinge)}
        self._sink = open_sink(self.path, mode=self.writer)
        self._closed = False
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._layout: dict[str, Any] | None = None
        self._writer_layout: dict[str, Any] = {"period_ns": self.period_ns}  # until _setup: no ticks
        self._free: queue.SimpleQueue = queue.SimpleQueue()
        self._loose: list[tuple[int, int, Any]] = []
        self._n = 0
        self._last_tick: int | None = None
        self._ticks = self._chunks = self._waits = 0
        self._wait_s = 0.0
        for topic in TOPICS[:3]:
            self._channel(topic, VOLTS_SCHEMA)
        self._channel(EVENT_TOPIC, EVENT_SCHEMA)
        self._sink.submit("metadata", "srarm.log", {
            "format": FORMAT, "period_ns": str(self.period_ns), "ticks_per_chunk": str(self.flush_every),
            "writer": self.writer})
        if metadata:
            self._sink.submit("metadata", "srarm", {str(k): str(v) for k, v in metadata.items()})
        for name, data in (attachments or {}).items():
            text = isinstance(data, str)
            media = _MEDIA.get(Path(name).suffix.lower(), "text/plain" if text else "application/octet-stream")
            self._sink.submit("attachment", name, media, data.encode() if text else bytes(data))

    # -- registration ---------------------------------------------------------------------------
    def _channel(self, topic: str, schema: Mapping[str, Any] | tuple[str, bytes]) -> int:
        """Register topic (once) with its schema: a JSON schema, or (title, its JSON text)."""
        if topic not in self._channels:
            title, data = schema if isinstance(schema, tuple) else (schema["title"], json.dumps(schema).encode())
            key = f"{title}\0{data!r}"
            if key not in self._schemas:  # ids 1, 2, ... in registration order
                self._schemas[key] = len(self._schemas) + 1
                self._sink.submit("schema", self._schemas[key], title, "jsonschema", data)
            self._channels[topic] = len(self._channels) + 1
            self._sink.submit("channel", self._channels[topic], topic, self._schemas[key], "json", {})
        return self._channels[topic]

    def _setup(self, reference: Any, measurement: Any, command: Any, state: Mapping[str, Any],
               truth: Mapping[str, Any] | None) -> None:
        """Learn the shapes from the first tick; register the channels; describe the chunk for
        the writer (logwriter.assemble_batch's layout); allocate the buffer sets."""
        values = {"reference": reference, "measurement": measurement, "command": command}
        shapes = {name: _numeric_shape(v) for name, v in values.items()}
        for name, shape in shapes.items():
            if shape is None:
                raise LogWriteError(f"{name} must be a number or an array of numbers, got {values[name]!r}")
        state_layout = [(k, _numeric_shape(v)) for k, v in state.items()]
        truth_layout = [(k, _numeric_shape(v)) for k, v in truth.items()] if truth is not None else None
        if truth_layout and any(shape is None for _, shape in truth_layout):
            raise LogWriteError(f"ground truth values must be numbers, got {dict(truth)!r}")
        numeric_state = [(k, s) for k, s in state_layout if s is not None]
        text_state = any(s is None for _, s in state_layout)
        ch = self._channels
        blocks: list[tuple[int, bytes | None, tuple[str, ...]]] = [
            (ch[topic], b'{"volts":' + _field(shapes[name]) + b"}", (name,))
            for topic, name in zip(TOPICS[:3], ("reference", "measurement", "command"))]
        controller = self._channel("/srarm/controller", controller_schema(state))
        if text_state:  # a state with text in it: this topic is JSON-encoded message by message
            blocks.append((controller, None, ("json",)))
        elif numeric_state:
            blocks.append((controller, _template(numeric_state), tuple("s." + k for k, _ in numeric_state)))
        if truth_layout is not None:
            twin = self._channel("/srarm/twin", truth_schema(truth))
            if truth_layout:
                blocks.append((twin, _template(truth_layout), tuple("t." + k for k, _ in truth_layout)))
        transforms: list[tuple[int, bytes, str, float | None, float | None]] = []
        scene = None
        if shapes["measurement"] == ():
            g, fox = self.geometry, self._foxglove
            transforms.append((self._channel(TRANSFORM_TOPIC, fox["tf_schema"]), fox["tf"], "measurement",
                               g.offset, g.volts_per_rad))
            has_true = truth_layout is not None and dict(truth_layout).get("q") == ()
            if has_true:
                transforms.append((self._channel(TRUE_TRANSFORM_TOPIC, fox["tf_schema"]), fox["tf_true"], "t.q",
                                   None, None))
            scene = (self._channel(SCENE_TOPIC, fox["scene_schema"]), self._scenes[has_true])
        cap = self.flush_every
        fields = {"tick": ((), np.int64), **{n: (s, np.float64) for n, s in shapes.items()}}
        if not text_state:
            fields.update({"s." + k: (s, np.float64) for k, s in numeric_state})
        fields.update({"t." + k: (s, np.float64) for k, s in truth_layout or ()})

        def new_set() -> dict[str, Any]:
            # np.empty: no page is touched here; only the rows record() wrote are ever read
            bufs: dict[str, Any] = {name: np.empty((cap,) + shape, dtype) for name, (shape, dtype) in fields.items()}
            if text_state:
                bufs["json"] = []
            return bufs

        self._layout = {"state": [] if text_state else numeric_state, "truth": truth_layout or []}
        self._writer_layout = {"period_ns": self.period_ns, "blocks": blocks, "transforms": transforms,
                               "scene": scene}
        self._new_set = new_set
        for _ in range(self.BUFFER_SETS - 1):
            self._free.put(new_set())
        self._bind(new_set())

    def _bind(self, bufs: dict[str, Any]) -> None:
        """Make bufs the set record() fills."""
        self._bufs = bufs
        self._b_tick, self._b_r = bufs["tick"], bufs["reference"]
        self._b_y, self._b_u = bufs["measurement"], bufs["command"]
        self._b_state = [(bufs["s." + k], k) for k, _ in self._layout["state"]]
        self._b_truth = [(bufs["t." + k], k) for k, _ in self._layout["truth"]]
        self._b_json = bufs.get("json")

    def _release(self, bufs: dict[str, Any]) -> None:
        """The writer is done with bufs (called on its thread): back to the free sets."""
        if "json" in bufs:
            bufs["json"].clear()
        self._free.put(bufs)

    def _take(self) -> dict[str, Any]:
        """A free buffer set. Waits (and counts it) only when the writer is a whole chunk
        behind; a set lost to an interrupt in the middle of a hand-over is replaced."""
        with contextlib.suppress(queue.Empty):
            return self._free.get_nowait()
        started = time.perf_counter()
        self._waits += 1
        try:
            while True:
                try:
                    return self._free.get(timeout=0.2)
                except queue.Empty:
                    self._sink.check()
                    if self._sink.drain(0) and self._free.empty():  # nothing in flight, none free
                        return self._new_set()
        finally:
            self._wait_s += time.perf_counter() - started

    # -- Recorder -------------------------------------------------------------------------------
    def record(self, tick: int, reference: Any, measurement: Any, command: Any,
               controller_state: Mapping[str, Any], truth: Mapping[str, Any] | None) -> None:
        """One tick: copy the numbers into the buffers; every flush_every ticks, hand
        the full buffers to the writer (O(1))."""
        if self._layout is None or self._closed:
            if self._closed:
                raise LogWriteError(f"{self.path}: record() after close()")
            self._setup(reference, measurement, command, controller_state, truth)
        i = self._n
        if i >= self.flush_every:  # full: the hand-over after the last tick was cut short
            self._flush()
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
            if self._b_json is not None:
                self._b_json.append({k: _plain(v) for k, v in controller_state.items()})
        except (KeyError, ValueError, TypeError) as exc:
            raise LogWriteError(f"tick {tick}: cannot log this tick like the first one "
                                f"({type(exc).__name__}: {exc})") from None
        self._last_tick = tick
        self._n = i = i + 1
        if i >= self.flush_every:
            self._flush()

    def record_block(self, first_tick: int, columns: Mapping[str, np.ndarray]) -> None:
        """Ticks first_tick, first_tick + 1, ... at once, as `record` logs them one by one:
        columns maps "reference", "measurement", "command", "s.KEY" (the controller state's KEY)
        and "t.KEY" (ground truth's) to arrays (c, ...), row j being tick first_tick + j. The
        rows are copied into the chunk buffers (a slice per chunk they fall in)."""
        c = len(columns["reference"])
        if not c:
            return
        if self._layout is None or self._closed:
            if self._closed:
                raise LogWriteError(f"{self.path}: record_block() after close()")
            row = {name: (col[0] if col.ndim > 1 else float(col[0])) for name, col in columns.items()}
            self._setup(row["reference"], row["measurement"], row["command"],
                        {name[2:]: v for name, v in row.items() if name.startswith("s.")},
                        {name[2:]: v for name, v in row.items() if name.startswith("t.")} or None)
        if self._b_json is not None:
            raise LogWriteError("record_block() logs numeric controller states only")
        done = 0
        while done < c:
            i = self._n
            if i >= self.flush_every:
                self._flush()
                i = 0
            take = min(c - done, self.flush_every - i)
            self._bufs["tick"][i:i + take] = np.arange(first_tick + done, first_tick + done + take)
            try:
                for name, col in columns.items():
                    self._bufs[name][i:i + take] = col[done:done + take]
            except (KeyError, ValueError) as exc:
                raise LogWriteError(f"ticks from {first_tick}: cannot log them like the first one "
                                    f"({type(exc).__name__}: {exc})") from None
            done += take
            self._n = i + take
            self._last_tick = first_tick + done - 1
            if self._n >= self.flush_every:
                self._flush()

    def stopped(self, tick: int, reason: str, detail: str) -> None:
        """Log the output's safe state (0 V) at tick, the first tick not run, and how the run
        ended, and close the chunk. A tick that was already logged (tick <= the last one
        recorded) is moved to the tick after the last one, so no tick ever gets two commands."""
        if self._last_tick is not None and tick <= self._last_tick:
            tick = self._last_tick + 1
        self._loose.append((self._channels["/srarm/command"], tick * self.period_ns, b'{"volts":0.0}'))
        self.event(tick, "stop", reason, detail)
        self.flush()

    def event(self, tick: int, kind: str, reason: str, detail: str = "") -> None:
        """Note something that happened at tick (a missed deadline, a clamp, a trip); encoded
        with the next chunk, by the writer."""
        self._loose.append((self._channels[EVENT_TOPIC], tick * self.period_ns,
                            {"tick": tick, "kind": kind, "reason": reason, "detail": detail}))

    # -- writing --------------------------------------------------------------------------------
    def flush(self) -> None:
        """Hand the buffered ticks (and pending events) to the writer as one MCAP chunk."""
        with _signals_deferred():
            self._flush()

    def _flush(self) -> None:
        """The chunk boundary on the loop thread: swap buffer sets, queue the full one. O(1)."""
        n, loose = self._n, self._loose
        if not n and not loose:
            return
        self._loose = []
        bufs = self._bufs if n else None
        if n:
            if self.on_chunk is not None:
                self.on_chunk(self.period_ns, bufs, n)
            self._bind(self._take())
            self._n = 0
            self._ticks += n
            self._chunks += 1
        self._sink.submit_chunk(self._writer_layout, bufs, n, loose,
                                functools.partial(self._release, bufs) if bufs is not None else None)

    def ready(self, timeout: float = 10.0) -> bool:
        """Wait (at most timeout s) for the writer process to have the file (other modes: True at once)."""
        return self.writer != "process" or self._sink.ready(timeout)

    def close(self) -> None:
        """Write what is buffered, the summary and the index; harmless twice.

        Also writes a metadata record "srarm.log.end": ticks and chunks logged, and how often
        (and how long, s) the loop thread waited at a chunk boundary for the writer to hand a
        buffer set back (0 unless the writer fell a whole chunk behind)."""
        if self._closed:
            return
        self._closed = True
        with _signals_deferred():
            try:
                self._flush()
                self._sink.submit("metadata", "srarm.log.end", {
                    "ticks": str(self._ticks), "chunks": str(self._chunks),
                    "boundary_waits": str(self._waits), "boundary_wait_s": f"{self._wait_s:.6f}"})
            finally:
                self._sink.close()

    def __exit__(self, *exc: object) -> None:
        self.close()
