"""The bench's 40-line peer (benchmarks/peer.py), written from the thesis, against the twin's run:
on thesis-square's ideal chain both are the same closed loop, so their trajectories agree; the
peer is then both a fair speed baseline and an independent check of the AFIR twin run."""

from __future__ import annotations

import numpy as np

from benchmarks.peer import peer_run
from hardware import SafetyStage
from srarm_twin.experiments.experiment import RunConfig, prepare
from srarm_twin.experiments.loop import TickArrays, run_loop
from srarm_twin.plant.daq import open_twin_daq


def test_the_peer_and_the_twin_run_the_same_closed_loop() -> None:
    prep = prepare(RunConfig(scenario="square", params="thesis-square", duration=3.0, seed=0, plots=False))
    daq = open_twin_daq(prep.params, prep.period)
    recorder = TickArrays(len(prep.references))
    with daq:
        result = run_loop(prep.controller, daq, daq.native_clock(prep.period), prep.references,
                          safety=SafetyStage(daq.output_range), recorder=recorder)
    assert result.completed
    ys, us = peer_run(daq.twin.model, [float(r) for r in prep.references], prep.controller.config,
                      volts_per_rad=prep.params.sensor.volts_per_rad, substeps=daq.twin.substeps, period=prep.period)
    y, u = recorder.y[:, 0], recorder.u[:, 0]
    assert np.max(np.abs(np.asarray(us) - u)) < 1e-9
    assert np.max(np.abs(np.asarray(ys) - y)) < 1e-9
    assert abs(y[0]) < 1e-12 and y[-1] > 3.0  # the arm swung towards the +4 V step, not a run at rest
