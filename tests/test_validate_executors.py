"""The sweep on any concurrent.futures executor: a process pool and a Dask LocalCluster agree exactly."""

from __future__ import annotations

import numpy as np
import pytest

from srarm_twin.validate import ValidationConfig, dask_executor, local_executor, validate
from srarm_twin.validate.sweep import InlineExecutor

# 1 s of sweep: the four variants' figures already tell them apart (checked below), so an executor
# or a chunking that redrew, dropped or reordered variants gives different numbers
CONFIG = ValidationConfig(params="thesis-square", suite=(), variants=4, seed=7, sweep_duration=1.0, chunks=2,
                          command_line="test")


def _numbers(result) -> dict[str, np.ndarray]:
    sweep = result.results["sweep/square"]
    out = {f"fig:{k}": f.values for k, f in sweep.figures.items()}
    out.update({f"trace:{k}": v for k, v in sweep.traces.items()})
    out["weights"] = sweep.final_weights
    out["ids"] = np.array(sweep.ids)
    return out


def _same(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> None:
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


@pytest.fixture(scope="module")
def pool_result():
    with local_executor(2) as ex:
        return validate(CONFIG, executor=ex)


def test_chunking_does_not_change_the_numbers(pool_result):
    margins = pool_result.results["sweep/square"].figures["gain_margin"].values
    assert len(set(margins.tolist())) == CONFIG.variants  # each variant its own numbers
    one_chunk = validate(ValidationConfig(**{**CONFIG.__dict__, "chunks": 1}), executor=InlineExecutor())
    _same(_numbers(pool_result), _numbers(one_chunk))


def test_dask_local_cluster_gives_the_same_results(pool_result):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None,
                                  silence_logs=40) as cluster, distributed.Client(cluster) as client:
        dask_result = validate(CONFIG, executor=client.get_executor())
        # and through the address, as `--dask ADDRESS` does
        by_address = validate(ValidationConfig(**{**CONFIG.__dict__, "dask": cluster.scheduler_address}))
    _same(_numbers(pool_result), _numbers(dask_result))
    _same(_numbers(pool_result), _numbers(by_address))
    assert [c.to_mapping() for c in pool_result.checks] == [c.to_mapping() for c in dask_result.checks]


def test_an_unreachable_scheduler_is_one_clear_error():
    pytest.importorskip("distributed")
    with pytest.raises(OSError, match="cannot reach the Dask scheduler"):
        with dask_executor("tcp://127.0.0.1:9", timeout=1.0):
            pass


def test_pool_workers_run_one_blas_thread_and_the_parent_keeps_its_environment(monkeypatch) -> None:
    # a threaded BLAS in each of the pool's workers made the margins' small matrix exponentials
    # ~50x slower on a busy machine; a variable the user set is theirs to keep
    import os

    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    with local_executor(2) as ex:
        seen = [ex.submit(os.getenv, name).result() for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")]
    assert seen == ["1", "3"]
    assert "OPENBLAS_NUM_THREADS" not in os.environ and os.environ["OMP_NUM_THREADS"] == "3"
