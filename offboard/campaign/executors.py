"""Where the runs execute: in this process, on a local process pool, or on a Dask distributed cluster.

Every executor takes the same :class:`~offboard.campaign.runner.RunTask` list and yields rows as they
finish, in whatever order; the rows depend on the task only (seeds come from the campaign seed and the
sample index), so the results are the same whichever executor ran them and whatever the worker count.
At most a few tasks per worker are in flight at once, so an interruption (Ctrl-C) loses only the runs
that were flying.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, TextIO

from .runner import RunTask, execute

IN_FLIGHT_PER_WORKER = 2

# One BLAS / OpenMP thread per worker process, as Dask's Nanny gives its workers (its config
# distributed.nanny.pre-spawn-environ). A run's matrices are tiny; with the default thread pool, OpenBLAS's
# threads spin for about 0.1 s of CPU after SciPy's expm discretises the law's filters at the start of every run, on
# the cores the other workers need (measured on a 202-run hop campaign with one worker: 30.4-32.2 s of
# the worker's CPU for 19.1-20.9 s of runs with the default, 17.7-19.4 s for 16.8-18.5 s with one thread;
# docs/campaigns.md).
# A value the user has set is kept.
WORKER_ENVIRON = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}


@dataclass
class ExecutorInfo:
    kind: str  # serial | processes | dask
    workers: int
    address: str | None = None


def run_serial(tasks: Iterable[RunTask]) -> Iterator[dict[str, Any]]:
    for t in tasks:
        yield execute(t)


@contextmanager
def worker_environ(env: dict[str, str] | None = None) -> Iterator[dict[str, str]]:
    """``env`` (default :data:`WORKER_ENVIRON`) in ``os.environ`` for what this process spawns meanwhile,
    each variable only where it is not set already; the environment is restored on exit. Yields what was
    set."""
    added = {k: v for k, v in (WORKER_ENVIRON if env is None else env).items() if k not in os.environ}
    os.environ.update(added)
    try:
        yield added
    finally:
        for k in added:
            os.environ.pop(k, None)


def run_processes(tasks: list[RunTask], workers: int) -> Iterator[dict[str, Any]]:
    """A local pool of ``workers`` processes (spawned: a clean interpreter each, with
    :data:`WORKER_ENVIRON`; the pool starts its processes as the first tasks are submitted, and this
    process's environment is restored when the pool is shut down)."""
    with worker_environ():
        yield from _run_pool(tasks, workers)


def _run_pool(tasks: list[RunTask], workers: int) -> Iterator[dict[str, Any]]:
    ctx = multiprocessing.get_context("spawn")
    ex = cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx)
    it = iter(tasks)
    pending: set[cf.Future] = set()
    try:
        for t in it:
            pending.add(ex.submit(execute, t))
            if len(pending) >= workers * IN_FLIGHT_PER_WORKER:
                break
        while pending:
            done, pending = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
            for f in done:
                nxt = next(it, None)
                if nxt is not None:
                    pending.add(ex.submit(execute, nxt))
                yield f.result()
    finally:
        for f in pending:
            f.cancel()
        ex.shutdown(wait=True, cancel_futures=True)


def run_dask(tasks: list[RunTask], client: Any) -> Iterator[dict[str, Any]]:
    """On a Dask distributed cluster through ``client`` (distributed.Client)."""
    from distributed import as_completed

    n_workers = max(1, sum(client.nthreads().values()))
    it = iter(tasks)

    def submit(t: RunTask):
        return client.submit(execute, t, key=f"campaign-{t.campaign}-{t.spec.index}-{id(tasks)}", pure=False)

    first = []
    for t in it:
        first.append(submit(t))
        if len(first) >= n_workers * IN_FLIGHT_PER_WORKER:
            break
    ac = as_completed(first)
    try:
        for f in ac:
            nxt = next(it, None)
            if nxt is not None:
                ac.add(submit(nxt))
            row = f.result()
            f.release()
            yield row
    finally:
        for f in list(ac.futures):
            f.cancel()


def connect(address: str, timeout_s: float = 20.0) -> Any:
    """A distributed.Client for a scheduler address (tcp://HOST:PORT), tried for up to ``timeout_s`` s."""
    try:
        from distributed import Client
    except ImportError as e:  # pragma: no cover - the campaign extra is not installed
        raise RuntimeError("--scheduler needs Dask's distributed (pip install 'l1-offboard[campaign]')") from e
    try:
        return Client(address, timeout=f"{float(timeout_s):g}s")
    except (OSError, TimeoutError) as e:
        raise RuntimeError(f"cannot reach the Dask scheduler at {address}: {e}") from e


# -- progress --------------------------------------------------------------------------------------
class Progress:
    """A progress line on stderr: runs done, rate, ETA and failures so far (redrawn in place on a TTY,
    one line every ``every_s`` otherwise)."""

    def __init__(self, total: int, done: int = 0, stream: TextIO | None = None, every_s: float = 10.0,
                 is_failure: Callable[[dict], bool] | None = None):
        self.total, self.done0, self.done = total, done, done
        self.failures = 0
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.every_s = every_s
        self.t0 = time.monotonic()
        self._last = 0.0
        self.is_failure = is_failure or (lambda r: r.get("outcome") != "ok")

    def line(self) -> str:
        el = time.monotonic() - self.t0
        n = self.done - self.done0
        rate = n / el if el > 0 else 0.0
        left = self.total - self.done
        eta = left / rate if rate > 0 else float("inf")
        w = 24
        fill = int(w * self.done / self.total) if self.total else w
        eta_s = _fmt_s(eta) if eta != float("inf") else "?"
        return (f"[{'#' * fill}{'.' * (w - fill)}] {self.done}/{self.total} runs  {rate:.2f} runs/s  "
                f"ETA {eta_s}  failures {self.failures}  elapsed {_fmt_s(el)}")

    def update(self, row: dict) -> None:
        self.done += 1
        if self.is_failure(row):
            self.failures += 1
        now = time.monotonic()
        if self.tty:
            self.stream.write("\r" + self.line())
            self.stream.flush()
        elif now - self._last >= self.every_s or self.done == self.total:
            self._last = now
            self.stream.write(self.line() + "\n")
            self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


def _fmt_s(s: float) -> str:
    s = int(round(s))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}h{m:02d}m{sec:02d}s" if h else (f"{m}m{sec:02d}s" if m else f"{sec}s")
