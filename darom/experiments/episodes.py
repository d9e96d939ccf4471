"""Playing evaluation episodes: the deterministic policy of a method (:func:`load_policy`), one
episode and its per-episode metrics (:func:`play_episode`), and many of them, in this process or in
worker processes (one libsumo each, :func:`run_episodes`).

Which episodes are played is decided here, in one place (an episode is its environment seed: the
traffic, the driver profiles, the delays ω_t and, on the steady road, the warm state):

- **the tables** (:func:`table_episode_seeds`), by common random numbers: *every training seed and
  every method* meets the same table episodes E_0..E_{n-1}, so comparisons pair on episodes as
  well as on seeds. The paper says only that each result is "repeated 3 times" (one model, three
  runs on different episodes), so under its protocol (and for a deterministic controller, whose
  re-runs on the same episodes would repeat themselves) re-run g plays E_{g·n}..E_{g·n+n-1}: the
  first of them is every other row's E_0..E_{n-1}. Until this rule (docs/decisions.md, "Common
  random numbers"), training seed s played its own episodes ``episode_seed(s, i)``;
- **the in-training model selection** (:func:`selection_episode_seeds`): training seed s picks its
  model on ``10_000_000 + 1000·s + j``, and on a ``"restore"`` road from its own warm states
  (:func:`selection_config`: buckets 2B..3B-1), disjoint from the tables' by construction: table
  seeds lie in [:data:`TABLE_SEED_BASE`, :data:`SELECTION_SEED_BASE`), their warm states in B..2B-1;
- **a direct** ``evaluate`` **call** (``python -m darom evaluate --seeds ...``, no ``episode_seeds``):
  episode i of evaluation seed s is :func:`episode_seed` ``(s, i)``, as before.
"""
from __future__ import annotations

import json
import os
from concurrent.futures import as_completed
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from darom.agents.methods import get_method
from darom.agents.policy_file import ActorPolicy, find_policy, read_spec
from darom.artifacts import has_keys, load_checked, read_json, rerun_fix, zip_problem
from darom.scenario.config import heldout_config
from darom.scenario.scoring import darom_reward, jerk_stats

TABLE_SEED_BASE = 1_000_003  # E_j = TABLE_SEED_BASE + j: the tables' episode j (= episode_seed(0, j))
SELECTION_SEED_BASE = 10_000_000  # the in-training selection's first seed: every table seed lies below
SELECTION_EPISODES_MAX = 1000  # selection episodes per training seed (seed s: base + 1000·s + j)


def episode_seed(seed: int, index: int) -> int:
    """Environment seed of episode ``index`` of evaluation seed ``seed`` in a direct ``evaluate`` call."""
    return 1_000_003 * (int(seed) + 1) + int(index)


def table_episode_seeds(n_seeds: int, episodes: int, independent: bool) -> list[list[int]]:
    """The environment seeds of a table row's episodes, per evaluation seed (see the module docstring).

    :param n_seeds: evaluation seeds of the row (training seeds, or re-runs)
    :param episodes: n, episodes per evaluation seed (the preset's ``table_episodes``)
    :param independent: one training run per seed (a learned row under the training-seeds protocol):
        every seed plays E_0..E_{n-1}; else (re-runs of one model, a deterministic controller) re-run
        g plays E_{g·n}..E_{g·n+n-1}
    :raises ValueError: a row so large that its seeds would reach the selection's (9M episodes)
    """
    n_seeds, episodes = int(n_seeds), int(episodes)
    groups = 1 if independent else n_seeds
    if TABLE_SEED_BASE + groups * episodes > SELECTION_SEED_BASE:
        raise ValueError(f"{groups} x {episodes} table episodes would reach the selection episodes' seeds "
                         f"(at most {SELECTION_SEED_BASE - TABLE_SEED_BASE:,} table episodes per row)")
    return [[TABLE_SEED_BASE + (0 if independent else g) * episodes + i for i in range(episodes)]
            for g in range(n_seeds)]


def selection_episode_seeds(train_seed: int, episodes: int) -> list[int]:
    """The environment seeds of the in-training model selection of training seed ``train_seed``
    (:class:`darom.experiments.sac_run.CheckpointAndEval`): ``10_000_000 + 1000·s + j``, never a table's.

    :raises ValueError: more than :data:`SELECTION_EPISODES_MAX` episodes (they would reach seed s + 1's)
    """
    if not 0 <= int(episodes) <= SELECTION_EPISODES_MAX:
        raise ValueError(f"eval_episodes must be 0..{SELECTION_EPISODES_MAX} (selection episodes per training "
                         f"seed), got {episodes!r}")
    return [SELECTION_SEED_BASE + SELECTION_EPISODES_MAX * int(train_seed) + j for j in range(int(episodes))]


def selection_config(env_config: dict[str, Any] | None) -> dict[str, Any]:
    """The env config of the selection episodes: on a ``"restore"`` road their warm states are the
    ``"selection"`` split's (buckets 2B..3B-1, :func:`darom.scenario.config.split_buckets`), never
    training's (0..B-1) nor the tables' (B..2B-1)."""
    return {**(env_config or {}), "warm_state_split": "selection"}


class DeterministicActor(ActorPolicy):
    """SB3 SAC's deterministic ``predict`` without its per-call overhead (mode
    switch, checks): the actor's mean action, squashed and rescaled to the
    action space exactly as ``SAC.predict(obs, deterministic=True)``
    (:func:`darom.agents.policy_file.deterministic_action`, the rule a shipped policy plays too).

    :param model: a loaded SB3 ``SAC`` model
    """

    def __init__(self, model: Any) -> None:
        self.model = model
        super().__init__(model.policy.actor, model.observation_space, model.action_space)


def load_policy(method: str, run: str | os.PathLike | None, max_delay: int = 20, best: bool = True) -> Any:
    """The policy of a method: the MPC controller, or the SAC actor of a run (:func:`model_file`:
    ``best_model.zip`` when there is one and ``best``, else ``model.zip``, else the run's shipped
    policy folder, :mod:`darom.agents.policy_file`; ``run`` may also be a policy folder itself)."""
    m = get_method(method)
    if not m.learned:
        from darom.agents.mpc import MPCController

        return MPCController(max_delay=max_delay)
    if run is None:
        raise ValueError(f"method {method!r} is learned: pass a training run directory (--run DIR)")
    run = Path(run)
    check_run(method, run)
    path = model_file(run, best)[0]
    if path.suffix != ".zip":  # a shipped policy: the same actions as the model it was exported from
        from darom.agents.policy_file import load_policy as load_policy_file

        return load_policy_file(path)
    from stable_baselines3 import SAC

    return DeterministicActor(load_checked(path, lambda p: SAC.load(p, device="cpu"), fix=rerun_fix(run)))


def model_file(run: str | os.PathLike, best: bool = True) -> tuple[Path, int | None]:
    """(the model a run's evaluation plays, the env step it was saved at: ``model_env_steps``).

    :param run: a training run directory, an archived run record or a policy folder
    :param best: ``best_model.zip`` when there is one (its step from ``best_model.json``), else
        ``model.zip`` (the run's final step, from ``done.json``); a run with neither plays its
        shipped policy folder (``policy/``; its step from its ``policy.json``)
    """
    run = Path(run)
    if best and (run / "best_model.zip").exists():
        info = run / "best_model.json"
        return run / "best_model.zip", int(json.loads(info.read_text())["env_steps"]) if info.exists() else None
    policy = find_policy(run)
    if policy is not None and not (run / "model.zip").exists():
        steps = read_spec(policy).get("env_steps")
        return policy, int(steps) if steps is not None else None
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


def check_run(method: str, run: str | os.PathLike) -> None:
    """Check that ``run`` holds a policy of ``method`` that can be played (before an episode is):
    a training run with an SB3 model or a shipped ``policy/``, an archived run record with
    ``policy/``, or a policy folder.

    :raises FileNotFoundError: neither a run nor a policy, or a run without a model
    :raises ValueError: a run or policy of another method
    :raises DamagedArtifact: a damaged file of it
    """
    from darom.artifacts import DamagedArtifact
    from darom.experiments.runs import read_done, read_run_config

    run = Path(run)
    policy = find_policy(run)
    if not (run / "config.json").exists():
        if policy is None:
            raise FileNotFoundError(f"{run} is not a training run (no config.json) nor a policy folder "
                                    f"(no policy.json)")
        trained = read_spec(policy)["method"]
        if trained != method:
            raise ValueError(f"policy {policy} was trained by method {trained!r}, not {method!r}")
        return
    trained = read_run_config(run)["method"]["name"]
    if trained != method:
        raise ValueError(f"run {run} trained method {trained!r}, not {method!r}")
    if not (run / "model.zip").exists() and not (run / "best_model.zip").exists() and policy is None:
        raise FileNotFoundError(f"no model in {run}: train it first")
    read_done(run)  # what names the models' steps (model_file), checked
    read_json(run / "best_model.json", fix=rerun_fix(run), check=has_keys("env_steps"))
    for name in ("best_model.zip", "model.zip"):  # checked before an episode is played
        problem = zip_problem(run / name) if (run / name).exists() else None
        if problem is not None:
            raise DamagedArtifact(run / name, problem, rerun_fix(run))
    if policy is not None:
        read_spec(policy)


def run_config(run: str | os.PathLike) -> dict[str, Any]:
    """The training config of a run (its ``config.json``) or of a policy folder (its ``policy.json``'s
    ``run.config``): what an evaluation takes from it (Ω_max, delay profile, env config).

    :raises ValueError: a policy folder that does not say its run's config
    """
    from darom.experiments.runs import read_run_config

    run = Path(run)
    if (run / "config.json").exists() or find_policy(run) is None:
        return read_run_config(run)
    config = (read_spec(run).get("run") or {}).get("config")
    if not isinstance(config, dict):
        raise ValueError(f"policy {find_policy(run)} does not say the config of the run it comes from "
                         f"(policy.json run.config): evaluate its run folder instead")
    return config


def chunk_seeds(job: dict[str, Any]) -> list[int]:
    """The environment seeds of an evaluation chunk: its ``episode_seeds`` (the tables' common random numbers,
    :func:`table_episode_seeds`), or for a chunk of the older protocol episodes ``[a, b)`` of evaluation seed
    ``eval_seed``."""
    if job.get("episode_seeds") is not None:
        return [int(e) for e in job["episode_seeds"]]
    return [episode_seed(job["eval_seed"], i) for i in range(int(job["a"]), int(job["b"]))]


def play_chunk(job: dict[str, Any]) -> list[dict[str, Any]]:
    """Play an evaluation chunk in this process (a grid's chunk task, and ``archive verify``'s replay).

    :param job: ``method``, ``difficulty``, ``profile``, ``env_config``, ``run`` (a run folder, an archived
        run record with ``policy/``, or ``None``), ``eval_seed``, ``a``, ``b``, ``episode_seeds``
    """
    return run_episodes(None, job["method"], job["difficulty"], job["profile"], chunk_seeds(job),
                        env_config=job["env_config"], run=job["run"], workers=1)
