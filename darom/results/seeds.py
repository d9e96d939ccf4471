"""Every training seed that exists, where tables are written (issue 35).

A preset names the training seeds its grid trains (``train_seeds``: 0–2 on ``laptop``), but the claims'
campaign (``python -m darom settle``) brings the rows a claim reads to more (seeds 0–4, then 0–9). A table
written from such a row reads all of them, so that a rerun of the notebooks or of ``run_all.sh`` never takes
a row back to the preset's seeds:

- :func:`existing_seeds`: the training seeds of a (method, difficulty) whose run is finished in the run
  folder or whose record is in the archive, with exactly the config the preset (and overrides) give, sorted;
- :func:`table_summaries`: what the notebooks call instead of
  :func:`darom.experiments.grid.evaluate_grid`: the table's grid at the preset's seeds, then every learned
  row over its existing seeds (the preset's and the others, sorted), trained nothing
  (:func:`darom.experiments.grid.run_grid` with ``trained_only``: chunks come from the archive or are played
  with the models here), each row's summary with all of them (its ``n_seeds`` says how many).

The tables of :mod:`darom.results.interim` find such a row by its summary
(:func:`darom.results.interim.other_seeds_summary`).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Sequence


def existing_seeds(method: str, difficulty: str, preset: str, runs: str | os.PathLike = "runs",
                   overrides: dict[str, Any] | None = None, archive: str | os.PathLike | None = None) -> list[int]:
    """The training seeds of ``method`` on ``difficulty`` that exist: finished under ``runs``, or archived
    (:func:`darom.experiments.archive.archived_run`), with the config hash ``preset`` gives; sorted.

    :param archive: the archive folder of run records (``None``: the run folder only)
    """
    from darom.experiments.archive import archived_run, run_entry
    from darom.experiments.runs import is_done, resolve_config, run_dir_for

    candidates: set[int] = set()
    for base in [Path(runs)] + ([Path(archive) / "runs"] if archive is not None else []):
        folder = base / method / difficulty
        for d in sorted(folder.glob("s*-*")) if folder.is_dir() else []:
            head = d.name[1:].split("-", 1)[0]
            if head.isdigit():
                candidates.add(int(head))
    found = []
    for seed in sorted(candidates):
        run_dir = run_dir_for(resolve_config(method, difficulty, seed, preset, overrides=overrides), runs)
        if is_done(run_dir) or (archive is not None and archived_run(run_entry(archive, run_dir, runs)) is not None):
            found.append(seed)
    return found


def table_summaries(kind: str, preset: str, runs: str | os.PathLike = "runs", jobs: int = 1,
                    profiles: Sequence[str] = ("uniform",), overrides: dict[str, Any] | None = None,
                    **grid_options: Any) -> list[dict[str, Any]]:
    """A table's summaries in table order, each learned row over every training seed that exists.

    :param kind: ``main``, ``ablation``, ``ablation_sc`` or ``delay_profiles``
    :param grid_options: more options of :func:`darom.experiments.grid.run_grid` (``archive``, ``backend``, ...)
    """
    from darom.agents.methods import get_method
    from darom.experiments.evaluation import cached_summary
    from darom.experiments.grid import TABLES, evaluate_grid, plan, run_grid
    from darom.experiments.presets import resolve_preset, table_seeds

    summaries = evaluate_grid(kind, preset, runs, jobs, profiles, overrides, **grid_options)
    default = sorted(table_seeds(resolve_preset(preset, overrides))[0])
    table = next(k for k, v in TABLES.items() if v == kind)
    archive = grid_options.get("archive")
    options = {k: v for k, v in grid_options.items() if k not in ("seeds", "trained_only", "methods", "profiles")}
    out = []
    for summary in summaries:
        method, difficulty, profile = summary["method"], summary["difficulty"], summary["delay_profile"]
        seeds = sorted(set(default) | set(existing_seeds(method, difficulty, preset, runs, overrides, archive))) \
            if get_method(method).learned else default
        if seeds == default or len(seeds) < 2:
            out.append(summary)
            continue
        narrow = dict(profiles={kind: (profile,)}, methods=[method], difficulties=[difficulty])
        run_grid([table], preset, seeds, jobs=jobs, out=runs, overrides=overrides, trained_only=True,
                 **narrow, **options)
        rows = plan([table], preset, seeds, runs, overrides, **narrow).rows
        wider = cached_summary(rows[0].out, rows[0].key) if rows else None
        out.append(wider if wider is not None else summary)
    return out
