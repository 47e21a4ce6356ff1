"""What a hardware run tells off a terminal: its progress, a line per 5 % of the run's seconds
(it lasts its wall time on the real-time clock); and, stopped by missed deadlines, that and what
to do (a DAQ that takes 3 ms to read cannot keep a 1 kHz clock, whatever the machine's load)."""

from __future__ import annotations

import time

import pytest

from hardware import register_daq_scheme
from srarm_twin.cli import EXIT_STOPPED, main
from srarm_twin.plant.daq import TwinDAQ, open_twin_daq


class WallClockTwin(TwinDAQ):
    """The twin on the software real-time clock, as a bench without a clock of its own."""

    def native_clock(self, period):
        return None


class SlowTwin(WallClockTwin):
    """... and 3 ms a reading."""

    def _read(self):
        time.sleep(3e-3)
        return super()._read()


@pytest.mark.realtime
def test_a_run_stopped_by_missed_ticks_says_why_and_what_helps(tmp_path, capsys) -> None:
    register_daq_scheme("slowtwin", lambda url: SlowTwin(open_twin_daq("lab-arm", 1e-3).twin, url=url.text))
    code = main(["hw", "run", "--daq", "slowtwin://lab-arm", "--preset", "lab-arm", "--scenario", "step",
                 "--duration", "2", "--no-plots", "--estop-keys", "", "--override-interlock", "--watchdog", "off",
                 "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == EXIT_STOPPED and "stopped by the safety layer" in err and "ticks missed" in err
    assert "did not keep 1000 Hz" in err and "hw lateness" in err and "--max-miss-rate" in err


@pytest.mark.realtime
def test_a_run_off_a_terminal_prints_its_progress(tmp_path, capsys) -> None:
    register_daq_scheme("wallclocktwin", lambda url: WallClockTwin(open_twin_daq("lab-arm", 1e-3).twin, url=url.text))
    code = main(["hw", "run", "--daq", "wallclocktwin://lab-arm", "--preset", "lab-arm", "--scenario", "step",
                 "--duration", "2.5", "--no-plots", "--estop-keys", "", "--override-interlock", "--watchdog", "off",
                 "--max-consecutive-misses", "off", "--max-miss-rate", "off", "--out", str(tmp_path)])
    err = capsys.readouterr().err.splitlines()
    lines = [line for line in err if line.startswith("hw run:")]
    assert code == 0 and lines and lines[-1].startswith("hw run: 100 % (2.5/2.5 s;"), err
    assert all("s sim" not in line for line in lines)   # a bench's seconds are real
