"""Fault injection on a framed byte link, for the device emulator and the tests.

  spec = FaultSpec.parse("drop=0.02,flip=0.02,truncate=0.01,burst=2.0:6,stall=3.0:0.2,unplug=5")
  inj = FaultInjector(spec, seed=0)
  wire = inj.outgoing(frame_bytes, time_s)     # b"" when dropped; bits flipped; cut short

Rates are per frame, device -> host (drop, flip, truncate) and host -> device (rx_drop,
rx_flip). Events are at device time in seconds, which the emulator counts from the host's
Start (`srarm_twin.plant.emulator`): burst=T:N drops the N frames sent from T on;
stall=T:D sends and receives nothing for D seconds from T (the device hangs; its output holds);
disconnect=T[:V] makes the sensor read V volts (default the positive rail) from T on, like an
open wiper (at a rail, the device reports a sensor fault after `device.SENSOR_FAULT_SAMPLES`
samples); unplug=T closes the device's end of the link at T. `record` keeps, per frame
sent, what was done to it, so a test can check that no damaged frame was accepted.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field

import numpy as np


class FaultSpecError(ValueError):
    """A fault specification string is malformed."""


_RATES = ("drop", "flip", "truncate", "rx_drop", "rx_flip")
_EVENTS = ("burst", "stall", "disconnect", "unplug")


@dataclass(frozen=True)
class FaultSpec:
    """Which faults to inject (see the module docstring); all off by default."""

    drop: float = 0.0
    flip: float = 0.0
    truncate: float = 0.0
    rx_drop: float = 0.0
    rx_flip: float = 0.0
    burst: tuple[float, int] | None = None
    stall: tuple[float, float] | None = None
    disconnect: tuple[float, float | None] | None = None
    unplug: float | None = None

    def __post_init__(self) -> None:
        for name in _RATES:
            p = getattr(self, name)
            if not (0.0 <= p < 1.0):
                raise FaultSpecError(f"{name} must be a probability in [0, 1), got {p!r}")
        for name in _EVENTS:
            value = getattr(self, name)
            t = value[0] if isinstance(value, tuple) else value
            if t is not None and not (0.0 <= t < float("inf")):
                raise FaultSpecError(f"{name}: the time must be >= 0 s from the host's Start, got {t!r}")
        if self.burst is not None and not self.burst[1] >= 1:
            raise FaultSpecError(f"burst: the count must be >= 1 frame, got {self.burst[1]!r}")
        if self.stall is not None and not (0.0 < self.stall[1] < float("inf")):
            raise FaultSpecError(f"stall: the duration must be > 0 s, got {self.stall[1]!r}")

    @classmethod
    def parse(cls, text: str | None) -> FaultSpec:
        """"drop=0.02,flip=0.02,burst=2:6,stall=3:0.2,disconnect=4,unplug=5" (any subset)."""
        if not text:
            return cls()
        values: dict[str, object] = {}
        for item in text.replace(" ", "").split(","):
            if not item:
                continue
            name, sep, value = item.partition("=")
            if name not in _RATES + _EVENTS:
                near = difflib.get_close_matches(name, _RATES + _EVENTS, n=1)
                hint = f"; did you mean {near[0]!r}?" if near else ""
                raise FaultSpecError(f"unknown fault {name!r}{hint} (known: {', '.join(_RATES + _EVENTS)})")
            if not sep:
                raise FaultSpecError(f"fault {name!r} needs a value, e.g. {name}=0.02")
            try:
                parts = [float(x) for x in value.split(":")]
            except ValueError:
                raise FaultSpecError(f"fault {name}={value!r}: expected numbers") from None
            if name in _RATES or name == "unplug":
                if len(parts) != 1:
                    raise FaultSpecError(f"fault {name}={value!r}: expected one number")
                values[name] = parts[0]
            elif name == "disconnect":
                values[name] = (parts[0], parts[1] if len(parts) > 1 else None)
            else:
                if len(parts) != 2:
                    raise FaultSpecError(f"fault {name}={value!r}: expected TIME:{'COUNT' if name == 'burst' else 'SECONDS'}")
                values[name] = (parts[0], int(parts[1])) if name == "burst" else (parts[0], parts[1])
        return cls(**values)  # type: ignore[arg-type]

    def describe(self) -> str:
        items = [f"{n}={getattr(self, n):g}" for n in _RATES if getattr(self, n)]
        items += [f"{n}={':'.join(f'{x:g}' for x in v if x is not None) if isinstance(v, tuple) else f'{v:g}'}"
                  for n in _EVENTS if (v := getattr(self, n)) is not None]
        return ",".join(items) or "none"


@dataclass
class FaultRecord:
    """What the injector did. sent: frames offered; dropped / flipped / truncated: how many;
    damaged: indices (0-based, in order offered) of frames that left damaged or not at all."""

    sent: int = 0
    dropped: int = 0
    flipped: int = 0
    truncated: int = 0
    rx_dropped: int = 0
    rx_flipped: int = 0
    damaged: list[int] = field(default_factory=list)

    def to_dict(self) -> dict[str, int]:
        return {k: v for k, v in vars(self).items() if k != "damaged"} | {"damaged_frames": len(self.damaged)}


class FaultInjector:
    """Applies a FaultSpec to frames as they are sent and to bytes as they are received."""

    def __init__(self, spec: FaultSpec, *, seed: int = 0) -> None:
        self.spec = spec
        self.rng = np.random.default_rng(seed)
        self.record = FaultRecord()
        self._burst_left = spec.burst[1] if spec.burst else 0

    def outgoing(self, frame: bytes, t: float) -> bytes:
        """The bytes that actually leave for one frame sent at device time t (s)."""
        spec, rec = self.spec, self.record
        index = rec.sent
        rec.sent += 1
        if spec.burst and t >= spec.burst[0] and self._burst_left > 0:
            self._burst_left -= 1
            rec.dropped += 1
            rec.damaged.append(index)
            return b""
        if spec.drop and self.rng.random() < spec.drop:
            rec.dropped += 1
            rec.damaged.append(index)
            return b""
        out = frame
        if spec.truncate and self.rng.random() < spec.truncate and len(frame) > 2:
            cut = int(self.rng.integers(1, len(frame) - 1))
            out = frame[:cut] + b"\x00"
            rec.truncated += 1
            rec.damaged.append(index)
        if spec.flip and self.rng.random() < spec.flip:
            b = bytearray(out)
            bit = int(self.rng.integers(0, len(b) * 8))
            b[bit // 8] ^= 1 << (bit % 8)
            out = bytes(b)
            rec.flipped += 1
            if not rec.damaged or rec.damaged[-1] != index:
                rec.damaged.append(index)
        return out

    def incoming(self, data: bytes) -> bytes:
        """Bytes from the host after rx faults (a whole read's worth counts as one frame)."""
        spec, rec = self.spec, self.record
        if spec.rx_drop and self.rng.random() < spec.rx_drop:
            rec.rx_dropped += 1
            return b""
        if spec.rx_flip and data and self.rng.random() < spec.rx_flip:
            b = bytearray(data)
            bit = int(self.rng.integers(0, len(b) * 8))
            b[bit // 8] ^= 1 << (bit % 8)
            rec.rx_flipped += 1
            return bytes(b)
        return data

    def stalled(self, t: float) -> bool:
        s = self.spec.stall
        return s is not None and s[0] <= t < s[0] + s[1]

    def sensor_override(self, t: float, rail: float) -> float | None:
        d = self.spec.disconnect
        if d is None or t < d[0]:
            return None
        return rail if d[1] is None else d[1]

    def unplugged(self, t: float) -> bool:
        return self.spec.unplug is not None and t >= self.spec.unplug
