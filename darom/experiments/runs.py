"""A training run's folder: its config, its name, and the files others read.

A run is a pure function of its resolved config (:func:`resolve_config`: every default included, the
env's whole config and the safety controller's settings), the data it reads, the code of the stages it
runs and the library versions: its key (:mod:`darom.experiments.keys`). Its directory
``<out>/<method>/<difficulty>/s<seed>-<config hash>`` (:func:`run_dir_for`) holds:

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
- ``key.json``: the run's key as it started (:func:`run_key`: config hash, data hashes, code fingerprint,
  versions; with ``commit``), so that an interrupted run resumes only under its own key;
- ``done.json``: written last, with the ``key`` and ``commit`` it was trained under (``format`` 2); a run
  with it is reused only while that key is today's (:func:`stale`), else it is trained again from
  scratch and says so in one line (:func:`stale_line`);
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
from darom.experiments.presets import steps_for
from darom.utils import atomic_write
from darom.validation import check_number

DEFAULT_OUT = Path(os.environ.get("DAROM_RUNS", "runs"))


def resolve_config(method: str, difficulty: str = "hard", seed: int = 0, preset: str | dict[str, Any] = "quick",
                   timesteps: int | None = None, delay_profile: str = "uniform", max_delay: int = 20,
                   overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """The whole config of a training run (what its hash names), every default included: the env's
    resolved config (:func:`darom.scenario.config.merge_config` of the preset's ``env``), the keys where
    the training env differs (``train_env``), and the safety controller's settings (``safety``,
    ``None`` for a method without it). Its key (:func:`run_key`) adds data, code and versions.

    :param method: a name of :data:`darom.agents.methods.METHODS` that is learned
    :param difficulty: ``"easy"``, ``"medium"`` or ``"hard"``
    :param seed: training seed (SAC, the environment's traffic and delays)
    :param preset: a name of :data:`darom.experiments.presets.PRESETS`, or a preset resolved once
        (:func:`darom.experiments.presets.resolve_preset`, overrides applied and checked: then ``overrides``
        must be ``None``)
    :param timesteps: env steps; ``None`` takes the preset's for this method and
        difficulty (:func:`darom.experiments.presets.steps_for`)
    :param delay_profile: training delay profile (the paper: uniform)
    :param max_delay: Ω_max in steps
    :param overrides: preset keys to change, e.g. ``{"sac.batch_size": 256}``
    :raises ValueError: any bad value (types and ranges of every key are checked)
    """
    import json
    from dataclasses import asdict

    from darom.agents.safety import SafetyConfig
    from darom.delay.profiles import check_max_delay
    from darom.delay.specs import profile_spec
    from darom.experiments.presets import resolve_preset

    if not isinstance(method, str):
        raise ValueError(f"method must be a method name, got {method!r}")
    m = get_method(method)
    if not m.learned:
        raise ValueError(f"method {method!r} is a controller, not a learned agent: nothing to train")
    check_difficulty(difficulty)
    seed = check_number("seed", seed, integer=True, low=0)
    cfg = dict(resolve_preset(preset, overrides))
    name = cfg.pop("preset")
    if timesteps is not None:
        cfg["timesteps"] = check_number("timesteps", timesteps, integer=True, low=1)
    else:
        cfg["timesteps"] = steps_for(cfg, method, difficulty)
    max_delay = check_max_delay(max_delay)
    profile = profile_spec(delay_profile, max_delay)
    for key in ("train_seeds", "table_episodes", "table_repeats", "table_protocol", "timesteps_by_method",
                "claims_interims"):  # what the tables and claims read, not what a run trains
        cfg.pop(key, None)
    cfg["env"], cfg["train_env"] = resolved_env(cfg.get("env") or {}, cfg.get("train_env") or {})
    return {"method": m.to_dict(), "difficulty": difficulty, "seed": seed, "preset": name,
            "delay_profile": profile, "max_delay": max_delay, **cfg,
            "safety": json.loads(json.dumps(asdict(SafetyConfig()))) if m.safety else None}  # as JSON holds it


def resolved_env(env: dict[str, Any], train_env: dict[str, Any] | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """(the whole env config of the evaluations, the top-level keys where the training env's whole config
    differs from it): ``{**env, **train_env}`` is then the training env's whole config.

    Every key of :func:`darom.scenario.config.default_config` is there but ``warm_state_split`` when the
    preset does not give it: which warm states an episode restores is then the code's to say (training:
    "train", every evaluation: "heldout", :func:`darom.scenario.config.heldout_config`).

    :param env: env config overrides (a preset's ``env``)
    :param train_env: env config overrides for the training env only (a preset's ``train_env``)
    """
    from darom.scenario.config import merge_config
    from darom.utils import overlay

    def whole(override: dict[str, Any]) -> dict[str, Any]:
        cfg = merge_config(override)
        return cfg if "warm_state_split" in override else {k: v for k, v in cfg.items() if k != "warm_state_split"}

    full = whole(env)
    if not train_env:
        return full, {}
    trained = whole(overlay(env, train_env))
    return full, {k: v for k, v in trained.items() if full.get(k) != v}


def run_key(config: dict[str, Any]) -> dict[str, Any]:
    """A training run's whole key (:func:`darom.experiments.keys.make_key`): its config without the preset's
    name, the data it reads, the training code and the library versions."""
    from darom.experiments.keys import make_key

    return make_key(config, "train", env={**config["env"], **(config.get("train_env") or {})})


def run_dir_for(config: dict[str, Any], out: str | os.PathLike | None = None) -> Path:
    """Where a config's run lives."""
    base = Path(out) if out is not None else DEFAULT_OUT
    from darom.experiments.keys import config_id

    return base / config["method"]["name"] / config["difficulty"] / f"s{config['seed']}-{config_id(config)}"


def related_runs(config: dict[str, Any], out: str | os.PathLike | None = None,
                 ignore: tuple[str, ...] = ("preset",)) -> list[tuple[Path, dict[str, Any]]]:
    """Runs (folder, config) of ``config``'s method, difficulty and seed whose configs equal it in
    every key but ``ignore``, in name order (``config``'s own run included when it exists).

    :param config: a resolved config (:func:`resolve_config`)
    :param out: root folder of runs
    :param ignore: keys that may differ, e.g. ``("preset", "timesteps")``
    """
    from darom.experiments.keys import keyed_config

    want = keyed_config(config, ignore)
    folder = run_dir_for(config, out).parent
    found = []
    for other in sorted(folder.glob(f"s{config['seed']}-*")) if folder.is_dir() else []:
        try:
            theirs = read_run_config(other)
        except (OSError, DamagedArtifact):  # a damaged run is never used (its own train names it)
            continue
        if theirs is None:
            continue
        if keyed_config(theirs, ignore) == want:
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
    return next((d for d in found if (is_done(d) and stale(d, config) is None) or not finished), None)


def stale(run_dir: str | os.PathLike, config: dict[str, Any], done: dict[str, Any] | None = None) -> str | None:
    """What differs between a finished run's key (its ``done.json``) and the key ``config``'s run has
    today (:func:`run_key`), in a few words; ``None`` when the run may be reused.

    :param run_dir: a finished run (or its archived record)
    :param config: the resolved config it is to stand for
    :param done: its ``done.json`` when already read
    """
    from darom.experiments.keys import differs

    done = done if done is not None else (read_done(run_dir) or {})
    return differs(done.get("key"), run_key(config), done.get("format", 1))


def stale_line(run_dir: str | os.PathLike, config: dict[str, Any], difference: str, action: str) -> str:
    """The one line a mismatched run prints: ``run darom-gru/hard/s0-ab12: code differs in ...; retraining``."""
    d = Path(run_dir)
    return f"run {config['method']['name']}/{config['difficulty']}/{d.name}: {difference}; {action}"


def sibling_difference(config: dict[str, Any], out: str | os.PathLike | None = None) -> str | None:
    """For a run not made yet: what differs from the newest finished run of the same method, difficulty and
    seed (another config), e.g. ``config differs in env.reward.step_cost (0.3 -> 0.35); code differs in
    darom/scenario/reward.py``; ``None`` when there is none."""
    from darom.experiments.keys import differs

    own = run_dir_for(config, out)
    folder = own.parent
    best = None
    for other in folder.glob(f"s{config['seed']}-*") if folder.is_dir() else []:
        if other == own:
            continue
        try:
            theirs, done = read_run_config(other), read_done(other)
        except (OSError, DamagedArtifact):
            continue
        if theirs is None or done is None or not _same_kind(theirs, config):
            continue
        when = (other / "done.json").stat().st_mtime
        if best is None or when > best[0]:
            best = (when, theirs, done)
    if best is None:
        return None
    return differs(best[2].get("key"), run_key(config), best[2].get("format", 1), best[1], config)


def _same_kind(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Whether two runs are of the same kind: method, difficulty, seed, delay profile and Ω_max (the rest
    may differ: what :func:`sibling_difference` names)."""
    return all(a.get(k) == b.get(k) for k in ("method", "difficulty", "seed", "delay_profile", "max_delay"))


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
    from darom.experiments.keys import config_id

    run_dir = Path(run_dir)

    def check(value: Any) -> str | None:
        problem = has_keys("method", "difficulty", "seed")(value)
        if problem is None and not run_dir.name.endswith(f"-{config_id(value)}"):
            return f"holds a config whose hash {config_id(value)} is not the one in the folder's name"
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
