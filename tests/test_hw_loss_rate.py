"""The supervisor's windowed loss rate: lost frames over the frames that were sent each way."""

import pytest

from hardware.serial_daq import LinkFault, LossMonitor


def feed(monitor, ticks, *, host_every, up_lost_every=0, down_lost_every=0):
    """Device ticks 0..ticks-1; the host sends a frame every `host_every` ticks; every
    `up_lost_every`-th sent frame and every `down_lost_every`-th device frame is lost."""
    sent = up = down = 0
    for tick in range(ticks):
        if tick % host_every == 0:
            sent += 1
            up += bool(up_lost_every) and sent % up_lost_every == 0
        down += bool(down_lost_every) and tick % down_lost_every == 0
        monitor.note(tick, down, up, sent)


def test_a_loaded_host_sending_every_other_tick_still_sees_half_its_frames_lost():
    # 1 frame in 2 lost, the host sending on every second device tick (a loaded host): 50 %,
    # not the 25 % that counting per device tick would say (and let a bad link run on).
    with pytest.raises(LinkFault, match=r"lost 50\.0 % of its frames host -> device"):
        feed(LossMonitor(0.4, 1000, "serial://test"), 1200, host_every=2, up_lost_every=2)


def test_device_frames_are_counted_per_device_tick_and_a_clean_link_runs_on():
    with pytest.raises(LinkFault, match=r"lost 10\.0 % of its frames device -> host"):
        feed(LossMonitor(0.05, 1000, "serial://test"), 1200, host_every=1, down_lost_every=10)
    monitor = LossMonitor(0.05, 1000, "serial://test")
    feed(monitor, 3000, host_every=3, up_lost_every=25, down_lost_every=50)   # 4 % up, 2 % down
    assert monitor.worst == pytest.approx(0.04, abs=0.005)   # 13-14 of the ~333 sent
