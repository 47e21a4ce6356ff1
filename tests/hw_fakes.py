"""Stand-ins for the hardware libraries, behind the same calls the backends make.

`FakeComedi` is a module-like object with comedilib's functions and constants (the subset
`hardware.comedi_daq` uses) whose AI command writes samples into a pipe at the command's
period from a pacer thread, like the driver's buffer. `fake_nidaqmx_interpreter` is what
nidaqmx's own unit tests do: an autospec of `nidaqmx._base_interpreter.BaseInterpreter`
patched in as `nidaqmx.utils._select_interpreter`'s result, its read paced by wall time.
Both benches read back a first-order lag of the output (a little "plant"), and record every
output written.
"""

from __future__ import annotations

import os
import struct
import threading
import time
from contextlib import contextmanager
from types import SimpleNamespace
from unittest import mock


class LagBench:
    """y follows 0.5·u with a 20 ms time constant, advanced once per sample; volts."""

    def __init__(self, period: float = 1e-3) -> None:
        self.y = 0.0
        self.u = 0.0
        self.a = period / 0.02
        self.writes: list[float] = []

    def step(self) -> float:
        self.y += self.a * (0.5 * self.u - self.y)
        return self.y

    def write(self, volts: float) -> None:
        self.u = volts
        self.writes.append(volts)


class FakeComedi:
    """comedilib's Python calls over a LagBench: a 12-bit ±10 V AI, a 12-bit AO with ranges
    0: ±10 V (a card wired bipolar) and 1: 0..10 V (the PCI-1711's unipolar internal reference)."""

    COMEDI_SUBD_AI, COMEDI_SUBD_AO = 1, 2
    AREF_GROUND, AREF_COMMON, AREF_DIFF, AREF_OTHER = 0, 1, 2, 3
    TRIG_NONE, TRIG_NOW, TRIG_TIMER = 1, 2, 16
    CMDF_WAKE_EOS = 32
    SDF_LSAMPL = 0x10000000

    def __init__(self, *, present: bool = True) -> None:
        self.present = present
        self.bench = LagBench()
        self.ao_codes: list[int] = []
        self.calls: list[str] = []
        self._errno = 0
        self._pacer: threading.Thread | None = None
        self._stop = threading.Event()
        self._r = self._w = -1
        self.ranges = {1: [(-10.0, 10.0)], 2: [(-10.0, 10.0), (0.0, 10.0)]}

    # -- device ---------------------------------------------------------------------------------
    def comedi_open(self, path: str):
        self.calls.append("open")
        if not self.present:
            self._errno = 2
            return None
        self._r, self._w = os.pipe()
        return SimpleNamespace(path=path)

    def comedi_close(self, dev) -> int:
        self.calls.append("close")
        self._halt()
        for fd in (self._r, self._w):
            if fd >= 0:
                os.close(fd)
        self._r = self._w = -1
        return 0

    def comedi_errno(self) -> int:
        return self._errno

    def comedi_strerror(self, err: int) -> str:
        return os.strerror(err)

    def comedi_find_subdevice_by_type(self, dev, kind: int, start: int) -> int:
        return kind if kind in self.ranges else -1

    def comedi_get_n_ranges(self, dev, sub: int, chan: int) -> int:
        return len(self.ranges[sub]) if chan == 0 else -1

    def comedi_get_range(self, dev, sub: int, chan: int, index: int):
        lo, hi = self.ranges[sub][index]
        return SimpleNamespace(min=lo, max=hi, unit=0)

    def comedi_get_maxdata(self, dev, sub: int, chan: int) -> int:
        return 4095

    def comedi_get_subdevice_flags(self, dev, sub: int) -> int:
        return 0

    def comedi_to_phys(self, code: int, rng, maxdata: int) -> float:
        return rng.min + (rng.max - rng.min) * code / maxdata

    def comedi_from_phys(self, volts: float, rng, maxdata: int) -> int:
        return max(0, min(maxdata, round((volts - rng.min) / (rng.max - rng.min) * maxdata)))

    def comedi_data_read(self, dev, sub, chan, rng, aref):
        y = self.bench.step()
        return [1, self.comedi_from_phys(y, self.comedi_get_range(dev, 1, 0, 0), 4095)]

    def comedi_data_write(self, dev, sub, chan, rng_index, aref, code) -> int:
        self.ao_codes.append(code)
        rng = self.comedi_get_range(dev, sub, chan, rng_index)
        self.bench.write(self.comedi_to_phys(code, rng, 4095))
        self.last_ao_range = rng_index
        return 1

    # -- commands -------------------------------------------------------------------------------
    def comedi_cmd_struct(self):
        return SimpleNamespace(subdev=0, flags=0, start_src=0, start_arg=0, scan_begin_src=0, scan_begin_arg=0,
                               convert_src=0, convert_arg=0, scan_end_src=0, scan_end_arg=0, stop_src=0,
                               stop_arg=0, chanlist=None, chanlist_len=0)

    def chanlist(self, n: int) -> list[int]:
        return [0] * n

    def cr_pack(self, chan: int, rng: int, aref: int) -> int:
        return (aref << 24) | (rng << 16) | chan

    def comedi_get_cmd_generic_timed(self, dev, sub: int, cmd, n: int, period_ns: int) -> int:
        cmd.subdev, cmd.scan_begin_src, cmd.scan_begin_arg = sub, self.TRIG_TIMER, period_ns
        cmd.chanlist_len = cmd.scan_end_arg = n
        return 0

    def comedi_command_test(self, dev, cmd) -> int:
        self.calls.append("command_test")
        return 0

    def comedi_command(self, dev, cmd) -> int:
        self.calls.append("command")
        assert cmd.flags & self.CMDF_WAKE_EOS and cmd.stop_src == self.TRIG_NONE and cmd.chanlist_len == 1
        self._stop.clear()
        period = cmd.scan_begin_arg / 1e9
        rng = self.comedi_get_range(dev, 1, 0, 0)

        def pace() -> None:
            t = time.monotonic()
            while not self._stop.is_set():
                t += period
                time.sleep(max(0.0, t - time.monotonic()))
                code = self.comedi_from_phys(self.bench.step(), rng, 4095)
                try:
                    os.write(self._w, struct.pack("<H", code))
                except OSError:
                    return

        self._pacer = threading.Thread(target=pace, daemon=True)
        self._pacer.start()
        return 0

    def comedi_fileno(self, dev) -> int:
        return self._r

    def comedi_cancel(self, dev, sub: int) -> int:
        self.calls.append("cancel")
        self._halt()
        return 0

    def _halt(self) -> None:
        self._stop.set()
        if self._pacer is not None:
            self._pacer.join(timeout=1.0)
            self._pacer = None
        if self._r >= 0:  # drain what the pacer left
            os.set_blocking(self._r, False)
            try:
                while os.read(self._r, 4096):
                    pass
            except BlockingIOError:
                pass
            os.set_blocking(self._r, True)

    def last_output(self) -> float:
        """The seam volts now on the AO, given the card range of the last write."""
        return self.bench.writes[-1] if self.bench.writes else 0.0


@contextmanager
def fake_nidaqmx_interpreter(period: float = 1e-3):
    """Patch nidaqmx so Tasks talk to an autospec'd interpreter over a LagBench (no NI runtime).

    It keeps each task's state as DAQmx does: timing (on-demand until `cfg_samp_clk_timing`
    sets hardware-timed single point, on-demand again when SampTimingType is set so), running
    or not (start/stop, auto_start on an on-demand write). An on-demand write reaches the
    output at once; a hardware-timed write is held until the next AI sample-clock edge (a
    read while the AI runs), and one left when the AI (the clock) stops is never output.
    Writing to a stopped task without auto_start is DAQmx error -200479, as is a hardware-timed
    write on a stopped task. `events` records ("write", value, how), ("out", value) when a
    value reaches the output, ("stop", "ai"|"ao") and ("lost", value) for a held value dropped.
    """
    import nidaqmx.errors
    from nidaqmx._base_interpreter import BaseInterpreter
    from nidaqmx.constants import AcquisitionType, SampleTimingType

    bench = LagBench(period)
    interp = mock.create_autospec(BaseInterpreter, instance=True)
    handles = iter(range(1, 1000))
    names: dict[int, str] = {}
    kind: dict[int, str] = {}
    hwtsp: dict[int, bool] = {}
    running: dict[int, bool] = {}
    held: dict[int, float] = {}
    events: list[tuple] = []
    clock = {"next": None}

    def not_started(task):
        raise nidaqmx.errors.DaqError(f"task {names[task]!r} is not running and auto start is off", -200479)

    def create_task(name):
        h = next(handles)
        names[h] = name
        hwtsp[h], running[h] = False, False
        return h, True

    def add_chan(which):
        def add(task, *args, **kw):
            kind[task] = which
        return add

    def cfg_timing(task, rate, source, active_edge, sample_mode, samps_per_chan):
        hwtsp[task] = sample_mode == AcquisitionType.HW_TIMED_SINGLE_POINT.value

    def set_int32(task, attribute, value):
        if attribute == 0x1347:   # SampTimingType
            hwtsp[task] = value != SampleTimingType.ON_DEMAND.value

    def output(value):
        bench.write(value)
        events.append(("out", value))

    def start(task):
        running[task] = True

    def stop(task):
        if kind.get(task) == "ai":   # the sample clock stops: a held value never goes out
            for ao, v in list(held.items()):
                events.append(("lost", v))
                del held[ao]
        running[task] = False
        events.append(("stop", kind.get(task, "?")))

    def read_scalar(task, timeout):
        if not running[task]:
            if hwtsp[task]:
                not_started(task)
            return bench.step()
        now = time.monotonic()
        nxt = clock["next"] if clock["next"] is not None else now
        if nxt - now > timeout:
            raise AssertionError("fake sample clock would time out")
        time.sleep(max(0.0, nxt - now))
        clock["next"] = max(nxt, time.monotonic() - period) + period
        for ao, v in list(held.items()):   # the edge clocks out what the AO task holds
            output(v)
            del held[ao]
        return bench.step()

    def write_scalar(task, auto_start, timeout, value):
        if hwtsp[task]:
            events.append(("write", value, "hwtsp"))
            if not running[task]:
                not_started(task)
            held[task] = value
        else:
            events.append(("write", value, "on_demand"))
            if not (running[task] or auto_start):
                not_started(task)
            output(value)
        return 1

    interp.create_task.side_effect = create_task
    interp.create_ai_voltage_chan.side_effect = add_chan("ai")
    interp.create_ao_voltage_chan.side_effect = add_chan("ao")
    interp.cfg_samp_clk_timing.side_effect = cfg_timing
    interp.set_timing_attribute_int32.side_effect = set_int32
    interp.start_task.side_effect = start
    interp.stop_task.side_effect = stop
    interp.get_task_attribute_string.side_effect = lambda task, attr: names.get(task, "task")
    interp.read_analog_scalar_f64.side_effect = read_scalar
    interp.write_analog_scalar_f64.side_effect = write_scalar
    with mock.patch("nidaqmx.utils._select_interpreter", return_value=interp):
        yield SimpleNamespace(interpreter=interp, bench=bench, events=events, held=held, running=running)

try:
    from controllers import AFIRController
except ImportError:  # pragma: no cover - controllers is part of the project
    AFIRController = object


class TweakedAFIR(AFIRController):  # type: ignore[misc, valid-type]
    """Another controller class with AFIR's config fields (config_class inherited: AFIRConfig),
    so its config TOML hashes the same: the interlock must still tell it from "afir"
    ("hw_fakes:TweakedAFIR")."""

    def step(self, r, y):
        return 2.0 * super().step(r, y)


class ReturnsHuge(AFIRController):  # type: ignore[misc, valid-type]
    """A controller that commands 1e9 V whatever it sees ("hw_fakes:ReturnsHuge")."""

    def step(self, r, y):
        super().step(r, y)
        return 1e9 if isinstance(r, float) else 1e9 + 0 * r


class ReturnsRail(AFIRController):  # type: ignore[misc, valid-type]
    """A controller that commands 12 V whatever it sees: past the ±10 V seam, so clamped to the
    rail, the arm driven flat out ("hw_fakes:ReturnsRail"; 1e9 V would be refused as absurd)."""

    def step(self, r, y):
        super().step(r, y)
        return 12.0 if isinstance(r, float) else 12.0 + 0 * r


def keep_frames(emu) -> list[bytes]:
    """The list every frame an `Emulator`'s device offers from now on is appended to (before faults)."""
    frames: list[bytes] = []
    send = emu.device.send_bytes

    def keep(frame: bytes) -> None:
        frames.append(frame)
        send(frame)

    emu.device.send_bytes = keep
    return frames


def validation_stub(path, config, *, passed: bool = True):
    """A validation.json for RunConfig `config` as `srarm-twin validate` writes it (the fields
    the interlock reads: schema, verdict, controller name, rate, hashes, the run's scenario as
    its one nominal scope, MIN_VARIANTS variants, code hash and digest)."""
    import json

    from srarm_twin.experiments.experiment import prepare
    from srarm_twin.validate.interlock import (MIN_VARIANTS, SCHEMA, code_hash, config_hash, full_controller_toml,
                                      params_hash, record_digest)

    prep = prepare(config)
    sc = json.loads(json.dumps(prep.scenario.to_mapping()))
    record = {
        "schema": SCHEMA, "passed": passed, "failed": [] if passed else ["steady_state_error"],
        "controller": {"name": prep.controller_name}, "params": {"name": prep.params.name}, "rate_hz": config.rate,
        "variants": MIN_VARIANTS, "checks": [{"key": "nominal/run/steady_state_error", "passed": passed}],
        "scopes": {f"nominal/{sc['name']}": {"scenario": sc, "duration": len(prep.references) * prep.period}},
        "hashes": {"controller_config": config_hash(full_controller_toml(prep.controller_name,
                                                                         prep.controller.config_toml())),
                   "params": params_hash(prep.params.to_toml())},
        "code": code_hash(prep.controller_name)}
    record["digest"] = record_digest(record)
    path.write_text(json.dumps(record))
    return path
