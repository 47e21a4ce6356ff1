"""`comedi://` — a comedi card (the thesis's Advantech PCI-1711) through Debian's comedilib.

  daq = open_daq("comedi:///dev/comedi0?ai=0&ao=0&aref=ground&range=0&ao_range=1&ao_gain=2&ao_offset=-10")
  clock = daq.native_clock(1e-3)     # an analog-input command paces the loop

Analog input: a comedi command on the AI subdevice, one channel, one scan per period, the
driver waking the reader at every scan (CMDF_WAKE_EOS); `tick()` blocks in read(2) on the
device file until the next sample, drops samples the loop was too slow for and counts them.
Analog output: `comedi_data_write` on demand, right after the controller computed, as the
thesis's bench did; 0 V is written at open, before anything else. The card holds its last
value if this process dies (see hardware/README.md: the rig needs an enable relay or a
hardware watchdog).

**The PCI-1711's analog outputs are unipolar** (0-5 V or 0-10 V from the internal reference;
bipolar only when wired to an external reference). The output range is therefore
configurable: `ao_range` picks the card's range by index, and `ao_gain`, `ao_offset` describe
the analog front end after the card, seam volts = ao_gain * card volts + ao_offset. With a
level shifter that maps 0-10 V to ±10 V, use `ao_range=1&ao_gain=2&ao_offset=-10`; then the
safe state 0 V is 5 V at the card. Without one (the default, gain 1, offset 0) the output range
is the card's [0, 10] V, negative commands are clamped to 0 V, and opening warns about it.

URL options: ai, ao (channels, 0), aref (ground | common | diff | other), range (AI range
index, 0 = ±10 V on the PCI-1711), ao_range (0), ao_gain (1), ao_offset (0 V), rate (Hz,
1000), timeout (s, 0.05), clock (device | software: no AI command, single reads, the loop
brings a RealTimeClock).

Python binding: Debian's `python3-comedilib` (``from comedi import comedi``). A virtual
environment without system site packages does not see it, so `import_comedi()` also loads it
from Debian's dist-packages directory.
"""

from __future__ import annotations

import importlib
import os
import select
import sys
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy.typing as npt

from .clock import Clock
from .daq import DAQError, VoltageRange, check_silence
from .paced import PacedDAQ
from .url import ParsedURL

DEBIAN_DIST_PACKAGES = ("/usr/lib/python3/dist-packages",)
AREFS = ("ground", "common", "diff", "other")


class UnipolarOutputWarning(UserWarning):
    """The analog output cannot go below 0 V at the seam: negative commands will be clamped."""


def import_comedi() -> Any:
    """The SWIG module of comedilib: ``from comedi import comedi`` (the import quirk of
    python3-comedilib), falling back to Debian's dist-packages; DAQError when absent."""
    try:
        from comedi import comedi as lib  # type: ignore[import-not-found]
        return lib
    except ImportError:
        pass
    for base in DEBIAN_DIST_PACKAGES:
        if (Path(base) / "comedi" / "comedi.py").is_file():
            sys.path.append(base)
            try:
                sys.modules.pop("comedi", None)
                return importlib.import_module("comedi.comedi")
            except ImportError:
                continue
            finally:
                sys.path.remove(base)
    raise DAQError("comedi:// needs comedilib's Python binding: apt-get install python3-comedilib")


class ComediDAQ(PacedDAQ):
    """One AI and one AO channel of a comedi device; see the module docstring.

    lib: the comedi module (`import_comedi()`, or a fake with the same calls in tests).
    """

    def __init__(self, lib: Any, path: str, *, ai: int = 0, ao: int = 0, aref: str = "ground", ai_range: int = 0,
                 ao_range: int = 0, ao_gain: float = 1.0, ao_offset: float = 0.0, rate: float = 1000.0,
                 timeout: float = 0.05, clock: str = "device", url: str = "") -> None:
        if aref not in AREFS:
            raise DAQError(f"aref must be one of {', '.join(AREFS)}, got {aref!r}")
        if clock not in ("device", "software"):
            raise DAQError(f"clock must be 'device' or 'software', got {clock!r}")
        if ao_gain == 0:
            raise DAQError("ao_gain must not be 0")
        check_silence(url or f"comedi://{path}", "timeout", timeout, rate=rate)
        self.lib, self.path = lib, path
        self.url = url or f"comedi://{path}"
        self.ai, self.ao, self.aref_name = ai, ao, aref
        self.aref = getattr(lib, f"AREF_{aref.upper()}")
        self.ai_range_index, self.ao_range_index = ai_range, ao_range
        self.ao_gain, self.ao_offset = float(ao_gain), float(ao_offset)
        self.rate, self.timeout, self.clock_mode = float(rate), float(timeout), clock
        self._buffer = b""
        self._count = 0
        self._cmd = self._chanlist = None
        self.dev = lib.comedi_open(path)
        if self.dev is None:
            err = lib.comedi_errno()
            self._closed = True
            raise DAQError(f"cannot open {path}: {lib.comedi_strerror(err)} (errno {err}); is the driver "
                           "loaded (modprobe adv_pci1710) and the board attached (comedi_config)?")
        try:
            self.ai_sub = self._subdevice(lib.COMEDI_SUBD_AI, "analog input")
            self.ao_sub = self._subdevice(lib.COMEDI_SUBD_AO, "analog output")
            self.ai_rng = self._range(self.ai_sub, ai, ai_range, "range")
            self.ao_rng = self._range(self.ao_sub, ao, ao_range, "ao_range")
            self.ai_max = lib.comedi_get_maxdata(self.dev, self.ai_sub, ai)
            self.ao_max = lib.comedi_get_maxdata(self.dev, self.ao_sub, ao)
            flags = lib.comedi_get_subdevice_flags(self.dev, self.ai_sub)
            self.sample_bytes = 4 if flags >= 0 and flags & lib.SDF_LSAMPL else 2
        except BaseException:
            lib.comedi_close(self.dev)
            self._closed = True
            raise
        self.input_range = VoltageRange(self.ai_rng.min, self.ai_rng.max)
        ends = sorted((self.ao_gain * self.ao_rng.min + self.ao_offset, self.ao_gain * self.ao_rng.max + self.ao_offset))
        self.output_range = VoltageRange(*ends)
        self.unipolar = self.output_range.low >= 0.0
        if self.unipolar:
            warnings.warn(f"{self.url}: the analog output range is [{ends[0]:g}, {ends[1]:g}] V: negative "
                          "commands are clamped; wire a level shifter and set ao_gain/ao_offset "
                          "(see hardware/README.md)", UnipolarOutputWarning, stacklevel=3)
        if not self.output_range.low <= 0.0 <= self.output_range.high:
            lib.comedi_close(self.dev)
            self._closed = True
            raise DAQError(f"{self.url}: the output range [{ends[0]:g}, {ends[1]:g}] V does not contain 0 V, "
                           "the safe state; check ao_gain and ao_offset")
        try:  # 0 V before anything else: the card holds whatever it output last (or its power-on code)
            self._write(0.0)
        except BaseException:
            lib.comedi_close(self.dev)
            self._closed = True
            raise

    def _subdevice(self, kind: int, name: str) -> int:
        sub = self.lib.comedi_find_subdevice_by_type(self.dev, kind, 0)
        if sub is None or sub < 0:
            raise DAQError(f"{self.path} has no {name} subdevice")
        return sub

    def _range(self, sub: int, chan: int, index: int, option: str) -> Any:
        n = self.lib.comedi_get_n_ranges(self.dev, sub, chan)
        if n is None or n < 0:
            raise DAQError(f"{self.path}: channel {chan} of subdevice {sub} does not exist")
        if not 0 <= index < n:
            raise DAQError(f"{self.path}: {option}={index} is out of range, the channel has ranges 0..{n - 1}")
        return self.lib.comedi_get_range(self.dev, sub, chan, index)

    # -- conversions --------------------------------------------------------------------------------
    def _to_volts(self, code: int) -> float:
        return float(self.lib.comedi_to_phys(code, self.ai_rng, self.ai_max))

    def _card_code(self, seam_volts: float) -> int:
        card = (seam_volts - self.ao_offset) / self.ao_gain
        return int(self.lib.comedi_from_phys(card, self.ao_rng, self.ao_max))

    # -- PacedDAQ -----------------------------------------------------------------------------------
    def native_clock(self, period: float) -> Clock | None:
        if self.clock_mode == "software":
            return None
        return super().native_clock(period)

    def _read(self) -> float:
        if self.clock_mode == "software":
            ret, code = self.lib.comedi_data_read(self.dev, self.ai_sub, self.ai, self.ai_range_index, self.aref)
            if ret < 0:
                raise DAQError(f"{self.url}: comedi_data_read failed: {self._error()}")
            return self._to_volts(code)
        return super()._read()

    def _begin(self, period: float) -> None:
        lib = self.lib
        period_ns = round(period * 1e9)
        cmd = lib.comedi_cmd_struct()
        ret = lib.comedi_get_cmd_generic_timed(self.dev, self.ai_sub, cmd, 1, period_ns)
        if ret < 0:
            raise DAQError(f"{self.url}: the AI subdevice cannot run timed commands: {self._error()}; "
                           "use ?clock=software")
        chanlist = lib.chanlist(1)
        chanlist[0] = lib.cr_pack(self.ai, self.ai_range_index, self.aref)
        cmd.chanlist = chanlist
        cmd.chanlist_len = 1
        cmd.scan_end_arg = 1
        cmd.stop_src = lib.TRIG_NONE
        cmd.stop_arg = 0
        cmd.flags |= lib.CMDF_WAKE_EOS
        for _ in range(2):
            ret = lib.comedi_command_test(self.dev, cmd)
            if ret < 0:
                raise DAQError(f"{self.url}: comedi_command_test failed: {self._error()}")
        if ret != 0:
            raise DAQError(f"{self.url}: the driver would not accept the AI command (command_test returned {ret})")
        if cmd.scan_begin_arg != period_ns:
            raise DAQError(f"{self.url}: the card's timer gives a scan period of {cmd.scan_begin_arg} ns, "
                           f"asked for {period_ns} ns; pick a rate the card can make")
        self._cmd, self._chanlist = cmd, chanlist   # keep them alive while the command runs
        self._buffer, self._count = b"", 0
        if lib.comedi_command(self.dev, cmd) < 0:
            raise DAQError(f"{self.url}: comedi_command failed: {self._error()}")
        self._fd = lib.comedi_fileno(self.dev)

    def _end(self) -> None:
        self.lib.comedi_cancel(self.dev, self.ai_sub)
        self._cmd = self._chanlist = None

    def _await(self, timeout: float) -> tuple[float, int] | None:
        ready, _, _ = select.select([self._fd], [], [], timeout)
        if not ready:
            return None
        try:
            data = os.read(self._fd, 64 * self.sample_bytes)
        except OSError as exc:
            raise DAQError(f"{self.url}: reading the AI command failed ({exc}); a buffer overflow means the "
                           "loop fell far behind the card") from exc
        if not data:
            raise DAQError(f"{self.url}: the AI command ended (end of file on the device)")
        data = self._buffer + data
        n = len(data) // self.sample_bytes
        self._buffer = data[n * self.sample_bytes:]
        if n == 0:
            return self._await(timeout)
        last = data[(n - 1) * self.sample_bytes:n * self.sample_bytes]
        self._count += n
        return self._to_volts(int.from_bytes(last, "little")), self._count - 1

    def _write(self, volts: npt.ArrayLike) -> None:
        v = float(volts)
        v = min(max(v, self.output_range.low), self.output_range.high) if v == v else 0.0
        ret = self.lib.comedi_data_write(self.dev, self.ao_sub, self.ao, self.ao_range_index, self.aref,
                                         self._card_code(v))
        if ret < 0:
            raise DAQError(f"{self.url}: comedi_data_write failed: {self._error()}")

    def _close(self) -> None:
        try:
            super()._close()
        finally:
            self.lib.comedi_close(self.dev)

    def _error(self) -> str:
        return str(self.lib.comedi_strerror(self.lib.comedi_errno()))

    def metadata(self) -> Mapping[str, object]:
        return {**super().metadata(), "ai": self.ai, "ao": self.ao, "aref": self.aref_name,
                "ai_range": [self.ai_rng.min, self.ai_rng.max], "ao_card_range": [self.ao_rng.min, self.ao_rng.max],
                "ao_gain": self.ao_gain, "ao_offset": self.ao_offset, "output_range": [self.output_range.low,
                                                                                     self.output_range.high],
                "unipolar_output": self.unipolar, "clock": self.clock_mode}


def open_comedi(url: ParsedURL, *, lib: Any = None) -> ComediDAQ:
    """comedi:///dev/comedi0?ai=0&ao=0&aref=ground&range=0&ao_range=0&ao_gain=1&ao_offset=0&rate=1000."""
    known = {"ai", "ao", "aref", "range", "ao_range", "ao_gain", "ao_offset", "rate", "timeout", "clock"}
    unknown = set(url.options) - known
    if unknown:
        raise DAQError(f"{url.text!r}: unknown option(s) {', '.join(sorted(unknown))}; known: {', '.join(sorted(known))}")
    o = url.option
    try:
        return ComediDAQ(lib if lib is not None else import_comedi(), url.target or "/dev/comedi0",
                         ai=int(o("ai", "0")), ao=int(o("ao", "0")), aref=o("aref", "ground"),
                         ai_range=int(o("range", "0")), ao_range=int(o("ao_range", "0")),
                         ao_gain=float(o("ao_gain", "1")), ao_offset=float(o("ao_offset", "0")),
                         rate=float(o("rate", "1000")), timeout=float(o("timeout", "0.05")),
                         clock=o("clock", "device"), url=url.text)
    except ValueError as exc:
        raise DAQError(f"{url.text!r}: {exc}") from exc
