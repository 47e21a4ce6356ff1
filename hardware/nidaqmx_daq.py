"""`nidaqmx://` — an NI-DAQmx device, hardware-timed single point.

  daq = open_daq("nidaqmx://Dev1/ai0,ao0?min=-10&max=10&terminal=rse")
  clock = daq.native_clock(1e-3)     # the AI sample clock paces the loop

Analog input: a task on the AI channel with the sample clock in hardware-timed single-point
mode (`AcquisitionType.HW_TIMED_SINGLE_POINT`) and an `AnalogSingleChannelReader`: each
`read_one_sample` returns the sample of the next clock edge, so `tick()` blocks on the
device. Analog output: by default an on-demand task with an `AnalogSingleChannelWriter`,
written right after the controller computed (as the thesis's bench did); `ao_timing=hwtsp`
clocks the output from the AI sample clock instead (jitter-free, but each command then takes
effect one tick later). NI-DAQmx reports no tick count through this API, so ticks the loop
was late for are estimated from the wall time between reads.

0 V at every end, in both modes: the output task starts on-demand and writes 0 V at open
(before the AI clock exists). With `ao_timing=hwtsp` a written value only leaves the card at
the next AI sample-clock edge, so stopping writes 0 V, reads the AI until a sample-clock edge
has passed since that write (the 0 V is out), and only then stops the tasks (stopping the AI
stops the clock); the output task then goes back to on-demand timing and writes 0 V once
more, so a later `safe_state()` or `close()` writes to a task that can still output it.

URL: nidaqmx://DEVICE/AI_CHAN,AO_CHAN (default ai0,ao0). Options: min, max (AI range, V,
±10), ao_min, ao_max (±10), terminal (default | rse | nrse | diff | pseudo_diff), rate (Hz,
1000), timeout (s, 0.05), ao_timing (on_demand | hwtsp). Needs the `nidaqmx` package and NI's
DAQmx runtime (on Linux NI's ni-daqmx driver packages).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

import numpy.typing as npt

from .daq import DAQError, VoltageRange, check_silence
from .paced import PacedDAQ
from .url import ParsedURL

TERMINALS = ("default", "rse", "nrse", "diff", "pseudo_diff")
#: DAQmx's "wait timed out" error (no sample clock edge within the timeout).
TIMEOUT_CODES = (-200474, -200284)


def _nidaqmx() -> Any:
    try:
        import nidaqmx
        import nidaqmx.errors  # noqa: F401
    except ImportError as exc:
        raise DAQError("nidaqmx:// needs the nidaqmx package: pip install nidaqmx") from exc
    return nidaqmx


class NIDAQ(PacedDAQ):
    """One AI and one AO channel of an NI-DAQmx device; see the module docstring."""

    def __init__(self, device: str, ai: str = "ai0", ao: str = "ao0", *, ai_min: float = -10.0,
                 ai_max: float = 10.0, ao_min: float = -10.0, ao_max: float = 10.0, terminal: str = "default",
                 rate: float = 1000.0, timeout: float = 0.05, ao_timing: str = "on_demand", url: str = "") -> None:
        if terminal not in TERMINALS:
            raise DAQError(f"terminal must be one of {', '.join(TERMINALS)}, got {terminal!r}")
        if ao_timing not in ("on_demand", "hwtsp"):
            raise DAQError(f"ao_timing must be 'on_demand' or 'hwtsp', got {ao_timing!r}")
        check_silence(url or f"nidaqmx://{device}", "timeout", timeout, rate=rate)
        nidaqmx = self._ni = _nidaqmx()
        from nidaqmx.constants import TerminalConfiguration
        from nidaqmx.stream_readers import AnalogSingleChannelReader
        from nidaqmx.stream_writers import AnalogSingleChannelWriter

        self.device, self.ai_chan, self.ao_chan = device, f"{device}/{ai}", f"{device}/{ao}"
        self.url = url or f"nidaqmx://{device}/{ai},{ao}"
        self.rate, self.timeout, self.ao_timing = float(rate), float(timeout), ao_timing
        self.input_range = VoltageRange(ai_min, ai_max)
        self.output_range = VoltageRange(ao_min, ao_max)
        self.ai_task = self.ao_task = None
        self._count = 0
        self._last_ns = 0
        term = {"default": TerminalConfiguration.DEFAULT, "rse": TerminalConfiguration.RSE,
                "nrse": TerminalConfiguration.NRSE, "diff": TerminalConfiguration.DIFF,
                "pseudo_diff": TerminalConfiguration.PSEUDO_DIFF}[terminal]
        try:
            self.ai_task = nidaqmx.Task("srarm-ai")
            self.ai_task.ai_channels.add_ai_voltage_chan(self.ai_chan, terminal_config=term,
                                                         min_val=ai_min, max_val=ai_max)
            self.ao_task = nidaqmx.Task("srarm-ao")
            self.ao_task.ao_channels.add_ao_voltage_chan(self.ao_chan, min_val=ao_min, max_val=ao_max)
            self.reader = AnalogSingleChannelReader(self.ai_task.in_stream)
            # on-demand until _begin clocks it (hwtsp): 0 V before anything else, in both modes
            self.writer = AnalogSingleChannelWriter(self.ao_task.out_stream, auto_start=True)
            self.writer.write_one_sample(0.0, timeout=self.timeout)
        except nidaqmx.errors.DaqNotFoundError as exc:
            self._abandon()
            raise DAQError(f"{self.url}: the NI-DAQmx runtime is not installed ({exc})") from exc
        except nidaqmx.errors.DaqError as exc:
            self._abandon()
            raise DAQError(f"{self.url}: {exc}") from exc

    def _abandon(self) -> None:
        for task in (self.ai_task, self.ao_task):
            if task is not None:
                try:
                    task.close()
                except Exception:  # noqa: BLE001 - already failing
                    pass
        self._closed = True

    # -- PacedDAQ -----------------------------------------------------------------------------------
    def _begin(self, period: float) -> None:
        from nidaqmx.constants import AcquisitionType

        rate = 1.0 / period
        try:
            self.ai_task.timing.cfg_samp_clk_timing(rate, sample_mode=AcquisitionType.HW_TIMED_SINGLE_POINT)
            if self.ao_timing == "hwtsp":
                self.ao_task.timing.cfg_samp_clk_timing(rate, source=f"/{self.device}/ai/SampleClock",
                                                        sample_mode=AcquisitionType.HW_TIMED_SINGLE_POINT)
                self.writer.auto_start = False
                self.ao_task.start()
            self.ai_task.start()
        except self._ni.errors.DaqError as exc:
            if self.ao_timing == "hwtsp":   # leave an output task that can still write 0 V
                try:
                    self.ao_task.stop()
                except self._ni.errors.DaqError:
                    pass
                self._on_demand_zero()
            raise DAQError(f"{self.url}: cannot start hardware-timed single point at {rate:g} Hz: {exc}") from exc
        self._count = -1
        self._last_ns = 0

    def _end(self) -> None:
        errors = self._ni.errors.DaqError
        if self.ao_timing == "hwtsp":
            try:  # 0 V, then sample-clock edges until it is out: the first read may return a
                # sample taken before the write (a late loop), the second waits for the edge after it
                self.writer.write_one_sample(0.0, timeout=self.timeout)
                for _ in range(2):
                    self.reader.read_one_sample(timeout=max(self.timeout, 2.0 / self.rate))
            except errors:
                pass
        for task in (self.ai_task, self.ao_task) if self.ao_timing == "hwtsp" else (self.ai_task,):
            try:
                task.stop()
            except errors:
                pass
        if self.ao_timing == "hwtsp":
            self._on_demand_zero()

    def _on_demand_zero(self) -> None:
        """The stopped output task back to on-demand timing, and 0 V written through it now."""
        from nidaqmx.constants import SampleTimingType

        try:
            self.ao_task.timing.samp_timing_type = SampleTimingType.ON_DEMAND
            self.writer.auto_start = True
            self.writer.write_one_sample(0.0, timeout=self.timeout)
        except self._ni.errors.DaqError:
            pass

    def _await(self, timeout: float) -> tuple[float, int] | None:
        try:
            v = self.reader.read_one_sample(timeout=timeout)
        except self._ni.errors.DaqError as exc:
            if getattr(exc, "error_code", None) in TIMEOUT_CODES:
                return None
            raise DAQError(f"{self.url}: read failed: {exc}") from exc
        now = time.monotonic_ns()
        if self._count < 0:
            self._count = 0
        else:
            self._count += max(1, round((now - self._last_ns) * self.rate / 1e9))
        self._last_ns = now
        return float(v), self._count

    def _write(self, volts: npt.ArrayLike) -> None:
        v = float(volts)
        v = min(max(v, self.output_range.low), self.output_range.high) if v == v else 0.0
        try:
            self.writer.write_one_sample(v, timeout=self.timeout)
        except self._ni.errors.DaqError as exc:
            raise DAQError(f"{self.url}: write failed: {exc}") from exc

    def _close(self) -> None:
        try:
            super()._close()
        finally:
            for task in (self.ai_task, self.ao_task):
                try:
                    task.close()
                except Exception:  # noqa: BLE001 - closing what may be gone
                    pass

    def metadata(self) -> Mapping[str, object]:
        return {**super().metadata(), "ai": self.ai_chan, "ao": self.ao_chan, "ao_timing": self.ao_timing,
                "nidaqmx": getattr(self._ni, "__version__", "?")}


def open_nidaqmx(url: ParsedURL) -> NIDAQ:
    """nidaqmx://Dev1/ai0,ao0?min=-10&max=10&ao_min=-10&ao_max=10&terminal=rse&rate=1000."""
    known = {"min", "max", "ao_min", "ao_max", "terminal", "rate", "timeout", "ao_timing"}
    unknown = set(url.options) - known
    if unknown:
        raise DAQError(f"{url.text!r}: unknown option(s) {', '.join(sorted(unknown))}; known: {', '.join(sorted(known))}")
    device, _, chans = url.target.partition("/")
    if not device:
        raise DAQError(f"{url.text!r} names no device; expected nidaqmx://Dev1/ai0,ao0")
    ai, _, ao = (chans or "ai0,ao0").partition(",")
    o = url.option
    try:
        return NIDAQ(device, ai or "ai0", ao or "ao0", ai_min=float(o("min", "-10")), ai_max=float(o("max", "10")),
                     ao_min=float(o("ao_min", "-10")), ao_max=float(o("ao_max", "10")),
                     terminal=o("terminal", "default"), rate=float(o("rate", "1000")),
                     timeout=float(o("timeout", "0.05")), ao_timing=o("ao_timing", "on_demand"), url=url.text)
    except ValueError as exc:
        raise DAQError(f"{url.text!r}: {exc}") from exc
