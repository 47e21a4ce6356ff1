"""One contract for every DAQ backend: the twin, the emulator over a pty (serial://), comedi
behind a fake comedilib, and NI-DAQmx behind a substituted interpreter.

Each backend comes with a probe of what its device is outputting right now (the twin's
actuator, the emulator's DAC, the fake card's last analog write), read independently of the
DAQ object under test.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Callable, Iterator

import numpy as np
import pytest

from hardware import DAQ, OverrunPolicy, RealTimeClock, open_daq, parse_daq_url
from srarm_twin.experiments.loop import run_loop
from srarm_twin.core.params import load_params
from srarm_twin.plant.daq import open_twin_daq

from hw_fakes import FakeComedi, fake_nidaqmx_interpreter

PERIOD = 1e-3


@dataclasses.dataclass
class Bench:
    daq: DAQ
    output: Callable[[], float]   # the volts the device is putting out now
    lsb: float                    # the output's resolution, V

    def at_zero(self) -> bool:
        """0 V within half a code: a 12-bit ±10 V converter with 4095 as its top code has no
        code for 0 V exactly (2047 and 2048 are ∓2.44 mV)."""
        return abs(self.output()) <= self.lsb / 2


def _twin() -> Iterator[Bench]:
    daq = open_twin_daq("lab-arm", PERIOD)
    chain = daq.twin.chain
    yield Bench(daq, lambda: float(daq.twin.data.ctrl[0]) / chain.ctrl_gain - chain.amp_offset, 20 / 4096)
    daq.close()


def _emulator() -> Iterator[Bench]:
    from srarm_twin.plant.emulator import Emulator

    emu = Emulator(load_params("lab-arm")).start()
    daq = open_daq(f"{emu.url}?timeout=0.5&watchdog_ms=200")
    yield Bench(daq, lambda: emu.device.output, 1e-6)
    daq.close()
    emu.close()


def _comedi() -> Iterator[Bench]:
    from hardware.comedi_daq import open_comedi

    fake = FakeComedi()
    daq = open_comedi(parse_daq_url("comedi:///dev/comedi0?ai=0&ao=0&ao_range=0&timeout=0.5"), lib=fake)
    yield Bench(daq, fake.last_output, 20 / 4095)
    daq.close()


def _nidaqmx() -> Iterator[Bench]:
    pytest.importorskip("nidaqmx")
    with fake_nidaqmx_interpreter(PERIOD) as ni:
        daq = open_daq("nidaqmx://Dev1/ai0,ao0?timeout=0.5")
        yield Bench(daq, lambda: ni.bench.writes[-1] if ni.bench.writes else 0.0, 1e-9)
        daq.close()


BACKENDS = {"twin": _twin, "emulator": _emulator, "comedi": _comedi, "nidaqmx": _nidaqmx}


@pytest.fixture(params=[pytest.param(name, marks=pytest.mark.realtime) if name == "emulator" else name
                        for name in BACKENDS])
def bench(request) -> Iterator[Bench]:
    yield from BACKENDS[request.param]()


def clock_of(daq: DAQ):
    clock = daq.native_clock(PERIOD)
    if clock is None:
        return RealTimeClock(PERIOD)
    if hasattr(clock, "policy"):
        clock.policy = OverrunPolicy.never()   # this machine is shared: timing is not under test here
    return clock


class Const:
    def __init__(self, value: float, fail_at: int | None = None) -> None:
        self.dt, self.value, self.fail_at, self.k, self.state = PERIOD, value, fail_at, 0, {}

    def step(self, r, y):
        if self.k == self.fail_at:
            raise ArithmeticError("controller failed")
        self.k += 1
        return self.value


def test_read_within_the_deadline(bench):
    clock = clock_of(bench.daq)
    clock.start()
    ys = []
    for _ in range(20):
        ys.append(bench.daq.read())   # a device-paced DAQ raises DeadlineTrip past its timeout
        clock.tick()
    clock.stop()
    assert all(isinstance(y, float) and np.isfinite(y) for y in ys)
    assert all(bench.daq.input_range.contains(y) for y in ys)


def test_commands_are_clamped_into_the_output_range(bench):
    result = run_loop(Const(50.0), bench.daq, clock_of(bench.daq), np.zeros(30), recorder=(rec := Recorder()))
    assert result.completed
    high = bench.daq.output_range.high
    assert max(rec.commands) == high and min(rec.commands) == high
    assert bench.at_zero()            # and back to 0 V at the end


def test_safe_state_gives_zero_volts(bench):
    clock = clock_of(bench.daq)
    clock.start()
    bench.daq.read()
    bench.daq.write(3.0)
    for _ in range(5):
        clock.tick()
        bench.daq.read()
    assert bench.output() == pytest.approx(3.0, abs=bench.lsb)
    bench.daq.safe_state()
    assert bench.at_zero()
    clock.stop()


def test_close_twice_is_harmless_and_leaves_zero_volts(bench):
    bench.daq.close()
    bench.daq.close()
    assert bench.daq.closed and bench.at_zero()
    with pytest.raises(OSError, match="closed"):
        bench.daq.read()


def test_zero_volts_after_an_exception_in_the_controller(bench):
    with pytest.raises(ArithmeticError):
        run_loop(Const(2.0, fail_at=15), bench.daq, clock_of(bench.daq), np.zeros(100))
    assert bench.at_zero()


class Recorder:
    def __init__(self) -> None:
        self.commands: list[float] = []

    def record(self, tick, r, y, u, state, truth):
        self.commands.append(float(u))

    def stopped(self, tick, reason, detail):
        pass


def test_comedi_unipolar_output_is_configurable_and_warned_about():
    from hardware.comedi_daq import UnipolarOutputWarning, open_comedi

    fake = FakeComedi()
    with pytest.warns(UnipolarOutputWarning, match="negative commands are clamped"):
        daq = open_comedi(parse_daq_url("comedi:///dev/comedi0?ao_range=1"), lib=fake)
    assert (daq.output_range.low, daq.output_range.high) == (0.0, 10.0)
    daq.write(-4.0)
    assert fake.ao_codes[-1] == 0
    daq.close()
    # a level shifter after the card (seam = 2 * card - 10 V): bipolar again, 0 V is 5 V at the card
    fake = FakeComedi()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        daq = open_comedi(parse_daq_url("comedi:///dev/comedi0?ao_range=1&ao_gain=2&ao_offset=-10"), lib=fake)
    assert (daq.output_range.low, daq.output_range.high) == (-10.0, 10.0)
    daq.safe_state()
    assert fake.ao_codes[-1] in (2047, 2048)
    daq.write(-10.0)
    assert fake.ao_codes[-1] == 0
    assert daq.metadata()["ao_gain"] == 2.0
    daq.close()


def test_comedi_writes_zero_volts_at_open():
    """The card holds its last output (or its power-on code) until written: opening writes 0 V
    at the seam first, whatever the front end (a level shifter: 5 V at the card)."""
    from hardware.comedi_daq import open_comedi

    for url, card_volts in [("comedi:///dev/comedi0?ao_range=0", 0.0),
                            ("comedi:///dev/comedi0?ao_range=1&ao_gain=2&ao_offset=-10", 5.0)]:
        fake = FakeComedi()
        fake.bench.u = 7.0     # what the card held from before
        daq = open_comedi(parse_daq_url(url), lib=fake)
        assert len(fake.ao_codes) == 1 and fake.ao_codes[0] in (2047, 2048)
        assert fake.last_output() == pytest.approx(card_volts, abs=20 / 4095)
        daq.close()


def test_comedi_device_paced_command_is_set_up_as_comedilib_expects():
    from hardware.comedi_daq import open_comedi

    fake = FakeComedi()
    daq = open_comedi(parse_daq_url("comedi:///dev/comedi0"), lib=fake)
    clock = clock_of(daq)
    clock.start()
    for _ in range(5):
        clock.tick()
    clock.stop()
    daq.close()
    assert fake.calls[:1] == ["open"] and "command" in fake.calls and "cancel" in fake.calls
    assert fake.calls[-1] == "close"


def test_comedi_no_device_is_one_clear_error():
    from hardware.comedi_daq import open_comedi

    with pytest.raises(OSError, match=r"cannot open /dev/comedi0: No such file or directory.*modprobe"):
        open_comedi(parse_daq_url("comedi:///dev/comedi0"), lib=FakeComedi(present=False))
    with pytest.raises(OSError, match="unknown option"):
        open_comedi(parse_daq_url("comedi:///dev/comedi0?chan=1"), lib=FakeComedi())


def test_real_comedilib_imports_and_reports_no_device():
    from hardware.comedi_daq import import_comedi

    try:
        lib = import_comedi()
    except OSError:
        pytest.skip("python3-comedilib (Debian) is not installed")
    assert hasattr(lib, "comedi_open") and hasattr(lib, "comedi_get_cmd_generic_timed")
    with pytest.raises(OSError, match="cannot open /dev/comedi_srarm_absent"):
        open_daq("comedi:///dev/comedi_srarm_absent")


def test_nidaqmx_runs_hardware_timed_single_point():
    pytest.importorskip("nidaqmx")
    from nidaqmx.constants import AcquisitionType

    with fake_nidaqmx_interpreter(PERIOD) as ni:
        daq = open_daq("nidaqmx://Dev1/ai3,ao1?min=-5&max=5")
        clock = clock_of(daq)
        clock.start()
        clock.tick()
        clock.stop()
        daq.close()
        calls = ni.interpreter.mock_calls
    names = [c[0] for c in calls]
    chans = [c.args[1] for c in calls if c[0] in ("create_ai_voltage_chan", "create_ao_voltage_chan")]
    assert chans == ["Dev1/ai3", "Dev1/ao1"]
    timing = [c for c in calls if c[0] == "cfg_samp_clk_timing"]
    assert timing and timing[0].args[1] == 1000.0 and timing[0].args[4] == AcquisitionType.HW_TIMED_SINGLE_POINT.value
    assert names.index("start_task") < names.index("read_analog_scalar_f64")
    assert names.count("clear_task") == 2
    assert daq.input_range.high == 5.0


def test_nidaqmx_without_the_runtime_is_one_clear_error():
    pytest.importorskip("nidaqmx")
    try:
        open_daq("nidaqmx://Dev1/ai0,ao0").close()
    except OSError as exc:
        assert "NI-DAQmx runtime is not installed" in str(exc) or "Dev1" in str(exc)
    else:
        pytest.skip("an NI-DAQmx runtime with a Dev1 is installed here")


def test_nidaqmx_hwtsp_output_is_clocked_out_at_zero_volts_before_its_clock_stops():
    """ao_timing=hwtsp: a write leaves the card only at the next AI sample-clock edge. 0 V goes
    out at open (on demand, before there is a clock); at the end the last value written before
    the tasks stop is 0 V and an edge clocked it out before the AI (the clock) stopped; close()
    then writes 0 V on demand to the stopped task without an error."""
    pytest.importorskip("nidaqmx")
    with fake_nidaqmx_interpreter(PERIOD) as ni:
        daq = open_daq("nidaqmx://Dev1/ai0,ao0?ao_timing=hwtsp&timeout=0.5")
        assert ni.events[:2] == [("write", 0.0, "on_demand"), ("out", 0.0)]
        result = run_loop(Const(3.0), daq, clock_of(daq), np.zeros(20))
        assert result.completed
        assert ("write", 3.0, "hwtsp") in ni.events and ("out", 3.0) in ni.events   # on the sample clock
        stopped = ni.events.index(("stop", "ai"))
        before = ni.events[:stopped]
        last_write = max(i for i, e in enumerate(before) if e[0] == "write")
        assert before[last_write][1] == 0.0 and ("out", 0.0) in before[last_write:]
        assert [e for e in before if e[0] == "out"][-1] == ("out", 0.0)
        assert not any(e[0] == "lost" for e in ni.events) and ni.bench.writes[-1] == 0.0
        daq.close()
        assert ni.events[-1] == ("out", 0.0) and ni.bench.writes[-1] == 0.0
        # closed while the clock still runs (an exception path): the same 0 V out before the stop
        daq = open_daq("nidaqmx://Dev1/ai0,ao0?ao_timing=hwtsp&timeout=0.5")
        clock = clock_of(daq)
        clock.start()
        daq.read()
        daq.write(2.0)
        clock.tick()
        n = len(ni.events)
        daq.close()
        tail = ni.events[n:]
        assert ("out", 2.0) in ni.events and not any(e[0] == "lost" for e in tail)
        assert [e for e in tail[:tail.index(("stop", "ai"))] if e[0] == "out"][-1] == ("out", 0.0)
        assert ni.bench.writes[-1] == 0.0
