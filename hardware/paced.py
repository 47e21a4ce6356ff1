"""Device-paced DAQs: the device owns the sample clock, the loop blocks on it.

  daq = open_daq("serial:///dev/ttyACM0")     # or comedi://..., nidaqmx://...
  clock = daq.native_clock(1e-3)               # a DeviceClock: tick() waits for the next sample
  clock.start(); y = daq.read(); ...; k = clock.tick()

A `PacedDAQ` implements `_begin(period)` (start acquiring), `_end()` (stop) and
`_await(timeout) -> (volts, device_tick) | None` (the latest sample, blocking for a new one).
Its `DeviceClock.tick()` fetches the next sample and returns its index counted from the
device's own tick counter, so ticks the loop was too slow for are skipped (the stale samples
are dropped, never replayed in a burst) and counted as missed, with the same
`OverrunPolicy` as the software clock. The software side becomes the watchdog: no sample
within `timeout` seconds is a `DeadlineTrip`.
"""

from __future__ import annotations

import abc
from collections.abc import Mapping

from .clock import Clock, ClockError
from .daq import DAQ, DAQError
from .realtime import DeadlineTrip, EventHook, MissCounter, OverrunPolicy, TimingStats


class PacedDAQ(DAQ):
    """A DAQ whose reads are paced by the device's clock (see the module docstring).

    rate: the sample rate the device is (or will be) set to, Hz. timeout: seconds to wait for
    a sample before the watchdog trips.
    """

    rate: float = 1000.0
    timeout: float = 0.05
    _running: bool = False
    _clocked: bool = False
    _pending: tuple[float, int] | None = None

    @abc.abstractmethod
    def _begin(self, period: float) -> None:
        """Start acquiring at period seconds (the device's clock starts at tick 0)."""

    @abc.abstractmethod
    def _end(self) -> None:
        """Stop acquiring; harmless when not running."""

    @abc.abstractmethod
    def _await(self, timeout: float) -> tuple[float, int] | None:
        """The latest sample (volts, device tick), waiting up to timeout s for a new one."""

    # -- DAQ ----------------------------------------------------------------------------------------
    def _read(self) -> float:
        if self._clocked and self._pending is not None:
            return self._pending[0]
        if not self._running:
            self.start_acquisition(1.0 / self.rate)
        return self.fetch(self.timeout)[0]

    def start_acquisition(self, period: float) -> None:
        """Start the device's clock at period s (idempotent while running at that period)."""
        if self._running and abs(period * self.rate - 1.0) < 1e-9:
            return
        if self._running:
            self.stop_acquisition()
        self._begin(period)
        self.rate = 1.0 / period
        self._running = True
        self._pending = None

    def stop_acquisition(self) -> None:
        if self._running:
            self._running = False
            self._pending = None
            self._end()

    def fetch(self, timeout: float) -> tuple[float, int]:
        """The next sample (volts, device tick); DeadlineTrip when none came within timeout."""
        sample = self._await(timeout)
        if sample is None:
            tick = self._pending[1] + 1 if self._pending else 0
            raise DeadlineTrip("no sample from the device", tick,
                               f"{self.url or type(self).__name__}: nothing within {timeout * 1e3:.0f} ms")
        self._pending = sample
        return sample

    def native_clock(self, period: float) -> Clock:
        return DeviceClock(self, period, timeout=self.timeout)

    def _close(self) -> None:
        self.stop_acquisition()

    def metadata(self) -> Mapping[str, object]:
        return {**super().metadata(), "paced_by": "device", "rate": self.rate, "timeout": self.timeout}


class DeviceClock(Clock):
    """The clock of a PacedDAQ: tick() blocks for the device's next sample; period in s.

    policy: when missed ticks (device ticks the loop skipped) end the run. on_event: hook
    (tick, "clock", "missed", detail) for each tick that skipped.
    """

    def __init__(self, daq: PacedDAQ, period: float, *, timeout: float | None = None,
                 policy: OverrunPolicy | None = None, on_event: EventHook | None = None) -> None:
        super().__init__(period)
        self.daq = daq
        self.timeout = timeout if timeout is not None else max(0.05, 10 * period)
        self.policy = policy if policy is not None else OverrunPolicy()
        self.on_event = on_event
        self.stats: TimingStats = TimingStats()
        self._t0 = 0
        self._started = False
        self._misses = MissCounter(self.policy, self.stats, "device clock")

    def start(self) -> None:
        self._k = 0
        self.stats = TimingStats()
        self._misses = MissCounter(self.policy, self.stats, "device clock")
        self.daq.start_acquisition(self.period)
        self.daq._clocked = True
        _, tick = self.daq.fetch(self.timeout)
        self._t0 = tick
        self._started = True

    def tick(self) -> int:
        if not self._started:
            raise ClockError("DeviceClock.tick() before start()")
        _, device_tick = self.daq.fetch(self.timeout)
        k = device_tick - self._t0
        if k <= self._k:  # a device that repeats a tick: wait for the next one
            _, device_tick = self.daq.fetch(self.timeout)
            k = max(device_tick - self._t0, self._k + 1)
        missed = k - self._k - 1
        self._k = k
        self.stats.ticks += 1
        if missed and self.on_event is not None:
            self.on_event(k, "clock", "missed", f"{missed} device tick(s) skipped before tick {k}")
        self._misses.note(k, missed, self.period)
        return k

    def stop(self) -> None:
        if self._started:
            self._started = False
            self.daq._clocked = False
            try:
                self.daq.stop_acquisition()
            except DAQError:
                pass
