"""The local pool's worker environment (one BLAS thread per worker, as Dask's Nanny sets)."""

from __future__ import annotations

import multiprocessing
import os

from offboard.campaign.executors import WORKER_ENVIRON, worker_environ


def _read_env(keys, q) -> None:
    q.put({k: os.environ.get(k) for k in keys})


def test_spawned_workers_get_one_blas_thread_and_the_parent_is_restored(monkeypatch):
    keys = sorted(WORKER_ENVIRON)
    for k in keys:
        monkeypatch.delenv(k, raising=False)
    monkeypatch.setenv("MKL_NUM_THREADS", "3")  # a value the user set is kept
    ctx = multiprocessing.get_context("spawn")
    q = ctx.Queue()
    with worker_environ() as added:
        assert "MKL_NUM_THREADS" not in added
        p = ctx.Process(target=_read_env, args=(keys, q))
        p.start()
        seen = q.get(timeout=60)
        p.join(60)
    assert seen == {"MKL_NUM_THREADS": "3", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    assert os.environ.get("OMP_NUM_THREADS") is None and os.environ.get("OPENBLAS_NUM_THREADS") is None
    assert os.environ["MKL_NUM_THREADS"] == "3"


def test_the_environment_is_restored_when_the_pool_fails(monkeypatch):
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    try:
        with worker_environ({"OPENBLAS_NUM_THREADS": "1"}):
            assert os.environ["OPENBLAS_NUM_THREADS"] == "1"
            raise KeyboardInterrupt
    except KeyboardInterrupt:
        pass
    assert "OPENBLAS_NUM_THREADS" not in os.environ


def test_the_local_pool_runs_inside_that_environment(monkeypatch):
    from offboard.campaign import executors

    for k in WORKER_ENVIRON:
        monkeypatch.delenv(k, raising=False)
    monkeypatch.setattr(executors, "_run_pool",
                        lambda tasks, workers: iter([{k: os.environ.get(k) for k in WORKER_ENVIRON}]))
    rows = list(executors.run_processes([], 2))
    assert rows == [WORKER_ENVIRON]
    assert not any(k in os.environ for k in WORKER_ENVIRON)
