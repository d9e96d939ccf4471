"""The scenario's open choices measured on the MPC (with and without delay) and a scripted policy.

For each variant (the default scenario, the paper's road, then one choice flipped at a time) and
difficulty, plays the MPC with the uniform delay (Ω_max = 20 steps), the MPC with ``max_delay=0``,
the MPC with a reference speed of 20 m/s (near the paper's MPC's 19.2 m/s) and
:class:`darom.agents.policies.GapMergePolicy` on the undelayed env, all on the same held-out episode
seeds (evaluation seed 21). Every row is cached under ``outputs/scenario_choices/`` (a rerun
resumes); the table ``figures/scenario_choices.csv`` keeps its earlier rows that are not
measured again (with their ``road``).

    nice python scripts/scenario_choices.py --episodes 100 --workers 2 --variants default steady
    nice python scripts/scenario_choices.py --episodes 50 --workers 2 --variants release_hard_demand \
        release_lane_change_0
"""
from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import pandas as pd

from darom.experiments.evaluation import evaluate

from darom.experiments.episodes import episode_seed, play_episode
from darom.scenario.config import heldout_config, merge_config
from darom.utils import atomic_write_json, atomic_write_text

ROOT = Path(__file__).resolve().parents[1]
EVAL_SEED = 21
# variant name -> (env overrides, difficulties); rows of the table also record the road they drove
VARIANTS: dict[str, tuple[dict[str, Any], tuple[str, ...]]] = {
    "default": ({}, ("hard", "medium", "easy")),  # the paper's road (the release's), darom's defaults
    "steady": ({"road": "steady"}, ("hard", "medium", "easy")),  # the extension: ego after 120-130 s
    "release_hard_demand": ({"demand_vph": [1476.0, 1368.0, 1368.0, 1368.0, 1368.0]}, ("hard",)),
    "release_lane_change_0": ({"lane_change_duration": 0.0}, ("hard",)),
    "estop_continues": ({"road": "steady", "emergency_stop_terminates": False}, ("hard",)),
    "speed_limit_30": ({"road": "steady", "speed_limit": None}, ("hard",)),
    "aggressive_on_target_lane": ({"road": "steady", "profile_lanes": {"aggressive": [0], "cooperative": [1]}},
                                  ("hard",)),
}
POLICIES = ("mpc_delay", "mpc_no_delay", "mpc_vref20", "scripted")


def _play(job: dict[str, Any]) -> list[dict[str, Any]]:
    """Episodes of the scripted policy (undelayed env) or the MPC with v_ref = 20 m/s (delayed env)."""
    import gymnasium as gym

    import darom
    from darom.agents.stack import make_env
    from darom.agents.mpc import MPCController
    from darom.agents.policies import GapMergePolicy

    if job["policy"] == "scripted":
        env, policy = gym.make(darom.ENV_ID, difficulty=job["difficulty"], config=job["config"]), GapMergePolicy()
    else:
        env = make_env("mpc", job["difficulty"], "uniform", 20, job["config"], train_reward=False)
        policy = MPCController({"v_ref": 20.0}, max_delay=20)
    try:
        return [play_episode(env, policy, s) for s in job["seeds"]]
    finally:
        env.close()


def played_rates(policy: str, difficulty: str, config: dict[str, Any], episodes: int, workers: int
                 ) -> dict[str, float]:
    seeds = [episode_seed(EVAL_SEED, i) for i in range(episodes)]
    config = heldout_config(config)  # the same held-out episodes as evaluate()'s
    jobs = [{"policy": policy, "difficulty": difficulty, "config": config, "seeds": seeds[i::workers]}
            for i in range(workers)]
    with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
        rows = [r for chunk in pool.map(_play, jobs) for r in chunk]
    df = pd.DataFrame(rows)
    return {"success_rate": 100 * float((df.outcome == "success").mean()),
            "collision_rate": 100 * float((df.outcome == "collision").mean()),
            "no_merge_rate": 100 * float((df.outcome == "no_merge").mean()),
            "avg_velocity": float(df.velocity.mean()), "avg_return": float(df["return"].mean())}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--variants", nargs="*", default=list(VARIANTS))
    p.add_argument("--policies", nargs="*", default=list(POLICIES), choices=list(POLICIES))
    p.add_argument("--cache", default=str(ROOT / "outputs" / "scenario_choices"))
    p.add_argument("--out", default=str(ROOT / "figures" / "scenario_choices.csv"))
    args = p.parse_args()
    cache = Path(args.cache)
    rows = []
    for name in args.variants:
        config, difficulties = VARIANTS[name]
        for difficulty in difficulties:
            for policy in args.policies:
                f = cache / f"{name}-{difficulty}-{policy}-{args.episodes}.json"
                if f.exists():
                    row = json.loads(f.read_text())
                else:
                    if policy in ("scripted", "mpc_vref20"):
                        rates = played_rates(policy, difficulty, config, args.episodes, args.workers)
                    else:
                        s = evaluate("mpc", difficulty, "uniform", args.episodes, [EVAL_SEED], workers=args.workers,
                                     max_delay=20 if policy == "mpc_delay" else 0, env_config=config)
                        rates = {k: s[k]["mean"] for k in ("success_rate", "collision_rate", "no_merge_rate",
                                                           "avg_velocity", "avg_return")}
                    row = {"variant": name, "road": merge_config(config)["road"],
                           "overrides": json.dumps(config, sort_keys=True),
                           "difficulty": difficulty, "policy": policy, "episodes": args.episodes,
                           "eval_seed": EVAL_SEED, **rates}
                    atomic_write_json(f, row)
                rows.append(row)
                print(json.dumps(row), flush=True)
    # the table: every cached row (several invocations, e.g. 100 episodes for the default, fewer for
    # variants), then the earlier table's rows not measured again
    every = pd.DataFrame([json.loads(f.read_text()) for f in sorted(cache.glob("*.json"))])
    if Path(args.out).exists():
        earlier = pd.read_csv(args.out, keep_default_na=False)
        keys = ["variant", "difficulty", "policy", "episodes"]
        seen = set(map(tuple, every[keys].astype(str).values)) if len(every) else set()
        every = pd.concat([every, earlier[[tuple(r) not in seen for r in earlier[keys].astype(str).values]]])
    order = {name: i for i, name in enumerate(VARIANTS)}
    table = every.sort_values(["variant", "difficulty", "policy"], key=lambda c: c.map(lambda v: order.get(v, 99))
                              if c.name == "variant" else c)
    atomic_write_text(args.out, table.to_csv(index=False, float_format="%.2f"))


if __name__ == "__main__":
    main()
