"""A pytest plug-in that lists each test's CPU seconds (this process and the children it waited
for: CLI runs, log writers, pool workers), the set-up's share beside it; wall time misleads on a
shared machine. Opt-in, one file at a time:

  PYTHONPATH=tests .venv/bin/python -m pytest -q -p cpu_times tests/test_run_memory.py
"""

from __future__ import annotations

import resource
import time

import pytest

_rows: list[tuple[float, float, str]] = []  # (CPU s, of it in set-up s, node id)
_SETUP = pytest.StashKey[float]()


def _cpu() -> float:
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_setup(item):
    start = _cpu()
    yield
    item.stash[_SETUP] = _cpu() - start


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    start = _cpu()
    yield
    _rows.append((_cpu() - start, item.stash.get(_SETUP, 0.0), item.nodeid))


def pytest_terminal_summary(terminalreporter):
    terminalreporter.write_line(f"CPU over the tests {sum(r[0] for r in _rows):.1f} s (the session {_cpu():.1f} s)")
    for cpu, setup, nodeid in sorted(_rows, reverse=True)[:15]:
        terminalreporter.write_line(f"  {cpu:7.2f} s (set-up {setup:6.2f} s) {nodeid}")

