"""A training run's folder: its config, its name, and the files others read.

A run is a pure function of its resolved config (:func:`resolve_config`). Its directory
``<out>/<method>/<difficulty>/s<seed>-<hash>`` (:func:`run_dir_for`) holds:

- ``config.json``: the whole resolved config (written first);
- ``model.zip``: the final SB3 model (``SAC.load`` reloads it);
- ``best_model.zip``: the best in-training evaluation (:func:`darom.experiments.sac_run.selection_key`), when
  evaluation runs; ``best_model.json``: that evaluation, its ``env_steps`` included;
- ``curves.csv``: per training episode: env steps, DAROM return, success,
  critic loss, actor loss, entropy coefficient (the learning-curve figures, :func:`load_curves`);
- ``evals.csv``: the in-training held-out evaluations (:func:`load_evals`);
- ``logs/``: SB3's human-readable ``log.txt`` and ``progress.csv``;
- ``checkpoint/step-<n>/``: model + replay buffer every ``checkpoint_freq`` steps
  (``checkpoint.json`` written last marks it complete); a rerun of an
  interrupted run resumes from the newest complete one (the replay buffer,
  1.09 GB for the paper preset, is written once per checkpoint, never more often);
- ``done.json``: written last; a run with it is reused, never retrained (:func:`is_done`);
- ``failed.json``: the error of a run that raised; a rerun of a failed run
  discards its partial files and trains it again from scratch.

The preset's *name* is part of the config (and so of the hash) but changes nothing in training:
a run whose config differs from a finished one only in ``preset`` is that run (:func:`equivalent_run`).
Training itself is :mod:`darom.experiments.training`.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pandas as pd

from darom.agents.methods import check_difficulty, get_method
from darom.artifacts import DamagedArtifact, has_keys, read_csv, read_json, rerun_fix
from darom.experiments.presets import apply_overrides, check_run_config, get_preset, steps_for
from darom.utils import atomic_write, config_hash
from darom.validation import check_number

DEFAULT_OUT = Path(os.environ.get("DAROM_RUNS", "runs"))


def resolve_config(method: str, difficulty: str = "hard", seed: int = 0, preset: str = "quick",
                   timesteps: int | None = None, delay_profile: str = "uniform", max_delay: int = 20,
                   overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """The whole config of a training run (what its hash names).

    :param method: a name of :data:`darom.agents.methods.METHODS` that is learned
    :param difficulty: ``"easy"``, ``"medium"`` or ``"hard"``
    :param seed: training seed (SAC, the environment's traffic and delays)
    :param preset: a name of :data:`darom.experiments.presets.PRESETS`
    :param timesteps: env steps; ``None`` takes the preset's for this method and
        difficulty (:func:`darom.experiments.presets.steps_for`)
    :param delay_profile: training delay profile (the paper: uniform)
    :param max_delay: Ω_max in steps
    :param overrides: preset keys to change, e.g. ``{"sac.batch_size": 256}``
    :raises ValueError: any bad value (types and ranges of every key are checked)
    """
    from darom.delay.profiles import check_max_delay
    from darom.delay.specs import profile_spec

    if not isinstance(method, str):
        raise ValueError(f"method must be a method name, got {method!r}")
    m = get_method(method)
    if not m.learned:
        raise ValueError(f"method {method!r} is a controller, not a learned agent: nothing to train")
    check_difficulty(difficulty)
    seed = check_number("seed", seed, integer=True, low=0)
    if not isinstance(preset, str):
        raise ValueError(f"preset must be a preset name, got {preset!r}")
    cfg = apply_overrides(get_preset(preset), overrides)
    if timesteps is not None:
        cfg["timesteps"] = check_number("timesteps", timesteps, integer=True, low=1)
    check_run_config(cfg)
    cfg["timesteps"] = cfg["timesteps"] if timesteps is not None else steps_for(cfg, method, difficulty)
    max_delay = check_max_delay(max_delay)
    profile = profile_spec(delay_profile, max_delay)
    for key in ("train_seeds", "table_episodes", "table_repeats", "table_protocol", "timesteps_by_method",
                "claims_interims"):  # what the tables and claims read, not what a run trains
        cfg.pop(key, None)
    return {"method": m.to_dict(), "difficulty": difficulty, "seed": seed, "preset": preset,
            "delay_profile": profile, "max_delay": max_delay, **cfg}


def run_dir_for(config: dict[str, Any], out: str | os.PathLike | None = None) -> Path:
    """Where a config's run lives."""
    base = Path(out) if out is not None else DEFAULT_OUT
    return base / config["method"]["name"] / config["difficulty"] / f"s{config['seed']}-{config_hash(config)}"


def related_runs(config: dict[str, Any], out: str | os.PathLike | None = None,
                 ignore: tuple[str, ...] = ("preset",)) -> list[tuple[Path, dict[str, Any]]]:
    """Runs (folder, config) of ``config``'s method, difficulty and seed whose configs equal it in
    every key but ``ignore``, in name order (``config``'s own run included when it exists).

    :param config: a resolved config (:func:`resolve_config`)
    :param out: root folder of runs
    :param ignore: keys that may differ, e.g. ``("preset", "timesteps")``
    """
    want = {k: v for k, v in config.items() if k not in ignore}
    folder = run_dir_for(config, out).parent
    found = []
    for other in sorted(folder.glob(f"s{config['seed']}-*")) if folder.is_dir() else []:
        try:
            theirs = read_run_config(other)
        except (OSError, DamagedArtifact):  # a damaged run is never used (its own train names it)
            continue
        if theirs is None:
            continue
        if {k: v for k, v in theirs.items() if k not in ignore} == want:
            found.append((other, theirs))
    return found


def equivalent_run(config: dict[str, Any], out: str | os.PathLike | None = None,
                   finished: bool = True) -> Path | None:
    """A run whose config equals ``config`` in everything but the preset's name, or None.

    :param config: a resolved config (:func:`resolve_config`)
    :param out: root folder of runs
    :param finished: only a finished one (else a finished one first, then any, e.g. one still training)
    """
    found = sorted((d for d, _ in related_runs(config, out)), key=lambda d: not is_done(d))
    return next((d for d in found if is_done(d) or not finished), None)


def is_done(run_dir: str | os.PathLike) -> bool:
    """Whether a run finished (its ``done.json`` exists).

    :raises DamagedArtifact: a ``done.json`` that is not a complete JSON object
    """
    return read_done(run_dir) is not None


def read_done(run_dir: str | os.PathLike) -> dict[str, Any] | None:
    """A run's ``done.json`` (checked), or ``None`` when it has none."""
    return read_json(Path(run_dir) / "done.json", fix=rerun_fix(run_dir), check=has_keys())  # older ones too


def read_run_config(run_dir: str | os.PathLike) -> dict[str, Any] | None:
    """A run's ``config.json`` (checked: a JSON object whose hash is the one in the folder's name),
    or ``None`` when it has none.

    :raises DamagedArtifact: a torn or edited ``config.json``
    """
    run_dir = Path(run_dir)

    def check(value: Any) -> str | None:
        problem = has_keys("method", "difficulty", "seed")(value)
        if problem is None and not run_dir.name.endswith(f"-{config_hash(value)}"):
            return f"holds a config whose hash {config_hash(value)} is not the one in the folder's name"
        return problem
    return read_json(run_dir / "config.json", fix=rerun_fix(run_dir), check=check)


def is_failed(run_dir: str | os.PathLike) -> bool:
    """Whether a run raised an error (its ``failed.json`` exists); a rerun retries it from scratch."""
    return (Path(run_dir) / "failed.json").exists()


def load_curves(run_dir: str | os.PathLike) -> pd.DataFrame:
    """The ``curves.csv`` of a run as a DataFrame (columns in :data:`darom.experiments.sac_run.CURVE_COLUMNS`).

    :raises FileNotFoundError: the run has no ``curves.csv``
    :raises DamagedArtifact: a damaged one
    """
    df = read_csv(Path(run_dir) / "curves.csv", fix=rerun_fix(run_dir), columns=("env_steps",))
    if df is None:
        raise FileNotFoundError(f"{Path(run_dir) / 'curves.csv'} does not exist: train the run first")
    return df


def load_evals(run_dir: str | os.PathLike) -> pd.DataFrame:
    """A run's in-training evaluations on its fixed held-out episodes (``evals.csv``: ``env_steps``,
    ``success_rate``, ``collision_rate``, ``no_merge_rate`` (%), ``avg_return``, ``avg_velocity`` (m/s));
    empty when the run has none (``eval_episodes`` = 0)."""
    df = read_csv(Path(run_dir) / "evals.csv", fix=rerun_fix(run_dir), columns=("env_steps", "success_rate"))
    return df if df is not None else pd.DataFrame(columns=["env_steps", "success_rate", "collision_rate",
                                                           "no_merge_rate"])


def write_csv(df: pd.DataFrame, path: str | os.PathLike) -> Path:
    """Atomically write a DataFrame as CSV."""
    return atomic_write(path, lambda tmp: df.to_csv(tmp, index=False))
