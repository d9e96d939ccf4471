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
  means; across seeds: mean and 95% interval half-width 1.96·sd/√n.
- Episodes run in worker processes (one libsumo each) with ``workers > 1``;
  ``workers=1`` runs in this process (which then must hold no other merge env).
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pandas as pd

from darom.methods import check_difficulty, get_method
from darom.scoring import darom_reward, jerk_stats
from darom.utils import atomic_write, atomic_write_json, config_hash

METRICS = ("success_rate", "collision_rate", "no_merge_rate", "avg_return", "avg_velocity", "avg_jerk")
EXTRA_METRICS = ("avg_abs_jerk", "merge_time", "safety_overrides")
OUTCOMES = ("success", "collision", "no_merge")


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
        from darom.mpc import MPCController

        return MPCController(max_delay=max_delay)
    if run is None:
        raise ValueError(f"method {method!r} is learned: pass a training run directory (--run DIR)")
    run = Path(run)
    _check_run(method, run)
    path = run / "best_model.zip" if best and (run / "best_model.zip").exists() else run / "model.zip"
    from stable_baselines3 import SAC

    return DeterministicActor(SAC.load(path, device="cpu"))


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
    return {"seed": int(seed), "outcome": info.get("outcome", "no_merge"), "return": ret,
            "velocity": float(np.mean(speeds)), "jerk": jerk, "abs_jerk": abs_jerk,
            "merge_time": merge_time, "safety_overrides": overrides, "steps": steps}


def _worker(job: dict[str, Any]) -> list[dict[str, Any]]:
    from darom.agents import make_env

    policy = job["policy"]
    if policy is None and str(job["run"]).endswith(".zip"):  # a bare model file (in-training evaluation)
        from stable_baselines3 import SAC

        policy = DeterministicActor(SAC.load(job["run"], device="cpu"))
    elif policy is None:
        policy = load_policy(job["method"], job["run"], job["max_delay"])
    env = make_env(job["method"], job["difficulty"], job["delay_profile"], job["max_delay"],
                   job["env_config"], train_reward=False)
    try:
        return [play_episode(env, policy, s) for s in job["seeds"]]
    finally:
        env.close()


def run_episodes(policy: Any, method: str, difficulty: str, delay_profile: Any, seeds: Sequence[int],
                 max_delay: int = 20, env_config: dict[str, Any] | None = None, run: Any = None,
                 workers: int = 1, in_subprocess: bool = False) -> list[dict[str, Any]]:
    """Play the episodes with the given environment seeds; one row each.

    :param policy: an object with SB3's ``predict``, or ``None`` to load it from ``run``
        (a training run directory, or a bare SB3 ``.zip`` model file)
    :param workers: worker processes (each builds its own env and sizes its thread
        pools to its share of the cores, :mod:`darom.workers`); 1 runs in this process
        unless ``in_subprocess``
    """
    base = {"method": method, "difficulty": difficulty, "delay_profile": delay_profile,
            "max_delay": max_delay, "env_config": env_config or {}, "run": run}
    seeds = [int(s) for s in seeds]
    if workers <= 1 and not in_subprocess:
        import torch

        torch.set_num_threads(1)
        return _worker({**base, "policy": policy, "seeds": seeds})
    n = max(1, min(int(workers), len(seeds)))
    if policy is not None and run is None and get_method(method).learned:
        raise ValueError("worker processes load the model themselves: pass run= instead of a policy")
    chunks = [seeds[i::n] for i in range(n)]
    jobs = [{**base, "policy": policy if not get_method(method).learned else None, "seeds": c} for c in chunks]
    from darom.workers import worker_pool

    with worker_pool(n) as pool:
        results = list(pool.map(_worker, jobs))
    by_seed = {r["seed"]: r for rows in results for r in rows}
    return [by_seed[s] for s in seeds]


def summarize(episodes: pd.DataFrame) -> dict[str, dict[str, float]]:
    """Paper metrics per evaluation seed, then mean and 95% half-width across seeds."""
    per_seed = []
    for _, g in episodes.groupby("eval_seed"):
        row = {f"{o}_rate" if o != "no_merge" else "no_merge_rate": 100.0 * float((g["outcome"] == o).mean())
               for o in OUTCOMES}
        row.update(avg_return=g["return"].mean(), avg_velocity=g["velocity"].mean(), avg_jerk=g["jerk"].mean(),
                   avg_abs_jerk=g["abs_jerk"].mean(), merge_time=g["merge_time"].mean(),
                   safety_overrides=g["safety_overrides"].mean())
        per_seed.append(row)
    df = pd.DataFrame(per_seed)
    n = len(df)
    out = {}
    for key in METRICS + EXTRA_METRICS:
        values = df[key].astype(float)
        sd = float(values.std(ddof=1)) if n > 1 else float("nan")
        out[key] = {"mean": float(values.mean()), "ci95": 1.96 * sd / np.sqrt(n) if n > 1 else float("nan")}
    return out


def evaluate(method: str, difficulty: str = "hard", delay_profile: str = "uniform", episodes: int = 20,
             seeds: Sequence[int] = (0, 1, 2), run: str | os.PathLike | Sequence[str | os.PathLike] | None = None,
             workers: int = 1, max_delay: int = 20, env_config: dict[str, Any] | None = None,
             out: str | os.PathLike | None = None) -> dict[str, Any]:
    """Evaluate a method and return the summary (see module docstring).

    :param method: a name of :data:`darom.methods.METHODS`
    :param difficulty: ``"easy"``, ``"medium"`` or ``"hard"``
    :param delay_profile: a delay-profile name (evaluation may differ from training)
    :param episodes: episodes per evaluation seed
    :param seeds: evaluation seeds
    :param run: one training run directory, or one per seed (learned methods)
    :param workers: worker processes
    :param max_delay: Ω_max in steps
    :param env_config: merge-env overrides (e.g. a preset's shorter episodes)
    :param out: folder for ``episodes.csv`` and ``summary.json``; an existing
        complete result there for the same inputs is reused
    """
    from darom.delay import PROFILES

    m = get_method(method)
    check_difficulty(difficulty)
    if isinstance(delay_profile, str) and delay_profile not in PROFILES:
        raise ValueError(f"unknown delay profile {delay_profile!r}; allowed: {', '.join(PROFILES)}")
    if int(episodes) <= 0 or not seeds:
        raise ValueError(f"need episodes > 0 and at least one seed, got episodes={episodes!r} seeds={seeds!r}")
    runs = list(run) if isinstance(run, (list, tuple)) else [run] * len(seeds)
    if len(runs) != len(seeds):
        raise ValueError(f"got {len(runs)} runs for {len(seeds)} seeds: pass one run, or one per seed")
    if m.learned:
        for r in runs:
            if r is None:
                raise ValueError(f"method {method!r} is learned: pass a training run directory (--run DIR)")
            _check_run(method, r)
    key = evaluation_key(method, difficulty, delay_profile, episodes, seeds, runs, max_delay, env_config)
    cached = cached_summary(out, key)
    if cached is not None:
        return cached
    frames = []
    for s, r in zip(seeds, runs):
        ep_seeds = [episode_seed(s, i) for i in range(int(episodes))]
        rows = run_episodes(None, method, difficulty, delay_profile, ep_seeds, max_delay, env_config, run=r,
                            workers=workers)
        frames.append(episode_frame(rows, s, r))
    return write_summary(key, pd.concat(frames, ignore_index=True), out)


def evaluation_key(method: str, difficulty: str, delay_profile: Any, episodes: int, seeds: Sequence[int],
                   runs: Sequence[Any], max_delay: int = 20, env_config: dict[str, Any] | None = None
                   ) -> dict[str, Any]:
    """What names an evaluation's result (an ``out`` folder holding it is reused)."""
    return {"method": method, "difficulty": difficulty, "delay_profile": delay_profile, "episodes": int(episodes),
            "seeds": [int(s) for s in seeds], "runs": [str(r) if r else None for r in runs],
            "max_delay": max_delay, "env_config": env_config or {}}


def cached_summary(out: str | os.PathLike | None, key: dict[str, Any]) -> dict[str, Any] | None:
    """The ``summary.json`` in ``out`` when it is the result of ``key``, else ``None``."""
    if out is None or not (Path(out) / "summary.json").exists():
        return None
    import json

    cached = json.loads((Path(out) / "summary.json").read_text())
    return cached if cached.get("key") == key else None


def episode_frame(rows: Sequence[dict[str, Any]], eval_seed: int, run: Any) -> pd.DataFrame:
    """Episode rows of one evaluation seed (:func:`play_episode`) as :func:`write_summary` reads them."""
    return pd.DataFrame(list(rows)).assign(eval_seed=int(eval_seed), run=str(run) if run else "")


def write_summary(key: dict[str, Any], table: pd.DataFrame, out: str | os.PathLike | None = None) -> dict[str, Any]:
    """The summary of an evaluation from its episodes (one place: :func:`evaluate`
    and the grid's merge of episode chunks both end here); writes ``episodes.csv``
    and ``summary.json`` to ``out`` when given.

    :param key: :func:`evaluation_key`
    :param table: all episodes, in seed then episode order (:func:`episode_frame`)
    """
    m = get_method(key["method"])
    independent = m.learned and len(set(map(str, key["runs"]))) > 1
    summary = {"method": key["method"], "label": m.label, "difficulty": key["difficulty"],
               "delay_profile": key["delay_profile"], "n_episodes": int(key["episodes"]),
               "n_seeds": len(key["seeds"]), "key": key, "key_hash": config_hash(key),
               "protocol": "independent training seeds" if independent else
               ("re-runs of one model" if m.learned else "deterministic controller, different episodes"),
               **summarize(table)}
    if out is not None:
        atomic_write(Path(out) / "episodes.csv", lambda tmp: table.to_csv(tmp, index=False))
        atomic_write_json(Path(out) / "summary.json", summary)
    return summary


def _check_run(method: str, run: str | os.PathLike) -> None:
    run = Path(run)
    if not (run / "config.json").exists():
        raise FileNotFoundError(f"{run} is not a training run (no config.json)")
    import json

    trained = json.loads((run / "config.json").read_text())["method"]["name"]
    if trained != method:
        raise ValueError(f"run {run} trained method {trained!r}, not {method!r}")
    if not (run / "model.zip").exists() and not (run / "best_model.zip").exists():
        raise FileNotFoundError(f"no model in {run}: train it first")


def add_evaluate_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``python -m darom evaluate``."""
    p.add_argument("--method", required=True)
    p.add_argument("--difficulty", default="hard")
    p.add_argument("--delay-profile", default="uniform")
    p.add_argument("--episodes", type=int, default=20, help="episodes per evaluation seed")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--run", nargs="*", default=None, help="training run directory (one, or one per seed)")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--max-delay", type=int, default=20, help="Ω_max in steps")
    p.add_argument("--out", default=None, help="folder for episodes.csv and summary.json")
    p.add_argument("--env", action="append", metavar="KEY=VALUE",
                   help="merge-env config override, e.g. episode_limit_s=60 (repeatable)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON line (last line)")


def evaluate_from_cli(args: argparse.Namespace) -> dict[str, Any]:
    """``python -m darom evaluate``."""
    from darom.presets import parse_set

    run = args.run[0] if args.run and len(args.run) == 1 else (args.run or None)
    summary = evaluate(args.method, args.difficulty, args.delay_profile, args.episodes, args.seeds, run,
                       args.workers, args.max_delay, env_config=parse_set(args.env), out=args.out)
    summary.pop("key", None)
    return summary
