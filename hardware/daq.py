"""The DAQ seam: what a bench offers the control loop, in volts.

  with open_daq("twin://lab-arm") as daq:
      y = daq.read()          # potentiometer volts
      daq.write(1.5)          # command volts
  # leaving the block puts the output at 0 V and closes the device

One analog input (the angle sensor) and one analog output (the command to the
amplifier). Volts at this seam, always. The twin implements it, and so do the
serial, comedi and NI-DAQmx backends. A DAQ may also step a batch of B
independent benches (the batched twin): then `read()` returns shape (B,) and
`write()` takes shape (B,) or a scalar.
"""

from __future__ import annotations

import abc
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .clock import Clock


class DAQError(OSError):
    """A DAQ could not be opened, read or written."""


#: The longest either side of a bench may go without hearing the other before it acts, s: the
#: host waiting for a sample (`timeout` of the device-paced DAQs) and the serial bridge waiting
#: for a command before its watchdog sets 0 V (`watchdog_ms`, also the firmware's
#: WATCHDOG_MS_MAX). It bounds how long a dead or hung host leaves the output driven: the
#: lab-arm twin at the full 10 V moves 0.24 rad in the default 50 ms from rest, 1.3 rad in
#: 250 ms and 2.7 rad (into its end stop) in 500 ms; past that a "watchdog" protects nothing.
#: 500 ms is 500 control periods at 1 kHz: room for a host starved on a loaded machine.
MAX_SILENCE_S = 0.5


def check_silence(url: str, name: str, value: float, *, rate: float, unit: str = "s") -> float:
    """value (in `unit`, "s" or "ms") when it lies within [2 control periods, MAX_SILENCE_S]:
    shorter trips on every tick's ordinary jitter, longer leaves a silent side driving the arm;
    DAQError naming the range otherwise. rate: the control rate, Hz."""
    if not (0 < rate < float("inf")):
        raise DAQError(f"{url}: rate must be a finite number of Hz > 0, got {rate!r}")
    scale = 1e3 if unit == "ms" else 1.0
    low, high = 2 * scale / rate, MAX_SILENCE_S * scale
    if low > high:
        raise DAQError(f"{url}: at {rate:g} Hz no {name} fits between 2 control periods and {high:g} {unit}; "
                       f"use a rate of at least {2 / MAX_SILENCE_S:g} Hz")
    if not (low <= value <= high):
        raise DAQError(f"{url}: {name} must be within [{low:g}, {high:g}] {unit} (2 control periods at "
                       f"{rate:g} Hz to the {high:g} {unit} any side may go unheard), got {value!r}")
    return value


@dataclass(frozen=True)
class VoltageRange:
    """A closed interval of volts, [low, high]."""

    low: float = -10.0
    high: float = 10.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.low) and np.isfinite(self.high) and self.low < self.high):
            raise ValueError(
                f"voltage range must be finite with low < high, got [{self.low}, {self.high}]"
            )

    def clip(self, volts: npt.ArrayLike) -> float | np.ndarray:
        """Clamp volts into the range (scalar in, scalar out)."""
        if isinstance(volts, float):
            return min(max(volts, self.low), self.high)
        return np.clip(volts, self.low, self.high)

    def contains(self, volts: npt.ArrayLike) -> bool:
        """True when every value lies inside the range."""
        v = np.asarray(volts)
        return bool(np.all((v >= self.low) & (v <= self.high)))


class DAQ(abc.ABC):
    """One analog input and one analog output, in volts; a context manager.

    Subclasses implement `_read`, `_write` and `_close`. The base class makes
    `close()` idempotent, puts the output at 0 V before closing, and refuses
    I/O after close.
    """

    #: URL this DAQ was opened with (``twin://lab-arm``, ``serial:///dev/ttyACM0`` ...).
    url: str = ""
    #: What the analog input can report.
    input_range: VoltageRange = VoltageRange()
    #: What the analog output can produce; commands outside are clamped by the loop.
    output_range: VoltageRange = VoltageRange()

    _closed: bool = False

    # -- the contract -------------------------------------------------------------------------
    def read(self) -> float | np.ndarray:
        """Sample the analog input (potentiometer), volts; shape () or (B,)."""
        self._check_open()
        return self._read()

    def write(self, volts: npt.ArrayLike) -> None:
        """Set the analog output (amplifier command), volts; shape () or (B,)."""
        self._check_open()
        self._write(volts)

    def safe_state(self) -> bool | None:
        """Put the output in its safe state, 0 V. Harmless after close.

        Returns True when the device confirmed its output is at 0 V (it reads it back), None
        when 0 V was written but this DAQ cannot read its output back, False when it could not
        be sent (the link is lost: only the device's own watchdog can set it). Raises
        DAQError when the device is there but did not confirm it."""
        if not self._closed:
            self._write(0.0)
        return None

    def close(self) -> None:
        """Output to 0 V, then release the device. Calling it twice is harmless."""
        if self._closed:
            return
        try:
            self.safe_state()
        finally:
            self._closed = True
            self._close()

    @property
    def closed(self) -> bool:
        return self._closed

    def ground_truth(self) -> Mapping[str, float | np.ndarray] | None:
        """The true state behind the last `read()` where the DAQ knows it (twin only)."""
        return None

    def native_clock(self, period: float) -> Clock | None:
        """A clock this device paces itself (the twin's lockstep, a device's own timer), or
        None when the loop must bring a real-time clock; period in seconds."""
        return None

    def metadata(self) -> Mapping[str, object]:
        """Facts about the device worth recording in a run's log."""
        return {"url": self.url, "type": type(self).__name__}

    # -- for subclasses -------------------------------------------------------------------------
    @abc.abstractmethod
    def _read(self) -> float | np.ndarray: ...

    @abc.abstractmethod
    def _write(self, volts: npt.ArrayLike) -> None: ...

    def _close(self) -> None:  # noqa: B027 - optional hook
        """Release the device (after the output was put at 0 V)."""

    def _check_open(self) -> None:
        if self._closed:
            raise DAQError(f"{type(self).__name__} ({self.url or 'unnamed'}) is closed")

    # -- context manager ----------------------------------------------------------------------
    def __enter__(self) -> DAQ:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # last line of defence: never leave a live output behind
        try:
            if not self._closed:
                self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass
