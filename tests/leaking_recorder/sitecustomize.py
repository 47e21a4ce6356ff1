"""A deliberately leaking recorder, to show that test_run_memory fails on a run whose memory grows
with its ticks: with this folder on PYTHONPATH and SRARM_LEAK=1, every Python process (the CLI
runs that test starts included) keeps a copy of each tick's controller state (the kind of per-tick
accumulation issue 14 removed).

  PYTHONPATH=tests/leaking_recorder SRARM_LEAK=1 .venv/bin/python -m pytest -q tests/test_run_memory.py   # fails
"""

import os

if os.environ.get("SRARM_LEAK"):
    import numpy as np

    from srarm_twin.logs.runlog import RunLogger

    KEPT = []
    _record, _record_block = RunLogger.record, RunLogger.record_block

    def record(self, tick, reference, measurement, command, controller_state, truth):
        KEPT.append({k: np.array(v, copy=True) for k, v in controller_state.items()})
        return _record(self, tick, reference, measurement, command, controller_state, truth)

    def record_block(self, first_tick, columns):
        states = {n: c for n, c in columns.items() if n.startswith("s.")}
        KEPT.extend({n: np.array(c[j], copy=True) for n, c in states.items()} for j in range(len(columns["reference"])))
        return _record_block(self, first_tick, columns)

    RunLogger.record, RunLogger.record_block = record, record_block
