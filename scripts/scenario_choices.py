"""The scenario's open choices measured on the MPC (with and without delay) and a scripted policy.

For each variant (the default scenario, then one choice flipped at a time) and difficulty, runs
``darom.evaluation.evaluate`` for the MPC with the uniform delay (Ω_max = 20 steps) and with
``max_delay=0``, and :class:`darom.policies.GapMergePolicy` on the undelayed env, all on the same
fresh episode seeds (evaluation seed 21). Every row is cached under ``outputs/scenario_choices/`` (a
rerun resumes) and the table is written to ``figures/scenario_choices.csv``.

    nice python scripts/scenario_choices.py --episodes 100 --workers 2 --variants default
    nice python scripts/scenario_choices.py --episodes 50 --workers 2 --variants estop_continues \
        speed_limit_30 aggressive_on_target_lane release_departure_10s
"""
from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import pandas as pd

from darom.evaluation import episode_seed, evaluate, play_episode
from darom.utils import atomic_write_json, atomic_write_text

ROOT = Path(__file__).resolve().parents[1]
EVAL_SEED = 21
# variant name -> (env overrides, difficulties)
VARIANTS: dict[str, tuple[dict[str, Any], tuple[str, ...]]] = {
    "default": ({}, ("hard", "medium", "easy")),
    "estop_continues": ({"emergency_stop_terminates": False}, ("hard",)),
    "speed_limit_30": ({"speed_limit": None}, ("hard",)),
    "aggressive_on_target_lane": ({"profile_lanes": {"aggressive": [0], "cooperative": [1]}}, ("hard",)),
    "release_departure_10s": ({"warmup_s": 10.0, "settle_max_s": 0.0}, ("hard",)),
}


def _scripted(job: dict[str, Any]) -> list[dict[str, Any]]:
    import gymnasium as gym

    import darom
    from darom.policies import GapMergePolicy

    env = gym.make(darom.ENV_ID, difficulty=job["difficulty"], config=job["config"])
    try:
        return [play_episode(env, GapMergePolicy(), s) for s in job["seeds"]]
    finally:
        env.close()


def scripted_rates(difficulty: str, config: dict[str, Any], episodes: int, workers: int) -> dict[str, float]:
    seeds = [episode_seed(EVAL_SEED, i) for i in range(episodes)]
    jobs = [{"difficulty": difficulty, "config": config, "seeds": seeds[i::workers]} for i in range(workers)]
    with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
        rows = [r for chunk in pool.map(_scripted, jobs) for r in chunk]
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
    p.add_argument("--cache", default=str(ROOT / "outputs" / "scenario_choices"))
    p.add_argument("--out", default=str(ROOT / "figures" / "scenario_choices.csv"))
    args = p.parse_args()
    cache = Path(args.cache)
    rows = []
    for name in args.variants:
        config, difficulties = VARIANTS[name]
        for difficulty in difficulties:
            for policy in ("mpc_delay", "mpc_no_delay", "scripted"):
                f = cache / f"{name}-{difficulty}-{policy}-{args.episodes}.json"
                if f.exists():
                    row = json.loads(f.read_text())
                else:
                    if policy == "scripted":
                        rates = scripted_rates(difficulty, config, args.episodes, args.workers)
                    else:
                        s = evaluate("mpc", difficulty, "uniform", args.episodes, [EVAL_SEED], workers=args.workers,
                                     max_delay=20 if policy == "mpc_delay" else 0, env_config=config)
                        rates = {k: s[k]["mean"] for k in ("success_rate", "collision_rate", "no_merge_rate",
                                                           "avg_velocity", "avg_return")}
                    row = {"variant": name, "overrides": json.dumps(config, sort_keys=True),
                           "difficulty": difficulty, "policy": policy, "episodes": args.episodes,
                           "eval_seed": EVAL_SEED, **rates}
                    atomic_write_json(f, row)
                rows.append(row)
                print(json.dumps(row), flush=True)
    # the table holds every cached row (several invocations, e.g. 100 episodes for the default, fewer for variants)
    every = [json.loads(f.read_text()) for f in sorted(cache.glob("*.json"))]
    order = {name: i for i, name in enumerate(VARIANTS)}
    table = pd.DataFrame(every).sort_values(["variant", "difficulty", "policy"], key=lambda c: c.map(order)
                                            if c.name == "variant" else c)
    atomic_write_text(args.out, table.to_csv(index=False, float_format="%.2f"))


if __name__ == "__main__":
    main()
