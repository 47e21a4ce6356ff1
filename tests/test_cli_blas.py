"""The CLI runs its commands on one BLAS thread unless the user chose a number."""

from __future__ import annotations

import numpy as np  # noqa: F401 - loads the BLAS whose threads are counted
from threadpoolctl import threadpool_info

from srarm_twin.cli import BLAS_THREAD_VARIABLES, blas_threads


def _blas_threads() -> set[int]:
    return {pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"}


def test_one_blas_thread_inside_a_command(monkeypatch) -> None:
    for name in BLAS_THREAD_VARIABLES:
        monkeypatch.delenv(name, raising=False)
    with blas_threads():
        assert _blas_threads() == {1}


def test_a_users_choice_is_left_alone(monkeypatch) -> None:
    before = _blas_threads()
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")
    with blas_threads():
        assert _blas_threads() == before
