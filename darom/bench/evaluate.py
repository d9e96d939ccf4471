"""``python -m darom bench evaluate``: evaluation episodes/s with 1 and 2 worker processes.

Trains a smoke-preset DAROM-GRU (seconds) into a temporary folder, then plays
the same ``max(--episodes, 4)`` Hard episodes with 1 and with 2 workers and
reports episodes/s, env steps/s and the 2-worker speed-up. ``--steps`` caps
an episode's ego time (episode limit = 10 s warm-up + steps·Δt, at most the
paper's 200 s).
"""
from __future__ import annotations

import argparse
import tempfile
import time
from typing import Any


def bench(args: argparse.Namespace) -> dict[str, Any]:
    from darom.evaluation import episode_seed, run_episodes
    from darom.training import train

    episodes = max(int(args.episodes), 4)
    with tempfile.TemporaryDirectory(prefix="darom-bench-") as tmp:
        run = train("darom-gru", args.difficulty, seed=args.seed, preset="smoke", out=tmp, progress_bar=False)
        seeds = [episode_seed(args.seed, i) for i in range(episodes)]
        env_config = {"episode_limit_s": min(200.0, 10.0 + 0.1 * int(args.steps))}
        out: dict[str, Any] = {"method": "darom-gru", "difficulty": args.difficulty, "episodes": episodes,
                               "episode_limit_s": env_config["episode_limit_s"]}
        for workers in (1, 2):
            start = time.perf_counter()
            rows = run_episodes(None, "darom-gru", args.difficulty, "uniform", seeds, env_config=env_config,
                                run=str(run), workers=workers, in_subprocess=workers == 1)
            wall = time.perf_counter() - start
            out[f"episodes_per_s_{workers}w"] = episodes / wall
            out[f"env_steps_per_s_{workers}w"] = sum(r["steps"] for r in rows) / wall
        out["speedup_2w"] = out["episodes_per_s_2w"] / out["episodes_per_s_1w"]
    return out
