"""One run, one MCAP file: the log contract, written by a loop `Recorder`.

  with RunLogger("runs/x/run.mcap", period=1e-3, metadata=meta, attachments={"srarm.xml": xml}) as log:
      run_loop(controller, daq, clock, refs, recorder=log)

Topics (JSON messages, each with a registered JSON schema; log_time = k·period in ns):
  /srarm/reference    {"volts"}                 r(k)
  /srarm/measurement  {"volts"}                 y(k), what the controller received
  /srarm/command      {"volts"}                 u(k), what was written to the DAQ
  /srarm/controller   the controller's state    AFIR: {"error", "weights": [...]}, the
                                                weights that computed u(k) (θ(0) first)
  /srarm/twin         {"q","qdot","current","torque"}  ground truth (twin runs only)
  /srarm/event        {"tick","kind","reason","detail"}  how the run ended, safety trips
The metadata record "srarm" holds the scenario, parameters, controller config, rate and
versions. Ticks are buffered and encoded once per `flush_every` ticks, each batch closing
an MCAP chunk, so a killed process loses at most the batch in progress.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from mcap.writer import CompressionType, Writer

TOPICS = ("/srarm/reference", "/srarm/measurement", "/srarm/command", "/srarm/controller", "/srarm/twin")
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


def _state_schema(state: Mapping[str, Any]) -> dict[str, Any]:
    props = {}
    for key, value in state.items():
        if np.ndim(value) == 0:
            props[key] = {"type": "number"}
        else:
            props[key] = {"type": "array", "items": {"type": "number"}}
    return {"type": "object", "title": "srarm.ControllerState", "properties": props}


def _plain(value: Any) -> Any:
    """JSON-ready: floats and (nested) lists of floats."""
    if isinstance(value, float):
        return value
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return value


class RunLogger:
    """Writes one run's MCAP file; a loop Recorder and a context manager."""

    def __init__(self, path: str | Path, *, period: float, metadata: Mapping[str, str] | None = None,
                 attachments: Mapping[str, str | bytes] | None = None, flush_every: int = 1000) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.period_ns = round(period * 1e9)
        self.flush_every = flush_every
        self._file = open(self.path, "wb")
        self._writer = Writer(self._file, chunk_size=1 << 30, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="srarm-twin")
        self._channels: dict[str, int] = {}
        self._pending: list[tuple] = []
        self._closed = False
        for topic in TOPICS[:3]:
            self._channel(topic, VOLTS_SCHEMA)
        self._channel("/srarm/event", EVENT_SCHEMA)
        if metadata:
            self._writer.add_metadata("srarm", {k: str(v) for k, v in metadata.items()})
        for name, data in (attachments or {}).items():
            payload = data.encode() if isinstance(data, str) else data
            media = "application/xml" if name.endswith(".xml") else "text/plain"
            self._writer.add_attachment(0, 0, name, media, payload)

    def _channel(self, topic: str, schema: Mapping[str, Any]) -> int:
        if topic not in self._channels:
            sid = self._writer.register_schema(schema["title"], "jsonschema", json.dumps(schema).encode())
            self._channels[topic] = self._writer.register_channel(topic, "json", sid)
        return self._channels[topic]

    # -- Recorder -------------------------------------------------------------------------------
    def record(self, tick: int, reference: Any, measurement: Any, command: Any,
               controller_state: Mapping[str, Any], truth: Mapping[str, Any] | None) -> None:
        state = {k: _plain(v) for k, v in controller_state.items()}
        self._pending.append((tick, reference, measurement, command, state, truth))
        if len(self._pending) >= self.flush_every:
            self.flush()

    def stopped(self, tick: int, reason: str, detail: str) -> None:
        """Log the output's safe state (0 V) at tick and how the run ended."""
        self.flush()
        t = tick * self.period_ns
        self._add("/srarm/command", t, '{"volts":0.0}')
        event = {"tick": tick, "kind": "stop", "reason": reason, "detail": detail}
        self._add("/srarm/event", t, json.dumps(event))
        self.flush()

    def event(self, tick: int, kind: str, reason: str, detail: str = "") -> None:
        """Note something that happened at tick (a missed deadline, a clamp, a trip)."""
        self._add("/srarm/event", tick * self.period_ns,
                  json.dumps({"tick": tick, "kind": kind, "reason": reason, "detail": detail}))

    # -- writing --------------------------------------------------------------------------------
    def _add(self, topic: str, log_time: int, text: str) -> None:
        self._writer.add_message(self._channels[topic], log_time, text.encode(), log_time)

    def flush(self) -> None:
        """Encode the buffered ticks and close the MCAP chunk they fill."""
        if not self._pending:
            return
        add = self._writer.add_message
        ref_ch, meas_ch, cmd_ch = (self._channels[t] for t in TOPICS[:3])
        first_state, first_truth = self._pending[0][4], self._pending[0][5]
        ctl_ch = self._channel("/srarm/controller", _state_schema(first_state))
        twin_ch = self._channel("/srarm/twin", TWIN_SCHEMA) if first_truth is not None else None
        for tick, r, y, u, state, truth in self._pending:
            t = tick * self.period_ns
            add(ref_ch, t, b'{"volts":%s}' % _num(r), t)
            add(meas_ch, t, b'{"volts":%s}' % _num(y), t)
            add(cmd_ch, t, b'{"volts":%s}' % _num(u), t)
            add(ctl_ch, t, json.dumps(state).encode(), t)
            if twin_ch is not None and truth is not None:
                add(twin_ch, t, json.dumps({k: _plain(v) for k, v in truth.items()}).encode(), t)
        self._pending.clear()
        self._writer.flush()

    def close(self) -> None:
        """Write what is buffered, the summary and the index; harmless twice."""
        if self._closed:
            return
        self._closed = True
        try:
            self.flush()
            self._writer.finish()
        finally:
            self._file.close()

    def __enter__(self) -> RunLogger:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _num(value: Any) -> bytes:
    """A number (or (B,) array) as JSON bytes, exactly (repr round-trips a float64)."""
    if isinstance(value, np.ndarray) and value.ndim:
        return json.dumps(value.tolist()).encode()
    return repr(float(value)).encode()
