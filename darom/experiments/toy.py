"""A toy random-delay MDP for teaching: Pendulum-v1 under random observation delay.

SAC is trained once on the delayed observation only (``delayed_only``: not
Markov, the agent cannot tell where the pendulum is now) and once on the full
augmented state (``full``: o_t, u_t, ω_t, which restores the Markov property),
over several training seeds; the two bands of learning curves show the loss
and the repair.

The delay has to be long enough to matter. ω_t is the age of the freshest
state that has arrived, so its mean is far below that of d_t
(:mod:`darom.delay.effective`): at Ω_max = 5 steps of Pendulum's Δt = 0.05 s
and d_t ~ U{0..5}, E[ω_t] = 1.77 steps (89 ms), too short to break the Markov
property, and both views learned the same curve. A pilot at U{0..20}
(E[ω_t] = 4.43 steps, a 24-value x_t) left *both* views near -900 after 10k
steps. The defaults here, triangular d_t up to Ω_max = 10 steps (0.5 s;
E[ω_t] = 3.97 steps = 0.2 s, a 14-value x_t), keep about that effective delay
with half the action buffer (docs/delay.md, "The toy task", has the result).

Every run is a pure function of its config and cached as a small CSV under
``out`` (atomic writes), so :func:`run_toy_experiment` resumes where it stopped.
``python -m darom toy`` runs it and writes its figure.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Sequence

import gymnasium as gym
import numpy as np
import pandas as pd

from darom.utils import atomic_write_text, config_hash

# SAC steps per (view, seed) and training seeds, for every preset of darom.experiments.presets (laptop: as quick)
TOY_BUDGETS: dict[str, int] = {"smoke": 300, "quick": 20_000, "laptop": 20_000, "paper": 40_000}
TOY_SEEDS: dict[str, tuple[int, ...]] = {"smoke": (0,), "quick": (0, 1, 2), "laptop": (0, 1, 2),
                                         "paper": (0, 1, 2, 3, 4)}
TOY_VIEWS: tuple[str, ...] = ("delayed_only", "full")
TOY_MAX_DELAY: int = 10  # Ω_max in steps of Pendulum's Δt = 0.05 s (0.5 s)
TOY_PROFILE: str = "triangular"  # E[d] = 5 steps, E[ω] = 3.97 steps (0.2 s)
TOY_DT: float = 0.05  # s, Pendulum-v1's step


def make_delayed_pendulum(view: str = "full", max_delay: int = TOY_MAX_DELAY,
                          profile: Any = TOY_PROFILE) -> gym.Env:
    """Pendulum-v1 wrapped as a random-delay MDP.

    :param view: delay-layer view (``"delayed_only"`` or ``"full"``, or any other)
    :param max_delay: Ω_max in steps of Pendulum's 0.05 s
    :param profile: delay profile name, trace or object
    """
    from darom.delay import RandomDelayWrapper

    return RandomDelayWrapper(gym.make("Pendulum-v1"), profile=profile, max_delay=max_delay, view=view, dt=TOY_DT)


def train_delayed_pendulum(view: str, timesteps: int = 15_000, max_delay: int = TOY_MAX_DELAY, seed: int = 0,
                           eval_episodes: int = 10, profile: str = TOY_PROFILE) -> dict[str, Any]:
    """Train SAC on the delayed Pendulum in one view.

    :param view: delay-layer view of x_t
    :param timesteps: SAC environment steps
    :param max_delay: Ω_max (steps of 0.05 s)
    :param seed: seed of SAC and of the training episodes (delays included)
    :param eval_episodes: deterministic evaluation episodes (fixed seeds 10000, 10001, ...)
    :param profile: delay profile name
    :return: ``{"curve": DataFrame(env_steps, episode_return), "eval_return": mean deterministic
        return over ``eval_episodes`` fixed-seed episodes}``
    """
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.monitor import Monitor

    torch.set_num_threads(1)
    env = Monitor(make_delayed_pendulum(view, max_delay, profile))
    env.reset(seed=seed)
    rows: list[dict[str, float]] = []

    class _Log(BaseCallback):
        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                if "episode" in info:
                    rows.append({"env_steps": self.num_timesteps, "episode_return": info["episode"]["r"]})
            return True

    model = SAC("MlpPolicy", env, learning_rate=1e-3, batch_size=256, learning_starts=1_000, seed=seed,
                verbose=0, device="cpu")
    model.learn(timesteps, callback=_Log(), progress_bar=False)
    eval_env = make_delayed_pendulum(view, max_delay, profile)
    returns = []
    for i in range(eval_episodes):
        obs, _ = eval_env.reset(seed=10_000 + i)
        done, total = False, 0.0
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, r, term, trunc, _ = eval_env.step(action)
            total, done = total + float(r), term or trunc
        returns.append(total)
    env.close(), eval_env.close()
    return {"curve": pd.DataFrame(rows, columns=["env_steps", "episode_return"]),
            "eval_return": float(np.mean(returns))}


def _train_and_cache(cfg: dict, stem: Path) -> None:
    """Train one toy run and write its curve (``.csv``) and then its summary (``.json``), each atomically."""
    result = train_delayed_pendulum(cfg["view"], cfg["timesteps"], cfg["max_delay"], cfg["seed"],
                                    cfg["eval_episodes"], cfg["profile"])
    atomic_write_text(stem.with_suffix(".csv"), result["curve"].to_csv(index=False))
    atomic_write_text(stem.with_suffix(".json"), json.dumps({**cfg, "eval_return": result["eval_return"]}, indent=2))


def run_toy_experiment(out: str | os.PathLike, timesteps: int, seeds: Sequence[int] = (0, 1, 2),
                       views: Sequence[str] = TOY_VIEWS, max_delay: int = TOY_MAX_DELAY,
                       profile: str = TOY_PROFILE, eval_episodes: int = 10, jobs: int = 1,
                       archive: str | os.PathLike | None = None) -> pd.DataFrame:
    """Every (view, seed) run of the toy task, each cached in ``out`` (resumable).

    :param out: cache directory; one ``<view>_s<seed>_<hash>.csv`` (+ ``.json``) per run
    :param timesteps: SAC steps per run
    :param seeds: training seeds (>= 3 for bands)
    :param views: delay-layer views compared
    :param max_delay: Ω_max (steps of 0.05 s)
    :param profile: delay profile name
    :param eval_episodes: deterministic evaluation episodes per run
    :param jobs: runs trained at a time (worker processes when > 1; each run is seeded on its own,
        so the results do not depend on it)
    :param archive: a folder kept across machines (:mod:`darom.experiments.archive`, e.g. committed): a run
        missing from ``out`` is copied from ``<archive>/toy/``, and every run of ``out`` goes there
    :return: long DataFrame (view, seed, env_steps, episode_return, eval_return)
    """
    out = Path(out)
    runs = []  # seed-major: a partial run already compares the views
    for seed in seeds:
        for view in views:
            cfg = {"view": view, "seed": int(seed), "timesteps": int(timesteps), "max_delay": int(max_delay),
                   "profile": profile, "eval_episodes": int(eval_episodes)}
            runs.append((cfg, out / f"{view}_s{seed}_{config_hash(cfg)}"))
    def have(stem: Path) -> bool:
        return stem.with_suffix(".csv").exists() and stem.with_suffix(".json").exists()

    def copy(src: Path, dst: Path) -> None:  # the curve first, the summary (which marks it done) last
        for suffix in (".csv", ".json"):
            atomic_write_text(dst.with_suffix(suffix), src.with_suffix(suffix).read_text())

    shelf = Path(archive) / "toy" if archive is not None else None
    for _, stem in runs:
        if shelf is not None and not have(stem) and have(shelf / stem.name):
            copy(shelf / stem.name, stem)
    missing = [(cfg, stem) for cfg, stem in runs if not have(stem)]
    if jobs > 1 and len(missing) > 1:
        from darom.workers import worker_pool

        with worker_pool(min(int(jobs), len(missing))) as pool:
            for future in [pool.submit(_train_and_cache, cfg, stem) for cfg, stem in missing]:
                future.result()
    else:
        for cfg, stem in missing:
            _train_and_cache(cfg, stem)
    for _, stem in runs:
        if shelf is not None and not have(shelf / stem.name):
            copy(stem, shelf / stem.name)
    frames = []
    for cfg, stem in runs:
        curve = pd.read_csv(stem.with_suffix(".csv"))
        curve["view"], curve["seed"] = cfg["view"], cfg["seed"]
        curve["eval_return"] = json.loads(stem.with_suffix(".json").read_text())["eval_return"]
        frames.append(curve)
    return pd.concat(frames, ignore_index=True)[["view", "seed", "env_steps", "episode_return", "eval_return"]]


def curve_bands(runs: pd.DataFrame, n_points: int = 40, window: int = 5) -> pd.DataFrame:
    """Mean and min..max band over seeds of each view's learning curve, on a common step grid.

    Each seed's episode returns are smoothed (moving mean over ``window`` episodes) and
    interpolated onto ``n_points`` steps between the latest first and the earliest last episode.

    :param runs: output of :func:`run_toy_experiment`
    :param n_points: grid points
    :param window: smoothing window (episodes)
    :return: DataFrame (view, env_steps, mean, low, high, n_seeds)
    """
    rows = []
    for view, df in runs.groupby("view", sort=False):
        per_seed = [g.sort_values("env_steps") for _, g in df.groupby("seed")]
        lo = max(float(g["env_steps"].iloc[0]) for g in per_seed)
        hi = min(float(g["env_steps"].iloc[-1]) for g in per_seed)
        grid = np.linspace(lo, hi, n_points) if hi > lo else np.array([lo])
        ys = np.array([np.interp(grid, g["env_steps"], g["episode_return"].rolling(window, min_periods=1).mean())
                       for g in per_seed])
        rows += [{"view": view, "env_steps": float(s), "mean": float(m), "low": float(a), "high": float(b),
                  "n_seeds": len(per_seed)}
                 for s, m, a, b in zip(grid, ys.mean(0), ys.min(0), ys.max(0))]
    return pd.DataFrame(rows, columns=["view", "env_steps", "mean", "low", "high", "n_seeds"])
