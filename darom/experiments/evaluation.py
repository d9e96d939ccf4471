"""The paper's evaluation protocol: ``darom.evaluate(...)`` or
``python -m darom evaluate --method M --difficulty D --delay-profile P --episodes N --seeds 0 1 2``.

- Deterministic policy; the episodes are environment seeds, decided in one place
  (:mod:`darom.experiments.episodes`): a table row passes ``episode_seeds``
  (:func:`darom.experiments.episodes.table_episode_seeds`: every training seed and every
  method meets the same episodes); without them episode ``i`` of evaluation seed ``s`` is
  :func:`episode_seed` ``(s, i)``. The key names the seeds played.
- With one training run, the seeds are re-runs of that model on different
  episodes (the paper's "repeated 3 times"); with one run per seed, they are
  independent training seeds. The summary says which (``protocol``).
- Metrics per episode: outcome, DAROM return (whatever the method trained
  on), mean ego speed, mean signed and mean absolute jerk (from ego speed
  differences), merge time, safety overrides. Per seed: the paper's rates and
  means; across seeds: mean and 95 % interval half-width (:func:`half_width`): Student-t
  (t_{0.975, n-1}·sd/√n) by default, or the paper's 1.96·sd/√n (``interval="normal"``), which
  with n = 3 seeds is 2.2 times too narrow; the summary's ``interval`` says which.
- An episode that SUMO failed (outcome ``sim_error``) is kept in
  ``episodes.csv`` with its error, counted in ``sim_error_rate`` (the four
  rates add up to 100%) and in ``sim_errors``, and left out of the means of
  return, speed and jerk (cut short by a fault, not by the policy).
- Episodes run in worker processes (one libsumo each) with ``workers > 1``;
  ``workers=1`` runs in this process (which then must hold no other merge env).
"""
from __future__ import annotations

import contextlib
import os
import sys
from pathlib import Path
from typing import Any, Sequence

import pandas as pd

from darom.artifacts import has_keys, read_csv, read_json
from darom.experiments.episodes import (DeterministicActor, check_run, episode_seed, load_policy,  # noqa: F401
                                        model_file, play_episode, run_episodes)  # also reachable from here
from darom.experiments.metrics import (EXTRA_METRICS, INTERVALS, METRICS, OUTCOMES, half_width,  # noqa: F401
                                       per_seed_metrics, summarize)
from darom.locks import writer
from darom.agents.methods import check_difficulty, get_method
from darom.scenario.config import heldout_config
from darom.utils import atomic_write, atomic_write_json, config_hash
from darom.validation import check_choice

# part of every evaluation key: 2 = held-out warm-state buckets and the ``road`` key (older results
# were played on the steady road with the training buckets, and are not reused); 3 = complete keys
# (the whole env config, the controllers' settings, data, code and versions: darom.experiments.keys)
EVALUATION_FORMAT = 3


def controller_settings(method: str) -> dict[str, Any]:
    """The settings of the controllers a method's episodes run: the safety controller's (``safety``,
    :class:`darom.agents.safety.SafetyConfig`) and the MPC's (``mpc``, :class:`darom.agents.mpc_config.MPCConfig`),
    as JSON holds them (tuples as lists), so that a stored key compares equal to today's."""
    import json
    from dataclasses import asdict

    m = get_method(method)
    out: dict[str, Any] = {}
    if m.safety:
        from darom.agents.safety import SafetyConfig

        out["safety"] = asdict(SafetyConfig())
    if not m.learned and method == "mpc":
        from darom.agents.mpc_config import MPCConfig

        out["mpc"] = asdict(MPCConfig())
    return json.loads(json.dumps(out))


def provenance(method: str, env_config: dict[str, Any] | None = None) -> dict[str, Any]:
    """What else decides an evaluation's episodes (:func:`darom.experiments.keys.make_key` without the
    config): the data files, the code (a learned method's training code too) and the library versions."""
    from darom.experiments.keys import make_key

    key = make_key({}, "eval", get_method(method).learned, env=env_config or {})
    return {k: key[k] for k in ("data", "code", "versions")}



def evaluate(method: str, difficulty: str = "hard", delay_profile: Any = None, episodes: int = 20,
             seeds: Sequence[int] = (0, 1, 2), run: str | os.PathLike | Sequence[str | os.PathLike] | None = None,
             workers: int = 1, max_delay: int | None = None, env_config: dict[str, Any] | None = None,
             out: str | os.PathLike | None = None, interval: str = "t",
             episode_seeds: Sequence[Sequence[int]] | None = None, selection_rule: str | None = None) -> dict[str, Any]:
    """Evaluate a method and return the summary (see module docstring).

    A learned method's run supplies what is not given: its delay profile, its Ω_max
    and its env config (``env_config`` then overrides keys of the run's).

    :param method: a name of :data:`darom.agents.methods.METHODS`
    :param difficulty: ``"easy"``, ``"medium"`` or ``"hard"``
    :param delay_profile: any profile form :func:`darom.train` takes (a name, a trace, a
        ``.csv`` of latencies); ``None``: the run's training profile (``"uniform"`` for the MPC)
    :param episodes: episodes per evaluation seed
    :param seeds: evaluation seeds
    :param run: one training run directory, or one per seed (learned methods); a shipped policy folder
        (:mod:`darom.agents.policy_file`) or an archived run record with ``policy/`` plays that policy
    :param workers: worker processes
    :param max_delay: Ω_max in steps; ``None``: the run's (20 for the MPC)
    :param env_config: merge-env overrides (on top of the run's env config)
    :param interval: the ± of the summary, a key of :data:`INTERVALS` (Student-t by default)
    :param episode_seeds: the environment seeds of each evaluation seed's ``episodes`` episodes (a
        table's: :func:`darom.experiments.episodes.table_episode_seeds`); ``None``: :func:`episode_seed` ``(s, i)``
    :param selection_rule: which kept checkpoint of a training run is played (:mod:`darom.experiments.played`,
        a name of :data:`darom.experiments.selection.RULES`; ``None``: :func:`darom.experiments.played.table_rule`);
        part of the key
    :param out: folder for ``episodes.csv`` and ``summary.json``; an existing
        complete result there for the same inputs is reused, and an interrupted
        evaluation keeps its finished episodes (``episodes.partial.json``) and plays only the rest
    :raises ValueError: any bad input, before an episode is played or a file written
    """
    from darom.delay.profiles import check_max_delay
    from darom.delay.specs import profile_spec
    from darom.scenario.config import merge_config
    from darom.validation import check_number, check_output_dir

    m = get_method(method)
    check_difficulty(difficulty)
    episodes = check_number("episodes", episodes, integer=True, low=1)
    check_choice("interval", interval, tuple(INTERVALS))
    workers = check_number("workers", workers, integer=True, low=1)
    if isinstance(seeds, (str, bytes)) or not isinstance(seeds, Sequence) or not seeds:
        raise ValueError(f"seeds must be a non-empty list of evaluation seeds, got {seeds!r}")
    seeds = [check_number("evaluation seed", s, integer=True, low=0) for s in seeds]
    if out is not None:
        check_output_dir(out, "out (the evaluation folder)")
    runs = list(run) if isinstance(run, (list, tuple)) else [run] * len(seeds)
    if len(runs) != len(seeds):
        raise ValueError(f"got {len(runs)} runs for {len(seeds)} seeds: pass one run, or one per seed")
    trained, plays = None, list(runs)
    if m.learned:
        from darom.experiments.played import played, table_rule

        selection_rule = table_rule(selection_rule)
        for r in runs:
            if r is None:
                raise ValueError(f"method {method!r} is learned: pass a training run directory (--run DIR)")
            check_run(method, r)
        from darom.experiments.episodes import run_config

        picks = {str(r): played(r, selection_rule) for r in runs}  # MissingCheckpoint: one line, nothing played
        for note in {p.note for p in picks.values() if p.note}:
            print(note, file=sys.stderr, flush=True)
        plays = [str(picks[str(r)].path) for r in runs]
        configs = [run_config(r) for r in runs]  # a run folder's config.json, or a shipped policy's
        trained = configs[0]
        if len({c["max_delay"] for c in configs}) > 1:
            raise ValueError(f"the runs were trained with different Ω_max: {[c['max_delay'] for c in configs]}")
    if max_delay is None:
        max_delay = trained["max_delay"] if trained else 20
    max_delay = check_max_delay(max_delay)
    if trained and max_delay != trained["max_delay"]:
        raise ValueError(f"run {runs[0]} was trained with Ω_max = {trained['max_delay']} steps; its policy "
                         f"cannot take Ω_max = {max_delay} (omit --max-delay to use the run's)")
    if delay_profile is None:
        delay_profile = trained["delay_profile"] if trained else "uniform"
    delay_profile = profile_spec(delay_profile, max_delay, saved=out is not None)
    env_config = _overlay(trained["env"] if trained else {}, env_config or {})
    merge_config(env_config)  # checks every key and value
    from darom.experiments.runs import resolved_env

    env_config = resolved_env(env_config)[0]  # every default, as the grid's chunks key it
    key = evaluation_key(method, difficulty, delay_profile, episodes, seeds, runs, max_delay, env_config, interval,
                         episode_seeds, selection_rule)
    with writer(out) if out is not None else contextlib.nullcontext():  # one writer per evaluation folder
        cached = cached_summary(out, key)
        if cached is not None:
            return cached
        partial_file = Path(out) / "episodes.partial.json" if out is not None else None
        done: dict[tuple[int, int], dict[str, Any]] = {}
        saved = read_json(partial_file, fix=None, check=has_keys("key", "rows")) if partial_file else None
        if saved is not None and _same_key(saved["key"], key):  # a damaged one is moved aside: its episodes play again
            done = {(row["eval_seed"], row["seed"]): row for row in saved["rows"]}
        resumed = len(done)

        def keep(rows: list[dict[str, Any]], eval_seed: int, r: Any) -> None:
            for row in rows:
                done[(eval_seed, row["seed"])] = {**row, "eval_seed": eval_seed, "run": str(r) if r else ""}
            if partial_file is not None:
                atomic_write_json(partial_file, {"key": key, "rows": list(done.values())})

        order = []
        for s, r, play, ep_seeds in zip(seeds, runs, plays, key["episode_seeds"]):
            order += [(s, e) for e in ep_seeds]
            todo = [e for e in ep_seeds if (s, e) not in done]
            if todo:
                run_episodes(None, method, difficulty, delay_profile, todo, max_delay, env_config, run=play,
                             workers=workers, on_rows=lambda rows, s=s, r=r: keep(rows, s, r))
        summary = write_summary(key, pd.DataFrame([done[k] for k in order]), out, resumed=resumed)
        if partial_file is not None:
            partial_file.unlink(missing_ok=True)
        return summary


def evaluation_key(method: str, difficulty: str, delay_profile: Any, episodes: int, seeds: Sequence[int],
                   runs: Sequence[Any], max_delay: int = 20, env_config: dict[str, Any] | None = None,
                   interval: str = "t", episode_seeds: Sequence[Sequence[int]] | None = None,
                   selection_rule: str | None = None) -> dict[str, Any]:
    """What names an evaluation's result (an ``out`` folder holding it is reused). Its runs are absolute
    paths (:func:`_run_name`), so ``--out runs`` and ``--out /abs/path/runs`` name the same evaluation;
    ``episode_seeds`` (default :func:`episode_seed` ``(s, i)``) are the environment seeds each seed plays.
    It holds the whole key: the env config (pass the resolved one, :func:`darom.experiments.runs.resolved_env`),
    the controllers' settings (:func:`controller_settings`) and data, code and versions (:func:`provenance`);
    a learned method's ``selection_rule`` (default :func:`darom.experiments.played.table_rule`), the rule that
    picks which kept checkpoint of each run is played."""
    if episode_seeds is None:
        episode_seeds = [[episode_seed(s, i) for i in range(int(episodes))] for s in seeds]
    episode_seeds = [[int(e) for e in row] for row in episode_seeds]
    if len(episode_seeds) != len(seeds) or any(len(row) != int(episodes) for row in episode_seeds):
        raise ValueError(f"episode_seeds must hold {int(episodes)} seeds for each of the {len(seeds)} evaluation "
                         f"seeds, got {[len(row) for row in episode_seeds]}")
    key = {"method": method, "difficulty": difficulty, "delay_profile": delay_profile, "episodes": int(episodes),
           "seeds": [int(s) for s in seeds], "runs": [_run_name(r) for r in runs],
           "episode_seeds": episode_seeds, "max_delay": max_delay, "env_config": heldout_config(env_config),
           "interval": interval, "settings": controller_settings(method), "provenance": provenance(method, env_config),
           "format": EVALUATION_FORMAT}
    if get_method(method).learned:
        from darom.experiments.played import table_rule

        key["selection_rule"] = table_rule(selection_rule)
    return key


def _run_name(run: Any) -> str | None:
    """A training run as an evaluation key names it: its absolute path (None for a method without one)."""
    return str(Path(run).absolute()) if run else None


def _same_key(stored: dict[str, Any], key: dict[str, Any]) -> bool:
    """Whether a stored key is ``key``, its runs compared as absolute paths (a key written before they
    were, under a relative ``--out``, still matches from the same folder)."""
    runs = stored.get("runs")
    if isinstance(runs, list):
        stored = {**stored, "runs": [_run_name(r) for r in runs]}
    return stored == key


def cached_summary(out: str | os.PathLike | None, key: dict[str, Any]) -> dict[str, Any] | None:
    """The ``summary.json`` in ``out`` when it is the result of ``key``, else ``None``.

    A damaged ``summary.json`` is moved aside with a warning (:mod:`darom.artifacts`) and rebuilt from
    ``episodes.csv`` when that holds exactly ``key``'s episodes (else ``None``: the evaluation plays again).
    """
    if out is None:
        return None
    path = Path(out) / "summary.json"
    had = path.exists()
    cached = read_json(path, fix=None, check=has_keys("key"))
    if cached is not None:
        return cached if _same_key(cached["key"], key) else None
    if not had:
        return None
    episodes = read_csv(Path(out) / "episodes.csv", fix=None, columns=("eval_seed", "seed", "run", "outcome"))
    if episodes is None or not _holds_episodes(episodes, key):
        return None
    return write_summary(key, episodes, out)


def _holds_episodes(episodes: pd.DataFrame, key: dict[str, Any]) -> bool:
    """Whether an ``episodes.csv`` holds exactly the episodes of ``key``, in its order."""
    want = [(int(s), int(e), _run_name(r) or "") for s, r, row in zip(key["seeds"], key["runs"], key["episode_seeds"])
            for e in row]
    have = list(zip(episodes["eval_seed"], episodes["seed"],
                    [_run_name(r) or "" for r in episodes["run"].fillna("").astype(str)]))
    return have == want


def episode_frame(rows: Sequence[dict[str, Any]], eval_seed: int, run: Any) -> pd.DataFrame:
    """Episode rows of one evaluation seed (:func:`play_episode`) as :func:`write_summary` reads them."""
    return pd.DataFrame(list(rows)).assign(eval_seed=int(eval_seed), run=str(run) if run else "")


def write_summary(key: dict[str, Any], table: pd.DataFrame, out: str | os.PathLike | None = None,
                  resumed: int = 0, note: str | None = None) -> dict[str, Any]:
    """The summary of an evaluation from its episodes (one place: :func:`evaluate`
    and the grid's merge of episode chunks both end here); writes ``episodes.csv``
    and ``summary.json`` to ``out`` when given.

    :param key: :func:`evaluation_key`
    :param table: all episodes, in seed then episode order (:func:`episode_frame`)
    :param resumed: episodes taken over from an interrupted run of the same evaluation
    :param note: how archived episodes of another key stand in (``--accept-archived``): the summary's
        ``archived_note``, which every table made from it prints
    """
    m = get_method(key["method"])
    independent = m.learned and len(set(map(str, key["runs"]))) > 1
    summary = {"method": key["method"], "label": m.label, "difficulty": key["difficulty"],
               "delay_profile": key["delay_profile"], "n_episodes": int(key["episodes"]),
               "n_seeds": len(key["seeds"]), "key": key, "key_hash": config_hash(key),
               "max_delay": key["max_delay"], "resumed_episodes": int(resumed),
               "sim_errors": int((table["outcome"] == "sim_error").sum()),
               "protocol": "independent training seeds" if independent else
               ("re-runs of one model" if m.learned else "deterministic controller, different episodes"),
               "interval": INTERVALS[key.get("interval", "t")], **summarize(table, key.get("interval", "t"))}
    if note:
        summary["archived_note"] = note
    if "model_env_steps" in table:  # the env step of the model each seed played, in seed order
        steps = per_seed_metrics(table)["model_env_steps"]
        summary["model_env_steps"] = "/".join(str(int(v)) if pd.notna(v) else "?" for v in steps)
    if out is not None:
        atomic_write(Path(out) / "episodes.csv", lambda tmp: table.to_csv(tmp, index=False))
        atomic_write_json(Path(out) / "summary.json", summary)
    return summary


def _overlay(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``override`` merged in, nested dicts key by key (the run's env config + overrides)."""
    from darom.utils import overlay

    if not isinstance(override, dict):
        raise ValueError(f"env_config must be a dict of env config keys, got {override!r}")
    return overlay(base, override)
