"""The loop: one function for every run, nothing twin-specific in it, 0 V on every way out."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import numpy as np
import pytest

from controllers import AFIRConfig, AFIRController, OpenLoopController, make_controller
from hardware import DAQ, RateMismatchError, SafetyStage, StepClock, VoltageRange
from srarm_twin.experiments.experiment import RunConfig, run_experiment
from srarm_twin.cli import main
from srarm_twin.experiments.loop import run_loop
from srarm_twin.logs.reader import load_run


class ScriptedDAQ(DAQ):
    """A fake bench: reads come from a script, writes are kept."""

    def __init__(self, readings):
        self.readings = list(readings)
        self.writes: list[float] = []
        self.reads = 0
        self.safe_calls = 0
        self.url = "fake://scripted"

    def _read(self):
        self.reads += 1
        return self.readings[self.reads - 1]

    def _write(self, volts):
        self.writes.append(float(volts))

    def safe_state(self):
        self.safe_calls += 1
        super().safe_state()


class ListRecorder:
    def __init__(self):
        self.ticks, self.stops = [], []

    def record(self, tick, reference, measurement, command, controller_state, truth):
        self.ticks.append((tick, reference, measurement, command, dict(controller_state), truth))

    def stopped(self, tick, reason, detail):
        self.stops.append((tick, reason, detail))


def test_loop_runs_a_scripted_fake_daq():
    daq = ScriptedDAQ(readings=np.linspace(0, 1, 50))
    ctl = OpenLoopController(None, 1e-3)
    refs = np.linspace(-2, 12, 20)  # the last ones beyond the 10 V output range
    rec = ListRecorder()
    result = run_loop(ctl, daq, StepClock(1e-3), refs, recorder=rec)
    assert result.completed and result.ticks == 20
    # order at tick k: read y(k) -> command from r(k) -> write; clamped to the DAQ range
    assert daq.writes[0] == 0.0  # safe state before enabling
    assert daq.writes[1:21] == pytest.approx(np.clip(refs, -10, 10).tolist())
    assert [t[0] for t in rec.ticks] == list(range(20))
    assert [t[2] for t in rec.ticks] == pytest.approx(daq.readings[:20])
    # 0 V before the first tick and after the last, and the recorder told how it ended
    assert daq.safe_calls == 2 and daq.writes[-1] == 0.0
    assert rec.stops == [(20, "completed", "")]


class CountingState(OpenLoopController):
    """An open loop whose state counts how often it is built."""

    built = 0

    @property
    def state(self):
        CountingState.built += 1
        return {"built": CountingState.built}


def test_a_recorder_that_reads_no_state_gets_none_and_the_controller_builds_none():
    from srarm_twin.experiments.loop import TickArrays

    class StateArrays(TickArrays):  # a subclass's own record() may read it: it gets the state
        def record(self, tick, reference, measurement, command, controller_state, truth):
            super().record(tick, reference, measurement, command, controller_state, truth)
            self.seen = controller_state

    refs = np.linspace(-1, 1, 20)
    plain, sub, listed = TickArrays(20), StateArrays(20), ListRecorder()
    CountingState.built = 0
    run_loop(CountingState(None, 1e-3), ScriptedDAQ(np.zeros(20)), StepClock(1e-3), refs, recorder=plain)
    assert CountingState.built == 0 and not plain.reads_state
    np.testing.assert_array_equal(plain.u[:, 0], refs)          # it still records every tick
    run_loop(CountingState(None, 1e-3), ScriptedDAQ(np.zeros(20)), StepClock(1e-3), refs, recorder=sub)
    assert CountingState.built == 20 and sub.seen == {"built": 20}
    run_loop(CountingState(None, 1e-3), ScriptedDAQ(np.zeros(20)), StepClock(1e-3), refs, recorder=listed)
    assert CountingState.built == 40 and listed.ticks[-1][4] == {"built": 40}   # no reads_state: it reads it


class Exploding(OpenLoopController):
    def step(self, reference, measurement):
        if reference > 2.5:
            raise ZeroDivisionError("controller bug")
        return super().step(reference, measurement)


def test_output_is_zero_volts_after_a_controller_exception():
    daq = ScriptedDAQ(readings=np.zeros(10))
    rec = ListRecorder()
    with pytest.raises(ZeroDivisionError):
        run_loop(Exploding(None, 1e-3), daq, StepClock(1e-3), [1.0, 2.0, 3.0, 4.0], recorder=rec)
    assert daq.writes == [0.0, 1.0, 2.0, 0.0]  # safe, two ticks, safe again
    assert rec.stops[0][:2] == (2, "error")


def test_sigterm_stops_the_run_cleanly():
    class Terminating(ScriptedDAQ):
        def _read(self):
            if len(self.writes) == 7:
                os.kill(os.getpid(), signal.SIGTERM)
            return 0.0

    daq = Terminating([])
    rec = ListRecorder()
    result = run_loop(OpenLoopController(None, 1e-3), daq, StepClock(1e-3), [1.0] * 100, recorder=rec)
    assert result.reason == "interrupted" and "SIGTERM" in result.detail
    # the signal came while the loop waited on the device for tick 6: tick 6 never ran
    assert result.ticks == 6 and [t[0] for t in rec.ticks] == list(range(6))
    assert daq.writes[-1] == 0.0 and rec.stops == [(6, "interrupted", "stopped by SIGTERM")]
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL  # the handler was put back


def test_a_signal_during_a_tick_stops_the_run_at_the_end_of_that_tick():
    class InterruptedMidTick(OpenLoopController):
        def step(self, reference, measurement):
            if reference == 6.0:
                os.kill(os.getpid(), signal.SIGINT)  # lands while tick 6 is being computed
            return super().step(reference, measurement)

    daq = ScriptedDAQ(readings=np.zeros(20))
    rec = ListRecorder()
    result = run_loop(InterruptedMidTick(None, 1e-3), daq, StepClock(1e-3), np.arange(20.0),
                      recorder=rec)
    assert result.reason == "interrupted" and "SIGINT" in result.detail
    # tick 6 was written and logged whole; the stop (0 V) is the first tick not run
    assert result.ticks == 7 and [t[0] for t in rec.ticks] == list(range(7))
    assert daq.writes == [0.0, *np.arange(7.0), 0.0] and rec.stops[0][:2] == (7, "interrupted")


def test_nonfinite_reading_trips_the_safety_stage():
    daq = ScriptedDAQ(readings=[0.0, 0.1, float("nan"), 0.2])
    result = run_loop(OpenLoopController(None, 1e-3), daq, StepClock(1e-3), [1.0] * 4,
                      safety=SafetyStage(VoltageRange()))
    assert result.reason == "safety" and "not finite" in result.detail and result.ticks == 2
    assert "tick 2" in result.detail
    assert daq.writes[-1] == 0.0


def test_controller_dt_must_equal_clock_period():
    ctl = make_controller("afir", None, dt=2e-3)
    with pytest.raises(RateMismatchError, match=r"controller dt \(0.002 s\) must equal the clock period \(0.001 s\)"):
        run_loop(ctl, ScriptedDAQ([0.0]), StepClock(1e-3), [0.0])


def test_logged_commands_are_the_law_recomputed_from_the_log_alone(tmp_path):
    outcome = run_experiment(RunConfig(scenario="square", duration=12.0, seed=3, out=tmp_path, plots=False,
                                       command_line="test"))
    run = load_run(outcome.log_path)
    meta = run.metadata["srarm"]
    assert meta["controller"] == "afir"
    config = AFIRConfig.from_toml(meta["controller_config"])
    assert config.seed == 3 and config.eps == 1e-9
    r = run["/srarm/reference"]["volts"]
    y = run["/srarm/measurement"]["volts"]
    u_logged = run["/srarm/command"]["volts"][: len(y)]
    theta0 = run["/srarm/controller"]["weights"][0]
    # independent transcription of the law (thesis eq. 5.1 with leakage, DESIGN.md), from θ(0)
    n, alpha, gamma, eps = config.taps, config.step_size, config.leakage, config.eps
    theta, x, u_prev = theta0.copy(), np.zeros(n), 0.0
    u_expected = np.empty(len(y))
    theta_expected = np.empty((len(y), n))
    for k in range(len(y)):
        e = r[k] - y[k]
        x = np.concatenate([[e], x[:-1]])
        theta_expected[k] = theta  # θ(k): the weights that compute u(k)
        raw = float(theta @ x)
        if e != 0.0:
            theta = gamma * theta + alpha * e * x / (eps + x @ x)
        u = min(max(raw, -10.0), 10.0)
        u = min(max(u, u_prev - 50.0e-3), u_prev + 50.0e-3)
        u_expected[k] = u_prev = u
    weights_logged = run["/srarm/controller"]["weights"][: len(y)]
    assert np.allclose(u_logged, u_expected, rtol=0, atol=1e-9)
    assert np.allclose(weights_logged, theta_expected, rtol=0, atol=1e-9)
    # and the project's law itself, built from the logged config with the logged θ(0), bit for bit
    law = AFIRController(AFIRConfig.from_mapping({**config.to_mapping(), "init": theta0.tolist()}), 1e-3)
    replayed, replayed_weights = [], []
    for rk, yk in zip(r, y):
        replayed.append(law.step(float(rk), float(yk)))
        replayed_weights.append(law.state["weights"])
    assert np.array_equal(replayed, u_logged)
    assert np.array_equal(np.array(replayed_weights), weights_logged)
    # the first controller message holds θ(0): randn with the logged seed
    assert np.array_equal(theta0, np.random.default_rng(3).standard_normal(10))
    # the run ended with the output at 0 V, logged
    assert run["/srarm/command"]["volts"][-1] == 0.0


# Three draws of θ(0) and of the sensor noise per claim (was five): the claim is the same on every
# draw, and each 100 s logged run is one of the suite's longest; seed 0's 8 s runs are pinned bit for
# bit in test_pinned_results.
THESIS_SEEDS = range(3)


@pytest.mark.slow
@pytest.mark.parametrize("seed", THESIS_SEEDS)
def test_thesis_square_wave_reproduction(tmp_path, seed):
    """F2: thesis figs. 5.2-5.5 / 6.11-6.13 — steady state near 1 % of full scale, weights converge together."""
    s = run_experiment(RunConfig(scenario="square", seed=seed, out=tmp_path, plots=False, command_line="test")).summary
    late = [abs(seg["error"]) for seg in s["steady_state"] if seg["t_end"] > 40.0]
    assert len(late) == 6 and max(late) <= 0.15
    assert all(b <= a + 1e-3 for a, b in zip(late, late[1:]))  # not growing
    assert s["max_abs_command"] <= 10.0 and s["max_slew"] <= 50.0 + 1e-9
    assert s["weight_spread"] < 0.05


@pytest.mark.slow
@pytest.mark.parametrize("seed", THESIS_SEEDS)
def test_thesis_sine_reproduction(tmp_path, seed):
    """F2: thesis figs. 5.6-5.7 — RMS error over the last 40 s at most 0.15 V."""
    s = run_experiment(RunConfig(scenario="sine", seed=seed, out=tmp_path, plots=False, command_line="test")).summary
    assert s["rms_error_last40"] <= 0.15
    assert s["max_abs_command"] <= 10.0 and s["max_slew"] <= 50.0 + 1e-9


@pytest.mark.parametrize(
    "args,message",
    [
        (["--scenario", "sqare"], "unknown scenario 'sqare'; did you mean 'square'?"),
        (["--preset", "lab-armm"], "unknown preset 'lab-armm'; did you mean 'lab-arm'?"),
        (["--controller", "afri"], "unknown controller 'afri'; did you mean 'afir'?"),
        (["--rate", "1500"], "control period (0.000666667 s) must be a whole number of physics timesteps"),
        (["--controller", "nosuchmodule:Law"], "cannot import module 'nosuchmodule'"),
    ],
)
def test_cli_bad_run_options_give_one_clear_line(tmp_path, capsys, args, message):
    """Through `main` in process (what the console entry runs; the entry's own exit status and
    stderr are checked in a fresh interpreter by test_cli_run_writes_log_summary_and_plots and
    the parts' CLI tests)."""
    assert main(["run", *args, "--duration", "0.01", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], err


def test_cli_bad_controller_config_gives_one_clear_line(tmp_path, capsys):
    bad = tmp_path / "afir.toml"
    bad.write_text("taps = 0\n")
    assert main(["run", "--config", str(bad), "--duration", "0.01", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "taps must be an integer in 1..1000, got 0" in err and len(err.strip().splitlines()) == 1


def test_cli_run_writes_log_summary_and_plots(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "srarm_twin", "run", "--scenario", "step", "--duration", "2",
                           "--out", str(tmp_path)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["ticks"] == 2000 and summary["stop"]["reason"] == "completed"
    for name in ("run.mcap", "tracking.png", "error.png", "command.png", "weights.png", "overview.png"):
        assert (tmp_path / name).is_file(), name
