"""What each of the paper's tables needs: its cells, training runs and evaluations (pure, no I/O).

- main results: every method of the main table x Easy/Medium/Hard;
- ablations: the ablation variants (without the safety controller, as in the paper; ``ablation_sc``
  with it) and the full DAROM-GRU, Hard;
- delay profiles: DAROM-GRU trained on uniform delays, evaluated on all five.

:func:`table_cells` lists a table's (method, difficulty) cells, :func:`training_jobs` the runs
they train and :func:`evaluation_jobs` the evaluations of their rows. Training runs and
evaluations are pure functions of their configs and reused when they exist
(:mod:`darom.experiments.training`, :func:`darom.experiments.evaluation.evaluate`); "the grid" is
all of that work for some tables, planned and run by :mod:`darom.experiments.grid`
(``python -m darom grid``, locally or on a Ray cluster).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Iterable, Sequence

from darom.agents.methods import ABLATION_METHODS, ABLATION_SC_METHODS, DIFFICULTIES, MAIN_METHODS, get_method
from darom.experiments.presets import resolve_preset, table_seeds

DELAY_PROFILE_METHOD = "darom-gru"


def table_cells(kind: str) -> list[tuple[str, str]]:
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
    raise ValueError(f"unknown table {kind!r}; allowed: main, ablation, ablation_sc, delay_profiles")


def training_jobs(kinds: Iterable[str], preset: str | dict[str, Any], seeds: Sequence[int] | None = None,
                  overrides: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """Distinct training runs the given tables need (learned methods x the protocol's train seeds;
    ``seeds`` replaces the preset's ``train_seeds``), each with its resolved config (``config``,
    :func:`darom.experiments.runs.resolve_config`).

    :param preset: a preset's name, or a preset resolved once (:func:`darom.experiments.presets.resolve_preset`;
        then ``seeds`` and ``overrides`` are already in it)
    """
    from darom.experiments.runs import resolve_config

    cfg = resolve_preset(preset, overrides, seeds)
    seen, jobs = set(), []
    for kind in kinds:
        for method, difficulty in table_cells(kind):
            for seed in table_seeds(cfg)[0]:
                if get_method(method).learned and (method, difficulty, seed) not in seen:
                    seen.add((method, difficulty, seed))
                    jobs.append({"method": method, "difficulty": difficulty, "seed": seed, "preset": cfg["preset"],
                                 "config": resolve_config(method, difficulty, seed, cfg)})
    return jobs


def evaluation_jobs(kind: str, preset: str | dict[str, Any], out: str | os.PathLike = "runs",
                    profiles: Sequence[str] = ("uniform",), overrides: dict[str, Any] | None = None,
                    seeds: Sequence[int] | None = None) -> list[dict[str, Any]]:
    """The evaluations of a table's grid with its preset's protocol, in grid order.

    The preset's ``table_protocol`` (:func:`darom.experiments.presets.table_seeds`): every
    training seed evaluated once, or (the paper's protocol, and any single seed)
    ``table_repeats`` evaluation seeds re-running the first seed's model. Its ``episode_seeds`` are the
    tables' common random numbers (:func:`darom.experiments.episodes.table_episode_seeds`): every
    training seed and every method plays the same episodes.
    ``seeds`` replaces the preset's ``train_seeds``; ``overrides`` apply to the
    protocol too (``env.*``, ``table_episodes``). The interval (``interval``,
    :data:`darom.experiments.metrics.INTERVALS`) is the paper's 1.96·sd/√n under its protocol,
    else Student-t. ``env_config`` is the whole resolved env config (every default,
    :func:`darom.experiments.runs.resolved_env`) and ``env_override`` the preset's keys it came from.

    :param preset: a preset's name, or a preset resolved once (:func:`darom.experiments.presets.resolve_preset`)
    """
    from darom.experiments.episodes import table_episode_seeds
    from darom.experiments.runs import resolve_config, resolved_env, run_dir_for

    cfg = resolve_preset(preset, overrides, seeds)
    seeds, eval_seeds, protocol = table_seeds(cfg)
    env = resolved_env(cfg["env"])[0]
    todo = []
    for method, difficulty in table_cells(kind):
        runs = [str(run_dir_for(resolve_config(method, difficulty, s, cfg), out))
                for s in seeds] if get_method(method).learned else [None]
        episode_seeds = table_episode_seeds(len(eval_seeds), cfg["table_episodes"], independent=len(runs) > 1)
        for profile in profiles:
            todo.append({"method": method, "difficulty": difficulty, "profile": profile,
                         "episodes": cfg["table_episodes"], "seeds": eval_seeds, "episode_seeds": episode_seeds,
                         "run": runs if len(runs) > 1 else runs[0], "env_config": env,
                         "env_override": cfg["env"], "interval": "normal" if protocol == "paper" else "t",
                         "out": str(Path(out) / "eval" / cfg["preset"] / method / difficulty / profile)})
    return todo
