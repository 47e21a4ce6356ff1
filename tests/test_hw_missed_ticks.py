"""A hardware run stopped by missed deadlines says so and what to do: a DAQ that takes 3 ms to
read cannot keep a 1 kHz real-time clock, whatever the machine's load."""

from __future__ import annotations

import time

from hardware import register_daq_scheme
from srarm_twin.cli import main
from srarm_twin.twin_daq import TwinDAQ, open_twin_daq


class SlowTwin(TwinDAQ):
    """The twin on the software real-time clock, 3 ms a reading."""

    def native_clock(self, period):
        return None

    def _read(self):
        time.sleep(3e-3)
        return super()._read()


def test_a_run_stopped_by_missed_ticks_says_why_and_what_helps(tmp_path, capsys) -> None:
    register_daq_scheme("slowtwin", lambda url: SlowTwin(open_twin_daq("lab-arm", 1e-3).twin, url=url.text))
    code = main(["hw", "run", "--daq", "slowtwin://lab-arm", "--preset", "lab-arm", "--scenario", "step",
                 "--duration", "2", "--no-plots", "--estop-keys", "", "--override-interlock", "--watchdog", "off",
                 "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 1 and "STOPPED: safety stop at tick" in out and "ticks missed" in out
    assert "did not keep 1000 Hz" in out and "hw lateness" in out and "--max-miss-rate" in out
