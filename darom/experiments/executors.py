"""Where a grid's tasks run: :class:`LocalExecutor` (``jobs`` spawn worker processes) or
:class:`RayExecutor` (each task a Ray task with ``num_cpus``, fractional ``num_gpus`` for training and
``max_retries``; without ``address`` it starts a local Ray of ``jobs`` CPUs). Ray is imported only
here, and only for ``backend="ray"``. Both run :func:`run_task`, in a worker that sizes its thread
pools to its share of the cores (:mod:`darom.workers`).
"""
from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from darom.experiments.plan import Task


def run_task(kind: str, job: dict[str, Any], threads: int) -> str | dict[str, str]:
    """Run one task in a worker (local process or Ray task); returns the path it wrote, or
    ``{"elsewhere": holder}`` for a training run that another process is writing (:mod:`darom.locks`)."""
    from darom.workers import limit_threads

    limit_threads(threads)
    if kind == "train":
        from darom.locks import Busy, describe
        from darom.experiments.training import train_config

        if job.get("retrain"):  # finished, but it keeps no checkpoint its selection rule picks: moved aside
            _set_aside(Path(job["run_dir"]))

        try:  # the config the plan resolved (once), as it is
            return str(train_config(job["config"], out=job["out"], progress_bar=False, announce=False,
                                    progress_file=Path(job["run_dir"]) / "progress.json", wait=False))
        except Busy as busy:
            return {"elsewhere": describe(busy.holder)}
    from darom.experiments.archive import read_chunk
    from darom.experiments.played import play_chunk  # the kept checkpoint its selection rule picks
    from darom.utils import atomic_write_text

    if read_chunk(job["path"]) is None:  # else a retried chunk that had finished
        from darom.experiments.compute import chunk_compute_path, cpu_seconds, stamp
        from darom.utils import atomic_write_json

        start, cpu = time.time(), cpu_seconds()
        rows = play_chunk(job)
        # what playing it took, in compute/ beside it (the archive keeps it with the episodes, darom.experiments.compute)
        atomic_write_json(chunk_compute_path(job["path"]), stamp(time.time() - start, cpu_seconds() - cpu))
        atomic_write_text(job["path"], json.dumps(rows))  # keeps the column order of play_episode
    return job["path"]


def _set_aside(run_dir: Path) -> None:
    """Move a finished run that must be trained again (:class:`darom.experiments.played.MissingCheckpoint`)
    to ``<run>.missing-checkpoint`` (an older one there is replaced), so that training starts afresh."""
    import shutil

    from darom.experiments.runs import is_done

    if is_done(run_dir):
        aside = run_dir.with_name(run_dir.name + ".missing-checkpoint")
        shutil.rmtree(aside, ignore_errors=True)
        run_dir.rename(aside)


class LocalExecutor:
    """``jobs`` spawn worker processes (:func:`darom.workers.worker_pool`)."""

    def __init__(self, jobs: int) -> None:
        from darom.workers import thread_share

        self.jobs, self.threads = jobs, thread_share(jobs)
        self._start()

    def _start(self) -> None:
        from darom.workers import worker_pool

        self._cm = worker_pool(self.jobs, self.threads)
        self.pool = self._cm.__enter__()

    def submit(self, task: Task) -> Any:
        from concurrent.futures.process import BrokenProcessPool

        try:
            return self.pool.submit(run_task, task.kind, task.job, self.threads)
        except BrokenProcessPool:  # a worker died (its tasks are failed): go on with a new pool
            self.close()
            self._start()
            return self.pool.submit(run_task, task.kind, task.job, self.threads)

    def wait(self, handles: list[Any], timeout: float) -> list[Any]:
        from concurrent.futures import FIRST_COMPLETED, wait

        return list(wait(handles, timeout=timeout, return_when=FIRST_COMPLETED)[0]) if handles else []

    def result(self, handle: Any) -> Any:
        return handle.result()

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)
        self._cm.__exit__(None, None, None)


class RayExecutor:
    """Each task a Ray task with declared resources, retried ``retries`` times."""

    def __init__(self, address: str | None, jobs: int, cpus: float, gpus: float, retries: int) -> None:
        import ray

        self.ray, self.started = ray, False
        if not ray.is_initialized():
            try:
                if address:
                    ray.init(address=address, log_to_driver=False)
                else:
                    ray.init(address="local", num_cpus=jobs, include_dashboard=False, log_to_driver=False)
            except Exception as exc:  # ConnectionError, a RuntimeError from ray start, ...
                raise ValueError(f"cannot start or reach Ray at address {address or 'local'!r}: {exc}") from None
            self.started = True
            have = ray.cluster_resources()
            if cpus > have.get("CPU", 0) or gpus > have.get("GPU", 0):  # the tasks could never start
                ray.shutdown()
                raise ValueError(f"a task asks for {cpus} CPUs and {gpus} GPUs; this machine's Ray has "
                                 f"{have.get('CPU', 0)} CPUs and {have.get('GPU', 0)} GPUs")
        self.threads = max(1, int(cpus))
        # a training task gets a fresh worker process (max_calls=1): one libsumo, torch memory freed after
        self.train = ray.remote(max_calls=1)(run_task).options(num_cpus=cpus, num_gpus=gpus, max_retries=retries,
                                                               retry_exceptions=True)
        self.eval = ray.remote(run_task).options(num_cpus=cpus, num_gpus=0, max_retries=retries,
                                                 retry_exceptions=True)

    def submit(self, task: Task) -> Any:
        return (self.train if task.kind == "train" else self.eval).remote(task.kind, task.job, self.threads)

    def wait(self, handles: list[Any], timeout: float) -> list[Any]:
        return self.ray.wait(handles, num_returns=1, timeout=timeout)[0] if handles else []

    def result(self, handle: Any) -> Any:
        return self.ray.get(handle)

    def close(self) -> None:
        if self.started:
            self.ray.shutdown()
