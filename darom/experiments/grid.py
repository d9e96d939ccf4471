"""The paper's grid from one command, on this machine or on a Ray cluster:
``python -m darom grid --preset P --tables main,ablation,profiles [--backend local|ray]``.

"The grid" is all the training runs and evaluations some tables need. :func:`darom.experiments.plan.plan`
lists them and what of them is cached; :func:`run_grid` copies what the archive gives and takes
(:func:`sync_archive`), then runs the rest as tasks (:mod:`darom.experiments.executors`), each
evaluation after the training runs it needs:

- a **training task** is :func:`darom.experiments.training.train` (it resumes from its last
  checkpoint, so a retried or rerun task only does the missing steps) and keeps
  ``progress.json`` in its run directory (:mod:`darom.experiments.progress`);
- an **evaluation chunk** plays episodes ``[a, b)`` of one evaluation seed of one
  table row and writes them as one JSON file (atomically) under
  ``<row>/chunks/<key hash>/``; when a row's chunks are all there the driver
  merges them with :func:`darom.experiments.evaluation.write_summary`, the code that
  :func:`darom.experiments.evaluation.evaluate` ends in, so the merged summary equals a
  single-process evaluation of the same episodes.

The driver prints progress lines to stderr and writes ``<out>/grid-<preset>-<tables>.json``; a
failed task is counted and named, the rest of the grid goes on.
"""
from __future__ import annotations

import os
import re
import sys
import time
from pathlib import Path
from typing import Any, Sequence, TextIO

from darom.experiments.plan import TABLES, Plan, Row, Task, parse_methods, parse_tables, plan  # noqa: F401
from darom.validation import check_choice

BACKENDS = ("local", "ray")
_ADDRESS = re.compile(r"^(auto|local|(ray://)?[A-Za-z0-9_.\-]+:\d+)$")


def merge_chunks(row: Row) -> dict[str, Any]:
    """Merge a row's chunk files into ``episodes.csv`` and ``summary.json`` (:func:`darom.experiments.evaluation.write_summary`)."""
    import pandas as pd

    from darom.experiments.archive import read_chunk
    from darom.experiments.evaluation import cached_summary, episode_frame, write_summary
    from darom.locks import writer

    with writer(row.out):  # one writer per evaluation folder; another driver may have merged it meanwhile
        cached = cached_summary(row.out, row.key)
        if cached is not None:
            return cached
        frames = []
        for s, r in zip(row.key["seeds"], row.key["runs"]):
            chunks = sorted((c for c in row.chunks if c.job["eval_seed"] == s), key=lambda c: c.job["a"])
            rows = []
            for c in chunks:
                episodes = read_chunk(c.job["path"])
                if episodes is None:
                    raise RuntimeError(f"chunk {c.job['path']} went missing or was damaged after it was played; "
                                       f"run the same grid command again to play it again")
                rows += episodes
            frames.append(episode_frame(rows, s, r))
        return write_summary(row.key, pd.concat(frames, ignore_index=True), row.out, note=row.note)


def _check(tables: Any, preset: str, seeds: Any, backend: str, address: str | None, jobs: int,
           out: Any, chunk_episodes: int, cpus: float, gpus: float, retries: int) -> None:
    from darom.experiments.presets import get_preset

    get_preset(preset)
    parse_tables(tables)
    if seeds is not None and (not seeds or any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in seeds)):
        raise ValueError(f"seeds must be non-negative integers, got {seeds!r}")
    check_choice("backend", backend, tuple(BACKENDS))
    if address is not None and (backend != "ray" or not _ADDRESS.match(str(address))):
        raise ValueError(f"--address {address!r} needs --backend ray and is auto, local or HOST:PORT")
    for name, value, low in (("jobs", jobs, 1), ("chunk_episodes", chunk_episodes, 1), ("retries", retries, 0)):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    if not (isinstance(cpus, (int, float)) and cpus > 0) or not (isinstance(gpus, (int, float)) and 0 <= gpus):
        raise ValueError(f"cpus_per_task must be > 0 and gpus_per_run >= 0, got {cpus!r}, {gpus!r}")
    existing = Path(out).absolute()
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir() or not os.access(existing, os.W_OK):
        raise ValueError(f"run folder {str(out)!r} is not writable ({existing} is not a writable folder)")


def sync_archive(p: Plan, out: str | os.PathLike, archive: str | os.PathLike) -> None:
    """Do the archive's part of a plan: copy the chunks played here and the finished runs' records
    into ``archive``, and the chunks it holds (that are missing here) into the run folder
    (:mod:`darom.experiments.archive`)."""
    from darom.experiments.archive import restore, store, store_run

    for job in p.to_store:
        store(job, out, archive)
    for job in p.to_restore:
        restore(job, out, archive, accept=bool(job.get("accepted")))
    for run_dir in p.records:
        store_run(run_dir, out, archive)


def run_grid(tables: str | Sequence[str], preset: str, seeds: Sequence[int] | None = None, backend: str = "local",
             address: str | None = None, jobs: int = 1, out: str | os.PathLike = "runs",
             overrides: dict[str, Any] | None = None, chunk_episodes: int = 50, cpus_per_task: float = 1,
             gpus_per_run: float = 0, retries: int = 2, progress_interval: float = 30.0,
             profiles: dict[str, Sequence[str]] | None = None, log: TextIO | None = None,
             trained_only: bool = False, archive: str | os.PathLike | None = None,
             methods: Sequence[str] | None = None, accept_archived: bool | None = None,
             difficulties: Sequence[str] | None = None) -> dict[str, Any]:
    """Run (the missing part of) a grid; returns counts of done / cached / failed work.

    :param tables: ``main``, ``ablation``, ``profiles``, comma-separated or a list
    :param preset: a name of :data:`darom.experiments.presets.PRESETS`
    :param seeds: training seeds (default: the preset's)
    :param backend: ``local`` (worker processes) or ``ray``
    :param address: a Ray cluster (``auto``, ``HOST:PORT``); none starts a local Ray of ``jobs`` CPUs
    :param jobs: worker processes (local) or CPUs of the local Ray
    :param out: the run folder (on a cluster: a path every node sees)
    :param overrides: preset keys to change, e.g. ``{"timesteps": 200}``
    :param chunk_episodes: evaluation episodes per task
    :param cpus_per_task: Ray ``num_cpus`` of every task (and its threads)
    :param gpus_per_run: Ray ``num_gpus`` of a training task, e.g. 0.25 (4 runs share a GPU)
    :param retries: Ray ``max_retries`` of a task (it resumes from its checkpoint)
    :param progress_interval: seconds between two progress reports
    :param profiles: evaluation delay profiles per grid kind
    :param log: where progress lines go (default stderr)
    :param trained_only: train nothing; evaluate the rows whose training runs are finished (see :func:`plan`)
    :param archive: a folder of evaluation chunks shared with other machines (:mod:`darom.experiments.archive`,
        e.g. committed): chunks are taken from it, and every chunk played and every run trained goes into
        it as soon as it finishes (an interrupted grid loses only what was unfinished)
    :param methods: only these methods' runs and rows (e.g. ``["linear-predictor"]``)
    :param accept_archived: archived chunks and records of another key (or made before complete keys)
        stand in; every row they feed says so (:func:`darom.experiments.plan.plan`)
    :param difficulties: only these difficulties' runs and rows (e.g. ``["hard"]``)
    """
    _check(tables, preset, seeds, backend, address, jobs, out, chunk_episodes, cpus_per_task, gpus_per_run, retries)
    parse_methods(methods)
    if archive is not None:
        from darom.validation import check_output_dir

        check_output_dir(archive, "--archive (the folder of evaluation chunks)")
    log = log or sys.stderr
    from darom.experiments.presets import resolve_preset

    resolved = resolve_preset(preset, overrides, seeds)  # once: every run and evaluation receives this one
    p = plan(tables, resolved, None, out, None, chunk_episodes, profiles, trained_only, archive, methods,
             accept_archived, difficulties)
    if archive is not None:
        sync_archive(p, out, archive)
    rows = {r.id: r for r in p.rows}
    tasks = {t.id: t for t in p.trainings + [c for r in p.rows for c in r.chunks]}
    state = {tid: "waiting" for tid in tasks}
    state.update({tid: "cached" for tid in p.cached_trainings})
    row_state = {r.id: "cached" if r.cached else "partial" if r.partial else "waiting" for r in p.rows}
    errors: dict[str, str] = {}
    start = time.time()

    def say(msg: str) -> None:
        print(f"[grid {time.strftime('%H:%M:%S')}] {msg}", file=log, flush=True)

    say(f"{preset}: {len(p.trainings) + len(p.cached_trainings) + len(p.archived)} training runs "
        f"({len(p.cached_trainings)} cached, {len(p.archived)} archived: no chunk needs them), "
        f"{len(p.rows)} evaluations ({sum(r.cached for r in p.rows)} cached, "
        f"{sum(len(r.chunks) for r in p.rows)} chunks to run); backend {backend}; run folder {Path(out).absolute()}")
    for line in p.notes:  # one line per run or row whose stored key is not today's
        say(line)
    if p.skipped:
        rows_out = [s for s in p.skipped if s.startswith("eval ")]
        say(f"trained only: {len(p.skipped) - len(rows_out)} training runs not finished, so {len(rows_out)} "
            f"rows skipped (the episodes of their trained seeds are played and kept): "
            f"{', '.join(r[5:] for r in rows_out)}")
    from darom.experiments.executors import LocalExecutor, RayExecutor

    runner = None
    in_flight: dict[Any, str] = {}
    try:
        if tasks:
            runner = RayExecutor(address, jobs, cpus_per_task, gpus_per_run, retries) if backend == "ray" else LocalExecutor(jobs)
        last_report = time.time()
        elsewhere: dict[str, float] = {}  # training runs another process writes: when they were last looked at
        while any(s in ("waiting", "queued", "elsewhere") for s in state.values()):
            _look_elsewhere(tasks, state, elsewhere, say)
            for tid, task in tasks.items():
                if state[tid] != "waiting":
                    continue
                if any(state[d] == "failed" for d in task.deps):
                    blocked = ", ".join(d for d in task.deps if state[d] == "failed")
                    state[tid], errors[tid] = "failed", f"needs {blocked}"
                elif all(state[d] in ("done", "cached") for d in task.deps):
                    in_flight[runner.submit(task)], state[tid] = tid, "queued"
            for handle in runner.wait(list(in_flight), timeout=1.0):
                tid = in_flight.pop(handle)
                try:
                    result = runner.result(handle)
                    if isinstance(result, dict) and "elsewhere" in result:
                        state[tid], elsewhere[tid] = "elsewhere", time.time()
                        say(f"running elsewhere: {tid} is being trained by {result['elsewhere']}; moving on, "
                            f"and taking it over if that process ends without finishing it")
                        continue
                    state[tid] = "done"
                    if archive is not None:  # at once, so that an interrupted grid keeps what it finished
                        from darom.experiments.archive import store, store_run

                        if tasks[tid].kind == "eval":
                            store(tasks[tid].job, out, archive)
                        else:
                            store_run(tasks[tid].job["run_dir"], out, archive)
                    say(f"done {tid}")
                except Exception as exc:  # a failed task is counted and named; the grid goes on
                    lines = [ln for ln in str(exc).splitlines() if ln.strip()] or [type(exc).__name__]
                    state[tid], errors[tid] = "failed", lines[-1].strip()
                    say(f"FAILED {tid}: {errors[tid]}")
            for rid, row in rows.items():
                if row_state[rid] == "waiting" and row.chunks and all(state[c.id] == "done" for c in row.chunks):
                    merge_chunks(row)
                    row_state[rid] = "done"
                    say(f"done {rid} (merged {len(row.chunks)} chunks)")
                elif row_state[rid] == "waiting" and any(state[c.id] == "failed" for c in row.chunks):
                    row_state[rid], errors[rid] = "failed", "a chunk failed"
            if time.time() - last_report >= progress_interval:
                last_report = time.time()
                _report(say, p, state, start)
            if not in_flight:  # only runs elsewhere to wait for
                time.sleep(1.0)
    finally:
        if runner is not None:
            runner.close()
    if archive is not None:  # and those trained elsewhere meanwhile (a run already there is left as it is)
        from darom.experiments.archive import store_run

        for t in p.trainings:
            if state[t.id] in ("done", "cached"):
                store_run(t.job["run_dir"], out, archive)
    return _result(preset, tables, backend, out, p, state, row_state, errors, start)


def _look_elsewhere(tasks: dict[str, Task], state: dict[str, str], elsewhere: dict[str, float], say: Any,
                    every_s: float = 2.0) -> None:
    """Look again at the training runs another process writes (every ``every_s``): one it finished
    is cached; one it left unfinished (killed) waits to be submitted again, and is taken over."""
    from darom.locks import busy
    from darom.experiments.runs import is_done

    for tid, seen in list(elsewhere.items()):
        if time.time() - seen < every_s:
            continue
        run_dir = tasks[tid].job["run_dir"]
        if busy(run_dir) is not None:
            elsewhere[tid] = time.time()
            continue
        del elsewhere[tid]
        if is_done(run_dir):
            state[tid] = "cached"
            say(f"done {tid} (trained elsewhere)")
        else:
            state[tid] = "waiting"
            say(f"{tid}: its other writer ended without finishing it; taking it over")


def _report(say: Any, p: Plan, state: dict[str, str], start: float) -> None:
    from darom.experiments.progress import format_line, read_progress

    counts = {k: sum(1 for t in p.trainings if state[t.id] == k) for k in ("done", "queued", "waiting", "failed")}
    chunks = [c for r in p.rows for c in r.chunks]
    running = []
    for t in p.trainings:
        prog = read_progress(Path(t.job["run_dir"]) / "progress.json") if state[t.id] == "queued" else None
        if prog and prog.get("updated", 0) >= start and prog.get("state") == "running":
            running.append(format_line(t.id[6:], prog))
    say(f"training: {counts['done']} done, {len(running)} running, {counts['queued'] - len(running)} queued, "
        f"{counts['waiting']} waiting, {len(p.cached_trainings)} cached, {counts['failed']} failed; "
        f"evaluation chunks: {sum(state[c.id] == 'done' for c in chunks)}/{len(chunks)} done, "
        f"{sum(state[c.id] == 'queued' for c in chunks)} in flight, "
        f"{sum(state[c.id] == 'failed' for c in chunks)} failed"
        + (f"; {sum(state[t.id] == 'elsewhere' for t in p.trainings)} training runs running elsewhere"
           if any(state[t.id] == "elsewhere" for t in p.trainings) else ""))
    for line in running:
        say("  " + line)


def _result(preset: str, tables: Any, backend: str, out: Any, p: Plan, state: dict[str, str],
            row_state: dict[str, str], errors: dict[str, str], start: float) -> dict[str, Any]:
    from darom.utils import atomic_write_json

    train_ids = [t.id for t in p.trainings] + p.cached_trainings
    training = {k: sum(state[t] == k for t in train_ids) for k in ("done", "cached", "failed")}
    training["archived"] = len(p.archived)
    evaluation = {k: sum(v == k for v in row_state.values()) for k in ("done", "cached", "failed", "partial")}
    failed = {tid: errors[tid] for tid in train_ids if state[tid] == "failed"}
    failed.update({rid: errors[rid] for rid, v in row_state.items() if v == "failed"})
    result = {"preset": preset, "tables": parse_tables(tables), "backend": backend,
              "training": {"total": len(train_ids) + len(p.archived), **training}, "evaluation": {"total": len(row_state), **evaluation},
              **{k: training[k] + evaluation[k] for k in ("done", "cached", "failed")},
              "failed_runs": failed, "skipped": p.skipped, "runs_dir": str(Path(out).absolute()),
              "summaries": [str(r.out.absolute() / "summary.json") for r in p.rows
                            if row_state[r.id] not in ("failed", "partial")],
              "wall_s": round(time.time() - start, 1)}
    name = f"grid-{preset}-{'+'.join(result['tables'])}.json"
    result["status_file"] = str(atomic_write_json(Path(out) / name, result).absolute())
    return result


def grid_summaries(kind: str, preset: str, out: str | os.PathLike = "runs", profiles: Sequence[str] | None = None,
                   overrides: dict[str, Any] | None = None, seeds: Sequence[int] | None = None,
                   archive: str | os.PathLike | None = None, accept_archived: bool | None = None
                   ) -> list[dict[str, Any]]:
    """The finished summaries of a table's rows, in grid order (``FileNotFoundError`` if one is missing).

    :param archive: the grid's archive (a row made from archived episodes of another key is named by it)
    :param accept_archived: as :func:`run_grid`'s (``None``: ``$DAROM_ACCEPT_ARCHIVED``)
    """
    from darom.experiments.evaluation import cached_summary

    rows = plan([k for k, v in TABLES.items() if v == kind][0], preset, seeds, out, overrides,
                profiles={kind: profiles} if profiles else None, archive=archive,
                accept_archived=accept_archived).rows
    missing = [r.id for r in rows if not r.cached]
    if missing:
        raise FileNotFoundError(f"evaluations not run yet: {', '.join(missing)} (python -m darom grid ...)")
    return [cached_summary(r.out, r.key) for r in rows]


def evaluate_grid(kind: str, preset: str, out: str | os.PathLike = "runs", jobs: int = 1,
                  profiles: Sequence[str] = ("uniform",), overrides: dict[str, Any] | None = None,
                  **grid_options: Any) -> list[dict[str, Any]]:
    """Train what is missing, then evaluate a table's rows (:func:`darom.experiments.jobs.evaluation_jobs`,
    through :func:`run_grid`); returns the summaries in table order. Finished evaluations are reused.

    :param grid_options: more options of :func:`darom.experiments.grid.run_grid` (``backend="ray"``, ``address``, ...)
    """
    result = run_grid([kind], preset, out=out, jobs=jobs, overrides=overrides, profiles={kind: tuple(profiles)},
                      **grid_options)
    if result["failed"]:
        raise RuntimeError(f"{result['failed']} runs of the {kind} grid failed: {result['failed_runs']}")
    return grid_summaries(kind, preset, out, tuple(profiles), overrides, grid_options.get("seeds"),
                          grid_options.get("archive"), grid_options.get("accept_archived"))


def load_grid_curves(kind: str, preset: str, out: str | os.PathLike = "runs",
                     overrides: dict[str, Any] | None = None, archive: str | os.PathLike | None = None,
                     accept_archived: bool | None = None) -> dict[tuple[str, str], Any]:
    """Learning curves (``curves.csv``) of a table's runs, first training seed.

    :param archive: where a run that is not under ``out`` has its record
        (:func:`darom.experiments.archive.archived_record`: only under today's key, unless ``accept_archived``)
    :param accept_archived: as :func:`run_grid`'s (``None``: ``$DAROM_ACCEPT_ARCHIVED``)
    """
    from darom.agents.methods import get_method
    from darom.experiments.archive import archived_record
    from darom.experiments.jobs import table_cells
    from darom.experiments.keys import accepting
    from darom.experiments.presets import resolve_preset
    from darom.experiments.runs import is_done, load_curves, resolve_config, run_dir_for, stale

    resolved = resolve_preset(preset, overrides)
    seed = resolved["train_seeds"][0]
    curves = {}
    for method, difficulty in table_cells(kind):
        if get_method(method).learned:
            config = resolve_config(method, difficulty, seed, resolved)
            d = run_dir_for(config, out)
            if not ((d / "curves.csv").exists() and (not is_done(d) or stale(d, config) is None)):
                d = None
                if archive is not None:
                    entry, difference = archived_record(archive, config, out, resolved)
                    d = entry if entry is not None and (difference is None or accepting(accept_archived)) else None
            if d is not None:
                curves[(method, difficulty)] = load_curves(d)
    return curves
