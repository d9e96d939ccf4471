"""The paper's evaluation protocol: ``darom.evaluate(...)`` or
``python -m darom evaluate --method M --difficulty D --delay-profile P --episodes N --seeds 0 1 2``.

- Deterministic policy; episode ``i`` of evaluation seed ``s`` always uses the
  environment seed :func:`episode_seed` ``(s, i)``, so every method meets the
  same traffic and the same delays.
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
import json
import os
from concurrent.futures import as_completed
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import pandas as pd

from darom.artifacts import has_keys, load_checked, read_csv, read_json, rerun_fix, zip_problem
from darom.locks import writer
from darom.agents.methods import check_difficulty, get_method
from darom.scenario.config import heldout_config
from darom.scenario.scoring import darom_reward, jerk_stats
from darom.utils import atomic_write, atomic_write_json, config_hash
from darom.validation import check_choice

METRICS = ("success_rate", "collision_rate", "no_merge_rate", "avg_return", "avg_velocity", "avg_jerk")
EXTRA_METRICS = ("avg_abs_jerk", "merge_time", "safety_overrides", "sim_error_rate")
# "sim_error": SUMO failed mid-episode (info["outcome"], see darom.scenario.env); counted, never dropped
OUTCOMES = ("success", "collision", "no_merge", "sim_error")
# part of every evaluation key: 2 = held-out warm-state buckets and the ``road`` key (older results
# were played on the steady road with the training buckets, and are not reused)
EVALUATION_FORMAT = 2
# the 95 % interval of a mean over n seeds: "t" (Student-t, t_{0.975, n-1}·sd/√n: n = 3 training
# seeds give t = 4.30) or "normal" (1.96·sd/√n, the paper's, kept where a table follows its protocol)
INTERVALS: dict[str, str] = {"t": "t(0.975, n−1)·sd/√n", "normal": "1.96·sd/√n (the paper's)"}


def episode_seed(seed: int, index: int) -> int:
    """Environment seed of evaluation episode ``index`` under evaluation seed ``seed``."""
    return 1_000_003 * (int(seed) + 1) + int(index)


class DeterministicActor:
    """SB3 SAC's deterministic ``predict`` without its per-call overhead (mode
    switch, checks): the actor's mean action, squashed and rescaled to the
    action space exactly as ``SAC.predict(obs, deterministic=True)``.

    :param model: a loaded SB3 ``SAC`` model
    """

    def __init__(self, model: Any) -> None:
        import torch

        self.model, self._torch = model, torch
        self.actor = model.policy.actor
        model.policy.set_training_mode(False)
        self.low = model.action_space.low.astype(np.float32)
        self.high = model.action_space.high.astype(np.float32)
        self.obs_shape = model.observation_space.shape

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        obs = np.asarray(observation, dtype=np.float32)
        single = obs.shape == self.obs_shape
        with self._torch.no_grad():
            squashed = self.actor(self._torch.as_tensor(obs.reshape(-1, *self.obs_shape)),
                                  deterministic=True).numpy()
        action = np.clip(self.low + 0.5 * (squashed + 1.0) * (self.high - self.low), self.low, self.high)
        return (action[0] if single else action), None


def load_policy(method: str, run: str | os.PathLike | None, max_delay: int = 20, best: bool = True) -> Any:
    """The policy of a method: the MPC controller, or the SAC model of a run
    (``best_model.zip`` when there is one and ``best``, else ``model.zip``)."""
    m = get_method(method)
    if not m.learned:
        from darom.agents.mpc import MPCController

        return MPCController(max_delay=max_delay)
    if run is None:
        raise ValueError(f"method {method!r} is learned: pass a training run directory (--run DIR)")
    run = Path(run)
    _check_run(method, run)
    from stable_baselines3 import SAC

    return DeterministicActor(load_checked(model_file(run, best)[0], lambda p: SAC.load(p, device="cpu"),
                                           fix=rerun_fix(run)))


def model_file(run: str | os.PathLike, best: bool = True) -> tuple[Path, int | None]:
    """(the model a run's evaluation plays, the env step it was saved at: ``model_env_steps``).

    :param run: a training run directory
    :param best: ``best_model.zip`` when there is one (its step from ``best_model.json``), else
        ``model.zip`` (the run's final step, from ``done.json``)
    """
    run = Path(run)
    if best and (run / "best_model.zip").exists():
        info = run / "best_model.json"
        return run / "best_model.zip", int(json.loads(info.read_text())["env_steps"]) if info.exists() else None
    done = run / "done.json"
    steps = json.loads(done.read_text()).get("num_timesteps") if done.exists() else None
    return run / "model.zip", int(steps) if steps is not None else None


def play_episode(env: Any, policy: Any, seed: int) -> dict[str, Any]:
    """Run one deterministic episode and return its per-episode metrics."""
    obs, info = env.reset(seed=int(seed))
    speeds, ret, overrides, merge_time, steps = [], 0.0, 0, float("nan"), 0
    start_time = info.get("time", 0.0)
    done = False
    while not done:
        action, _ = policy.predict(obs, deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
        steps += 1
        speeds.append(float(info["speed"]))
        ret += darom_reward(info["rewards"])
        overrides += int(bool(info.get("safety_override", False)))
        if info.get("merged") and np.isnan(merge_time):
            merge_time = float(info["time"]) - float(start_time)
    jerk, abs_jerk = jerk_stats(np.asarray(speeds))
    hit = info.get("collision") or {}
    return {"seed": int(seed), "outcome": info.get("outcome", "no_merge"), "sim_error": info.get("sim_error", ""),
            # a collision's "collider" / "victim" ego, and its partner's speed (m/s): a rear-end hit of a
            # slow ego by fast traffic is a collision the safety controller cannot veto
            "collision_role": hit.get("ego_role", ""), "collision_ego_speed": hit.get("ego_speed", float("nan")),
            "collision_partner_speed": hit.get("partner_speed", float("nan")),
            "return": ret,
            "velocity": float(np.mean(speeds)), "jerk": jerk, "abs_jerk": abs_jerk,
            "merge_time": merge_time, "safety_overrides": overrides, "steps": steps}


def _worker(job: dict[str, Any], on_rows: Callable[[list[dict[str, Any]]], None] | None = None
            ) -> list[dict[str, Any]]:
    from darom.agents.stack import make_env

    policy = job["policy"]
    if policy is None and str(job["run"]).endswith(".zip"):  # a bare model file (in-training evaluation)
        from stable_baselines3 import SAC

        policy = DeterministicActor(SAC.load(job["run"], device="cpu"))
    elif policy is None:
        policy = load_policy(job["method"], job["run"], job["max_delay"])
    learned_run = job["run"] is not None and get_method(job["method"]).learned and not str(job["run"]).endswith(".zip")
    steps = {"model_env_steps": model_file(job["run"])[1]} if learned_run else {}
    env = make_env(job["method"], job["difficulty"], job["delay_profile"], job["max_delay"],
                   job["env_config"], train_reward=False)
    rows = []
    try:
        for s in job["seeds"]:
            rows.append({**play_episode(env, policy, s), **steps})
            if on_rows is not None:
                on_rows(rows[-1:])
        return rows
    finally:
        env.close()


def run_episodes(policy: Any, method: str, difficulty: str, delay_profile: Any, seeds: Sequence[int],
                 max_delay: int = 20, env_config: dict[str, Any] | None = None, run: Any = None,
                 workers: int = 1, in_subprocess: bool = False,
                 on_rows: Callable[[list[dict[str, Any]]], None] | None = None) -> list[dict[str, Any]]:
    """Play the episodes with the given environment seeds; one row each. They are held out: on a
    ``"restore"`` road their warm states are never those of training (:func:`darom.scenario.config.heldout_config`).

    :param policy: an object with SB3's ``predict``, or ``None`` to load it from ``run``
        (a training run directory, or a bare SB3 ``.zip`` model file)
    :param workers: worker processes (each builds its own env and sizes its thread
        pools to its share of the cores, :mod:`darom.workers`); 1 runs in this process
        unless ``in_subprocess``
    :param on_rows: called with the rows of finished episodes as they finish (to save progress)
    """
    base = {"method": method, "difficulty": difficulty, "delay_profile": delay_profile,
            "max_delay": max_delay, "env_config": heldout_config(env_config), "run": run}
    seeds = [int(s) for s in seeds]
    if workers <= 1 and not in_subprocess:
        import torch

        torch.set_num_threads(1)
        return _worker({**base, "policy": policy, "seeds": seeds}, on_rows)
    n = max(1, min(int(workers), len(seeds)))
    if policy is not None and run is None and get_method(method).learned:
        raise ValueError("worker processes load the model themselves: pass run= instead of a policy")
    size = -(-len(seeds) // (4 * n if on_rows is not None else n))  # smaller chunks report progress sooner
    chunks = [seeds[i:i + size] for i in range(0, len(seeds), size)]
    jobs = [{**base, "policy": policy if not get_method(method).learned else None, "seeds": c} for c in chunks]
    from darom.workers import worker_pool

    by_seed = {}
    with worker_pool(n) as pool:
        for fut in as_completed([pool.submit(_worker, job) for job in jobs]):
            rows = fut.result()
            by_seed.update((r["seed"], r) for r in rows)
            if on_rows is not None:
                on_rows(rows)
    return [by_seed[s] for s in seeds]


def per_seed_metrics(episodes: pd.DataFrame) -> pd.DataFrame:
    """The paper's metrics of each evaluation seed (one row per ``eval_seed`` of ``episodes.csv``)."""
    per_seed = []
    for seed, g in episodes.groupby("eval_seed"):
        row = {"eval_seed": int(seed), **{f"{o}_rate": 100.0 * float((g["outcome"] == o).mean()) for o in OUTCOMES}}
        g = g[g["outcome"] != "sim_error"]
        row.update(avg_return=g["return"].mean(), avg_velocity=g["velocity"].mean(), avg_jerk=g["jerk"].mean(),
                   avg_abs_jerk=g["abs_jerk"].mean(), merge_time=g["merge_time"].mean(),
                   safety_overrides=g["safety_overrides"].mean())
        if "model_env_steps" in g:  # the env step of the model this seed played (learned methods)
            row["model_env_steps"] = g["model_env_steps"].max()
        per_seed.append(row)
    return pd.DataFrame(per_seed)


def half_width(values: Sequence[float], interval: str = "t") -> float:
    """The half-width of the 95 % interval of the mean of ``values`` (NaN for fewer than 2).

    :param values: one value per seed
    :param interval: a key of :data:`INTERVALS`
    """
    from scipy.stats import t

    if interval not in INTERVALS:
        raise ValueError(f"unknown interval {interval!r}; allowed: {', '.join(INTERVALS)}")
    x = np.asarray(values, dtype=float)
    n = len(x)
    if n < 2:
        return float("nan")
    q = float(t.ppf(0.975, n - 1)) if interval == "t" else 1.96
    return q * float(x.std(ddof=1)) / float(np.sqrt(n))


def summarize(episodes: pd.DataFrame, interval: str = "t") -> dict[str, dict[str, float]]:
    """Paper metrics per evaluation seed, then mean and 95 % half-width across seeds (:func:`half_width`)."""
    df = per_seed_metrics(episodes)
    return {key: {"mean": float(df[key].astype(float).mean()), "ci95": half_width(df[key], interval)}
            for key in METRICS + EXTRA_METRICS}


def evaluate(method: str, difficulty: str = "hard", delay_profile: Any = None, episodes: int = 20,
             seeds: Sequence[int] = (0, 1, 2), run: str | os.PathLike | Sequence[str | os.PathLike] | None = None,
             workers: int = 1, max_delay: int | None = None, env_config: dict[str, Any] | None = None,
             out: str | os.PathLike | None = None, interval: str = "t") -> dict[str, Any]:
    """Evaluate a method and return the summary (see module docstring).

    A learned method's run supplies what is not given: its delay profile, its Ω_max
    and its env config (``env_config`` then overrides keys of the run's).

    :param method: a name of :data:`darom.agents.methods.METHODS`
    :param difficulty: ``"easy"``, ``"medium"`` or ``"hard"``
    :param delay_profile: any profile form :func:`darom.train` takes (a name, a trace, a
        ``.csv`` of latencies); ``None``: the run's training profile (``"uniform"`` for the MPC)
    :param episodes: episodes per evaluation seed
    :param seeds: evaluation seeds
    :param run: one training run directory, or one per seed (learned methods)
    :param workers: worker processes
    :param max_delay: Ω_max in steps; ``None``: the run's (20 for the MPC)
    :param env_config: merge-env overrides (on top of the run's env config)
    :param interval: the ± of the summary, a key of :data:`INTERVALS` (Student-t by default)
    :param out: folder for ``episodes.csv`` and ``summary.json``; an existing
        complete result there for the same inputs is reused, and an interrupted
        evaluation keeps its finished episodes (``episodes.partial.json``) and plays only the rest
    :raises ValueError: any bad input, before an episode is played or a file written
    """
    from darom.delay.profiles import check_max_delay, profile_spec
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
    trained = None
    if m.learned:
        for r in runs:
            if r is None:
                raise ValueError(f"method {method!r} is learned: pass a training run directory (--run DIR)")
            _check_run(method, r)
        from darom.experiments.runs import read_run_config

        configs = [read_run_config(r) for r in runs]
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
    key = evaluation_key(method, difficulty, delay_profile, episodes, seeds, runs, max_delay, env_config, interval)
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
        for s, r in zip(seeds, runs):
            ep_seeds = [episode_seed(s, i) for i in range(int(episodes))]
            order += [(s, e) for e in ep_seeds]
            todo = [e for e in ep_seeds if (s, e) not in done]
            if todo:
                run_episodes(None, method, difficulty, delay_profile, todo, max_delay, env_config, run=r,
                             workers=workers, on_rows=lambda rows, s=s, r=r: keep(rows, s, r))
        summary = write_summary(key, pd.DataFrame([done[k] for k in order]), out, resumed=resumed)
        if partial_file is not None:
            partial_file.unlink(missing_ok=True)
        return summary


def evaluation_key(method: str, difficulty: str, delay_profile: Any, episodes: int, seeds: Sequence[int],
                   runs: Sequence[Any], max_delay: int = 20, env_config: dict[str, Any] | None = None,
                   interval: str = "t") -> dict[str, Any]:
    """What names an evaluation's result (an ``out`` folder holding it is reused). Its runs are absolute
    paths (:func:`_run_name`), so ``--out runs`` and ``--out /abs/path/runs`` name the same evaluation."""
    return {"method": method, "difficulty": difficulty, "delay_profile": delay_profile, "episodes": int(episodes),
            "seeds": [int(s) for s in seeds], "runs": [_run_name(r) for r in runs],
            "max_delay": max_delay, "env_config": heldout_config(env_config), "interval": interval,
            "format": EVALUATION_FORMAT}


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
    want = [(int(s), episode_seed(s, i), _run_name(r) or "") for s, r in zip(key["seeds"], key["runs"])
            for i in range(int(key["episodes"]))]
    have = list(zip(episodes["eval_seed"], episodes["seed"],
                    [_run_name(r) or "" for r in episodes["run"].fillna("").astype(str)]))
    return have == want


def episode_frame(rows: Sequence[dict[str, Any]], eval_seed: int, run: Any) -> pd.DataFrame:
    """Episode rows of one evaluation seed (:func:`play_episode`) as :func:`write_summary` reads them."""
    return pd.DataFrame(list(rows)).assign(eval_seed=int(eval_seed), run=str(run) if run else "")


def write_summary(key: dict[str, Any], table: pd.DataFrame, out: str | os.PathLike | None = None,
                  resumed: int = 0) -> dict[str, Any]:
    """The summary of an evaluation from its episodes (one place: :func:`evaluate`
    and the grid's merge of episode chunks both end here); writes ``episodes.csv``
    and ``summary.json`` to ``out`` when given.

    :param key: :func:`evaluation_key`
    :param table: all episodes, in seed then episode order (:func:`episode_frame`)
    :param resumed: episodes taken over from an interrupted run of the same evaluation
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
    if "model_env_steps" in table:  # the env step of the model each seed played, in seed order
        steps = per_seed_metrics(table)["model_env_steps"]
        summary["model_env_steps"] = "/".join(str(int(v)) if pd.notna(v) else "?" for v in steps)
    if out is not None:
        atomic_write(Path(out) / "episodes.csv", lambda tmp: table.to_csv(tmp, index=False))
        atomic_write_json(Path(out) / "summary.json", summary)
    return summary


def _overlay(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``override`` merged in, nested dicts key by key (the run's env config + overrides)."""
    if not isinstance(override, dict):
        raise ValueError(f"env_config must be a dict of env config keys, got {override!r}")
    out = dict(base)
    for k, v in override.items():
        out[k] = _overlay(out[k], v) if isinstance(out.get(k), dict) and isinstance(v, dict) else v
    return out


def _check_run(method: str, run: str | os.PathLike) -> None:
    from darom.artifacts import DamagedArtifact
    from darom.experiments.runs import read_done, read_run_config

    run = Path(run)
    if not (run / "config.json").exists():
        raise FileNotFoundError(f"{run} is not a training run (no config.json)")
    trained = read_run_config(run)["method"]["name"]
    if trained != method:
        raise ValueError(f"run {run} trained method {trained!r}, not {method!r}")
    if not (run / "model.zip").exists() and not (run / "best_model.zip").exists():
        raise FileNotFoundError(f"no model in {run}: train it first")
    read_done(run)  # what names the models' steps (model_file), checked
    read_json(run / "best_model.json", fix=rerun_fix(run), check=has_keys("env_steps"))
    for name in ("best_model.zip", "model.zip"):  # checked before an episode is played
        problem = zip_problem(run / name) if (run / name).exists() else None
        if problem is not None:
            raise DamagedArtifact(run / name, problem, rerun_fix(run))
