"""Thread pools of worker processes: one rule, one place.

A worker process (an evaluation worker, a grid worker, a Ray task, a
parallel-collection worker) runs one simulation and one small network; when
each of ``n`` workers also starts one BLAS/OpenMP thread per core, the cores
are oversubscribed (issue 12: MPC, 60 episodes, 2 workers, 285 s in a plain
shell against 22 s with ``OMP_NUM_THREADS=1``). So every worker sizes its own
pools from its share of the cores, whatever the caller's environment:

- :func:`thread_share` -- cores of this machine (its CPU affinity) // workers, at least 1;
- :func:`limit_threads` -- in the worker: ``OMP/MKL/OPENBLAS_NUM_THREADS`` (for
  libraries loaded later and for the worker's own children),
  ``threadpoolctl.threadpool_limits`` (numpy/scipy BLAS and OpenMP already
  loaded) and ``torch.set_num_threads``;
- :func:`worker_pool` -- a spawn ``ProcessPoolExecutor`` whose children get the
  variables in their environment *before* their first import, and call
  :func:`limit_threads` as their initializer.

A worker also exits when the process that started it is gone (:func:`exit_with_parent`): a
killed grid, study or training (even ``kill -9``) leaves no worker behind that keeps training
or simulating on its own.
"""
from __future__ import annotations

import contextlib
import os
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from typing import Any, Iterator

THREAD_ENV_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
_LIMITS: list[Any] = []  # keeps the threadpoolctl limiter alive for the life of the process


def cpu_count() -> int:
    """Cores this process may run on (its CPU affinity where the OS reports one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - macOS, Windows
        return max(1, os.cpu_count() or 1)


def thread_share(n_workers: int, cores: int | None = None) -> int:
    """Threads per worker when ``n_workers`` share ``cores`` (default: :func:`cpu_count`).

    :param n_workers: worker processes running at the same time (>= 1)
    :param cores: cores they share
    """
    if int(n_workers) < 1:
        raise ValueError(f"n_workers must be a positive integer, got {n_workers!r}")
    return max(1, int(cores or cpu_count()) // int(n_workers))


def limit_threads(n_threads: int) -> int:
    """Size this process's thread pools to ``n_threads``: environment variables,
    threadpoolctl (BLAS and OpenMP pools already loaded) and torch (set now when
    it is loaded; a later ``import torch`` reads ``OMP_NUM_THREADS``).

    :param n_threads: threads for BLAS, OpenMP and torch intra-op work
    :return: ``n_threads``
    """
    n = max(1, int(n_threads))
    for var in THREAD_ENV_VARS:
        os.environ[var] = str(n)
    from threadpoolctl import threadpool_limits

    _LIMITS[:] = [threadpool_limits(limits=n)]
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(n)
    return n


def exit_with_parent(parent: int, interval_s: float = 1.0) -> threading.Thread:
    """Watch, from a daemon thread, whether ``parent`` is still this process's parent, and end the
    process at once (``os._exit``) when it is not (the parent died and the process was re-parented).

    :param parent: the pid of the process that started this one
    :param interval_s: seconds between checks
    """
    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(interval_s)
        os._exit(1)

    thread = threading.Thread(target=watch, name="exit-with-parent", daemon=True)
    thread.start()
    return thread


def _init_worker(n_threads: int, parent: int) -> None:
    """Initializer of :func:`worker_pool`'s workers: thread pools, and exit with the parent."""
    limit_threads(n_threads)
    exit_with_parent(parent)


@contextlib.contextmanager
def thread_env(n_threads: int) -> Iterator[None]:
    """Set the thread variables in ``os.environ`` for the duration (children
    spawned meanwhile inherit them before their first import); restore after."""
    saved = {var: os.environ.get(var) for var in THREAD_ENV_VARS}
    os.environ.update({var: str(int(n_threads)) for var in THREAD_ENV_VARS})
    try:
        yield
    finally:
        for var, value in saved.items():
            if value is None:
                os.environ.pop(var, None)
            else:
                os.environ[var] = value


@contextlib.contextmanager
def worker_pool(n_workers: int, n_threads: int | None = None) -> Iterator[ProcessPoolExecutor]:
    """A spawn process pool of ``n_workers`` whose workers each use
    ``n_threads`` threads (default :func:`thread_share` ``(n_workers)``) and
    exit when this process dies (:func:`exit_with_parent`).

    :param n_workers: worker processes
    :param n_threads: threads per worker
    """
    threads = int(n_threads or thread_share(n_workers))
    with thread_env(threads), ProcessPoolExecutor(int(n_workers), mp_context=get_context("spawn"),
                                                  initializer=_init_worker, initargs=(threads, os.getpid())) as pool:
        yield pool


def thread_report(_: Any = None) -> dict[str, Any]:
    """This process's pool sizes: torch threads, threadpoolctl's pools, the env variables
    (the argument is ignored, so that ``pool.map`` can call it)."""
    import torch
    from threadpoolctl import threadpool_info

    return {"torch": torch.get_num_threads(),
            "threadpoolctl": {p["internal_api"]: p["num_threads"] for p in threadpool_info()},
            "env": {var: os.environ.get(var) for var in THREAD_ENV_VARS}, "pid": os.getpid()}
