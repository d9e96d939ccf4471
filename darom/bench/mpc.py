"""``python -m darom bench mpc``: decision time of the MPC baseline on real episodes.

Runs ``--episodes`` episodes (default 3) of the merge env at ``--difficulty``
(default hard) through the random-delay layer (uniform profile, Ω_max = 20,
the MPC's ``"delay"`` view), environment seeds ``--seed``, ``--seed + 1``, ...,
and times every ``MPCController.predict`` call (one decision = solving all
candidate lane sequences of that step). Prints the median and 95th percentile
over all decisions, per phase too, and the episodes' outcomes. There is no
baseline to compare with: the figure is absolute (target: median <= 20 ms on a
laptop CPU core).
"""
from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

MAX_DELAY: int = 20  # Ω_max (steps)


def make_mpc_env(difficulty: str, max_delay: int = MAX_DELAY, profile: Any = "uniform") -> Any:
    """The merge env at ``difficulty`` behind the delay layer's ``"delay"`` view.

    :param difficulty: ``"easy"``, ``"medium"`` or ``"hard"``
    :param max_delay: Ω_max in steps
    :param profile: delay profile of the delay layer
    """
    import gymnasium as gym

    from darom import ENV_ID
    from darom.delay import RandomDelayWrapper

    return RandomDelayWrapper(gym.make(ENV_ID, difficulty=difficulty), profile=profile,
                              max_delay=max_delay, view="delay")


def play_timed(env: Any, controller: Any, seed: int) -> dict[str, Any]:
    """One episode with the MPC, timing every decision.

    :param env: the env from :func:`make_mpc_env`
    :param controller: an :class:`darom.agents.mpc.MPCController`
    :param seed: environment seed of the episode
    :return: outcome, mean speed [m/s], decision times [ms] and phases, steps
    """
    obs, info = env.reset(seed=int(seed))
    times: list[float] = []
    phases: list[str] = []
    speeds: list[float] = []
    start, done = True, False
    while not done:
        t0 = time.perf_counter()
        action, _ = controller.predict(obs, episode_start=start, deterministic=True)
        times.append(1e3 * (time.perf_counter() - t0))
        phases.append(controller.last_plans[0].scene.phase)
        start = False
        obs, _, terminated, truncated, info = env.step(action)
        speeds.append(float(info.get("speed", np.nan)))
        done = bool(terminated or truncated)
    return {"seed": int(seed), "outcome": str(info.get("outcome", "no_merge")),
            "velocity": float(np.nanmean(speeds)), "times_ms": times, "phases": phases,
            "steps": len(times)}


def _stats(times: list[float]) -> dict[str, float]:
    if not times:
        return {"n": 0}
    arr = np.asarray(times)
    return {"n": int(arr.size), "median_ms": float(np.median(arr)), "p95_ms": float(np.percentile(arr, 95))}


def bench(args: argparse.Namespace) -> dict[str, Any]:
    """Time the MPC's decisions over a few episodes.

    :param args: ``difficulty``, ``episodes`` (>= 1), ``seed``, ``json``
    """
    from darom.agents.mpc import PHASES, MPCController

    episodes = int(getattr(args, "episodes", 3))
    if episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {episodes}")
    difficulty = str(getattr(args, "difficulty", "hard"))
    seed = int(getattr(args, "seed", 0))
    env = make_mpc_env(difficulty)
    controller = MPCController(max_delay=MAX_DELAY)
    try:
        rows = [play_timed(env, controller, seed + i) for i in range(episodes)]
    finally:
        env.close()
    times = [t for r in rows for t in r["times_ms"]]
    outcomes = {o: sum(r["outcome"] == o for r in rows) for o in ("success", "collision", "no_merge")}
    per_phase = {p: _stats([t for r in rows for t, q in zip(r["times_ms"], r["phases"]) if q == p])
                 for p in PHASES}
    result: dict[str, Any] = {
        "difficulty": difficulty, "episodes": episodes, "seed": seed,
        "n_decisions": len(times),
        "median_decision_ms": float(np.median(times)),
        "p95_decision_ms": float(np.percentile(times, 95)),
        "max_decision_ms": float(np.max(times)),
        "per_phase": per_phase,
        "outcomes": outcomes,
        "mean_speed": float(np.mean([r["velocity"] for r in rows])),
        "config": controller.config.__dict__ | {"merge_steps": list(controller.config.merge_steps)},
    }
    return result
