"""The paper's experiment grids, run in worker processes and cached on disk.

- main results: every method of the main table x Easy/Medium/Hard;
- ablations: the ablation variants (without the safety controller, as in the paper; ``ablation_sc``
  with it) and the full DAROM-GRU, Hard;
- delay profiles: DAROM-GRU trained on uniform delays, evaluated on all five.

Training runs and evaluations are pure functions of their configs and reused
when they exist (see :mod:`darom.training`, :func:`darom.evaluation.evaluate`), so
rerunning a grid only does the missing work. Each job runs in its own process
(one libsumo each); ``jobs`` of them at a time. :func:`evaluate_grid` runs
through :func:`darom.grid.run_grid` (``python -m darom grid``), which also
runs the grid on a Ray cluster.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Iterable, Sequence

from darom.methods import ABLATION_METHODS, ABLATION_SC_METHODS, DIFFICULTIES, MAIN_METHODS, get_method
from darom.presets import get_preset, table_seeds

DELAY_PROFILE_METHOD = "darom-gru"


def grid(kind: str) -> list[tuple[str, str]]:
    """(method, difficulty) pairs of a table: ``main``, ``ablation`` (the paper's: variants without the
    safety controller), ``ablation_sc`` (the option: every variant with it) or ``delay_profiles``."""
    if kind == "main":
        return [(m, d) for d in DIFFICULTIES for m in MAIN_METHODS]
    if kind == "ablation":
        return [(m, "hard") for m in ABLATION_METHODS]
    if kind == "ablation_sc":
        return [(m, "hard") for m in ABLATION_SC_METHODS]
    if kind == "delay_profiles":
        return [(DELAY_PROFILE_METHOD, "hard")]
    raise ValueError(f"unknown grid {kind!r}; allowed: main, ablation, ablation_sc, delay_profiles")


def training_jobs(kinds: Iterable[str], preset: str, seeds: Sequence[int] | None = None) -> list[dict[str, Any]]:
    """Distinct training runs the given tables need (learned methods x the protocol's train seeds;
    ``seeds`` replaces the preset's ``train_seeds``)."""
    cfg = get_preset(preset)
    if seeds is not None:
        cfg["train_seeds"] = list(seeds)
    seeds = table_seeds(cfg)[0]
    seen, jobs = set(), []
    for kind in kinds:
        for method, difficulty in grid(kind):
            for seed in seeds:
                if get_method(method).learned and (method, difficulty, seed) not in seen:
                    seen.add((method, difficulty, seed))
                    jobs.append({"method": method, "difficulty": difficulty, "seed": seed, "preset": preset})
    return jobs


def evaluation_jobs(kind: str, preset: str, out: str | os.PathLike = "runs", profiles: Sequence[str] = ("uniform",),
                    overrides: dict[str, Any] | None = None, seeds: Sequence[int] | None = None
                    ) -> list[dict[str, Any]]:
    """The evaluations of a table's grid with its preset's protocol, in grid order.

    The preset's ``table_protocol`` (:func:`darom.presets.table_seeds`): every
    training seed evaluated once, or (the paper's protocol, and any single seed)
    ``table_repeats`` evaluation seeds re-running the first seed's model.
    ``seeds`` replaces the preset's ``train_seeds``; ``overrides`` apply to the
    protocol too (``env.*``, ``table_episodes``). The interval (``interval``,
    :data:`darom.evaluation.INTERVALS`) is the paper's 1.96·sd/√n under its protocol,
    else Student-t.
    """
    from darom.presets import apply_overrides
    from darom.training import resolve_config, run_dir_for

    cfg = apply_overrides(get_preset(preset), overrides)
    if seeds is not None:
        cfg["train_seeds"] = list(seeds)
    seeds, eval_seeds, protocol = table_seeds(cfg)
    todo = []
    for method, difficulty in grid(kind):
        runs = [str(run_dir_for(resolve_config(method, difficulty, s, preset, overrides=overrides), out))
                for s in seeds] if get_method(method).learned else [None]
        for profile in profiles:
            todo.append({"method": method, "difficulty": difficulty, "profile": profile,
                         "episodes": cfg["table_episodes"], "seeds": eval_seeds,
                         "run": runs if len(runs) > 1 else runs[0], "env_config": cfg["env"],
                         "interval": "normal" if protocol == "paper" else "t",
                         "out": str(Path(out) / "eval" / preset / method / difficulty / profile)})
    return todo


def evaluate_grid(kind: str, preset: str, out: str | os.PathLike = "runs", jobs: int = 1,
                  profiles: Sequence[str] = ("uniform",), overrides: dict[str, Any] | None = None,
                  **grid_options: Any) -> list[dict[str, Any]]:
    """Train what is missing, then evaluate a table's grid (see :func:`evaluation_jobs`);
    returns the summaries in grid order. Finished evaluations are reused.

    :param grid_options: more options of :func:`darom.grid.run_grid` (``backend="ray"``, ``address``, ...)
    """
    from darom.grid import grid_summaries, run_grid

    result = run_grid([kind], preset, out=out, jobs=jobs, overrides=overrides, profiles={kind: tuple(profiles)},
                      **grid_options)
    if result["failed"]:
        raise RuntimeError(f"{result['failed']} runs of the {kind} grid failed: {result['failed_runs']}")
    return grid_summaries(kind, preset, out, tuple(profiles), overrides, grid_options.get("seeds"))


def load_grid_curves(kind: str, preset: str, out: str | os.PathLike = "runs",
                     overrides: dict[str, Any] | None = None,
                     archive: str | os.PathLike | None = None) -> dict[tuple[str, str], Any]:
    """Learning curves (``curves.csv``) of a table's runs, first training seed.

    :param archive: where a run that is not under ``out`` has its record (:func:`darom.archive.run_record`)
    """
    from darom.archive import run_record
    from darom.training import load_curves, resolve_config, run_dir_for

    seed = get_preset(preset)["train_seeds"][0]
    curves = {}
    for method, difficulty in grid(kind):
        if get_method(method).learned:
            d = run_record(run_dir_for(resolve_config(method, difficulty, seed, preset, overrides=overrides), out),
                           out, archive)
            if d is not None:
                curves[(method, difficulty)] = load_curves(d)
    return curves
