"""``python -m darom bench evaluate [--method darom-gru|mpc]``: evaluation episodes/s with 1 and 2 worker processes.

Trains a smoke-preset DAROM-GRU (seconds) into a temporary folder (``--method
mpc``: the MPC controller, nothing to train), then plays
the same ``max(--episodes, 4)`` Hard episodes with 1 and with 2 workers and
reports episodes/s, env steps/s and the 2-worker speed-up. ``--steps`` caps
an episode's ego time (episode limit = 10 s warm-up + steps·Δt, at most the
paper's 200 s).

It measures in a plain environment: ``OMP/MKL/OPENBLAS_NUM_THREADS`` are
removed from the environment the workers inherit (restored after), so the
figures show what :mod:`darom.workers` does for a user whose shell sets none
(issue 12: before it, 2 MPC workers ran 13x slower in a plain shell).
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from typing import Any


def bench(args: argparse.Namespace) -> dict[str, Any]:
    from darom.experiments.episodes import episode_seed, run_episodes
    from darom.experiments.training import train
    from darom.workers import THREAD_ENV_VARS, thread_share

    saved = {var: os.environ.pop(var) for var in THREAD_ENV_VARS if var in os.environ}
    try:
        out = _bench(args, episode_seed, run_episodes, train)
    finally:
        os.environ.update(saved)
    out["caller_thread_env"] = saved or None
    out.update({f"threads_per_worker_{w}w": thread_share(w) for w in (1, 2)})
    return out


def _bench(args: argparse.Namespace, episode_seed: Any, run_episodes: Any, train: Any) -> dict[str, Any]:
    episodes = max(int(args.episodes), 4)
    method = getattr(args, "method", None) or "darom-gru"
    if method not in ("darom-gru", "mpc"):
        raise ValueError(f"bench evaluate --method must be darom-gru or mpc, got {method!r}")
    with tempfile.TemporaryDirectory(prefix="darom-bench-") as tmp:
        run = None if method == "mpc" else str(
            train(method, args.difficulty, seed=args.seed, preset="smoke", out=tmp, progress_bar=False))
        seeds = [episode_seed(args.seed, i) for i in range(episodes)]
        env_config = {"ego_time_limit_s": min(190.0, 0.1 * int(args.steps))}
        out: dict[str, Any] = {"method": method, "difficulty": args.difficulty, "episodes": episodes,
                               "ego_time_limit_s": env_config["ego_time_limit_s"]}
        for workers in (1, 2):
            start = time.perf_counter()
            rows = run_episodes(None, method, args.difficulty, "uniform", seeds, env_config=env_config,
                                run=run, workers=workers, in_subprocess=workers == 1)
            wall = time.perf_counter() - start
            out[f"episodes_per_s_{workers}w"] = episodes / wall
            out[f"env_steps_per_s_{workers}w"] = sum(r["steps"] for r in rows) / wall
        out["speedup_2w"] = out["episodes_per_s_2w"] / out["episodes_per_s_1w"]
    return out
