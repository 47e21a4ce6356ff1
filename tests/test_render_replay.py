"""What a video replays: the log sampled at frame times, other trajectories time-aligned,
CSV recordings read with a mapping; and the overlay drawn where it belongs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from render_support import write_log

from srarm_twin.render.overlay import HeadsUp, StripChart
from srarm_twin.core.params import load_params
from srarm_twin.logs.reader import LogError
from srarm_twin.render.run import FrameSource, RenderOptions
from srarm_twin.render.source import Trajectory, load_replay, load_trajectory


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    t = np.arange(0, 2.0, 1e-3)
    q = 0.5 * t
    ref = np.where(t < 1.0, 0.3, -0.3)
    return write_log(tmp_path_factory.mktemp("replay") / "run.mcap", q, reference=ref)


def test_replay_samples_angle_reference_and_volts(log):
    replay = load_replay(log)
    vpr = load_params("thesis-square").sensor.volts_per_rad
    s = replay.sample(np.array([0.25, 0.9995, 1.5]))
    assert s["angle"] == pytest.approx(0.5 * np.array([0.25, 0.9995, 1.5]), abs=1e-9)   # interpolated
    assert s["reference_angle"] == pytest.approx([0.3, 0.3, -0.3])                      # held
    assert s["reference"] == pytest.approx(np.array([0.3, 0.3, -0.3]) * vpr)
    assert s["error"] == pytest.approx(s["reference"] - s["measurement"])
    assert s["command"] == pytest.approx(2 * s["error"], abs=1e-9)
    assert (replay.start, replay.end) == (0.0, pytest.approx(1.999))


def test_frame_times_follow_fps_speed_and_span(log):
    replay = load_replay(log)
    times = RenderOptions(fps=20, start=0.5, end=1.5, speed=0.5).frame_times(replay)
    assert len(times) == 40 and times[1] - times[0] == pytest.approx(0.025)
    assert len(RenderOptions(fps=30).frame_times(replay)) == 60


def test_compare_trajectory_is_interpolated_at_frame_times(log):
    other = Trajectory(np.array([0.0, 1.0, 3.0]), np.array([0.0, 1.0, -1.0]), "real")
    times = np.array([0.25, 0.5, 1.5])
    with FrameSource(load_replay(log), times, RenderOptions(width=64, height=48), other) as source:
        assert source.compare_angle == pytest.approx([0.25, 0.5, 0.5])
        source.render(2)
    assert np.isnan(other.at(np.array([-0.1, 3.1]))).all()


def test_csv_with_a_mapping_is_read_in_its_units(tmp_path):
    csv = tmp_path / "rig.csv"
    csv.write_text("ms,deg,volts\n" + "".join(f"{1000 + 2 * k},{3 * k},0\n" for k in range(50)))
    mapping = tmp_path / "rig.toml"
    mapping.write_text('time = "ms"\ntime_scale = 0.001\nangle = "deg"\nangle_scale = 0.017453292519943295\n'
                       'label = "bench"\n')
    traj = load_trajectory(csv, mapping=mapping)
    assert traj.label == "bench"
    assert traj.t[0] == 0.0 and traj.t[-1] == pytest.approx(0.098)     # starts at 0 s
    assert traj.angle[10] == pytest.approx(math.radians(30))
    by_rate = load_trajectory(csv, mapping={"rate": 500.0, "angle": 1, "angle_scale": -1.0})
    assert by_rate.t[1] == pytest.approx(0.002) and by_rate.angle[2] == -6.0


@pytest.mark.parametrize(("mapping", "match"), [
    ({"angel": "deg"}, "unknown key 'angel'; did you mean 'angle'"),
    ({"angle": "degs", "time": "ms"}, "no angle column 'degs'; did you mean 'deg'"),
    ({"rate": 0, "angle": "deg"}, "rate must be > 0"),
    ({}, "no angle column"),
])
def test_bad_mappings_say_what_is_wrong(tmp_path, mapping, match):
    csv = tmp_path / "rig.csv"
    csv.write_text("ms,deg\n0,1\n2,2\n")
    with pytest.raises(LogError, match=match):
        load_trajectory(csv, mapping=mapping)


def test_real_pendulum_recording_loads_as_a_trajectory(shared_data):
    path = shared_data / "dfki_simple_pendulum/results/control_method_energy_shaping/data_measured.csv"
    raw = np.loadtxt(path, delimiter=",", skiprows=1)
    traj = load_trajectory(path)  # header time,position (s, rad; 0 hanging down, as the twin)
    assert traj.t.size == raw.shape[0] == 4000
    assert traj.t[-1] == pytest.approx(raw[-1, 0] - raw[0, 0])
    assert traj.angle == pytest.approx(raw[:, 1])


def test_gkeiel_recording_in_degrees_at_500_hz(shared_data):
    path = shared_data / "gkeiel_dc_servo/dc_motor_position_control_pid/data.csv"
    traj = load_trajectory(path, mapping={"rate": 500.0, "angle": "Channel 2", "angle_scale": math.pi / 180})
    raw = np.loadtxt(path, delimiter=",", skiprows=1)
    assert traj.t.size == raw.shape[0]
    assert np.degrees(traj.angle) == pytest.approx(raw[:, 1])


def test_heads_up_draws_only_in_its_box():
    frame = np.full((240, 320, 3), 200, np.uint8)
    HeadsUp(240).draw(frame, [("t", "1.00 s", (255, 255, 255)), ("ref", "+10.0°", (80, 160, 255))])
    changed = np.argwhere((frame != 200).any(axis=2))
    assert changed.size and changed[:, 0].max() < 60 and changed[:, 1].max() < 160


def test_strip_chart_cursor_moves_with_time():
    t = np.linspace(0, 10, 1001)
    chart = StripChart(320, 60, t, [("angle", 30 * np.sin(t), (235, 140, 40))])
    region = np.zeros((60, 320, 3), np.uint8)
    xs = [chart.x_of(v) for v in (0, 5, 10)]
    assert xs[0] < xs[1] < xs[2] and xs[1] == pytest.approx((xs[0] + xs[2]) / 2, abs=1)
    chart.draw(region, 5.0)
    assert (region[:40, xs[1] - 1] == 235).all()  # the cursor, over the plot (not the labels)


def test_a_recording_import_mapping_works_for_compare(shared_data):
    """The column mappings of the recording import (examples/mappings) read the same CSV."""
    from pathlib import Path

    from srarm_twin.fit.recording import load_recording

    mapping = Path(__file__).resolve().parents[1] / "examples/mappings/gkeiel_dc_servo.toml"
    if not mapping.is_file():
        pytest.skip(f"{mapping} not found")
    path = shared_data / "gkeiel_dc_servo/dc_motor_position_control_pid/data.csv"
    traj = load_trajectory(path, mapping=mapping)
    rec = load_recording(path, mapping)
    assert traj.t == pytest.approx(rec.time - rec.time[0])
    assert traj.angle == pytest.approx(rec.angle)
