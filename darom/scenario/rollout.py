"""Play one episode for a notebook: per-step records (reward components,
speed, lane, delay, safety overrides) and, optionally, rendered frames saved
as a GIF. Evaluation uses :mod:`darom.experiments.evaluation`; this is for looking."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from darom.scenario.scoring import darom_reward
from darom.utils import atomic_write


def rollout(env: Any, policy: Any, seed: int, render_every: int = 0,
            max_steps: int | None = None) -> tuple[pd.DataFrame, list[np.ndarray], str]:
    """Run one deterministic episode.

    :param env: an environment stack (:func:`darom.agents.stack.make_env`, ``render_mode="rgb_array"``
        for frames)
    :param policy: anything with SB3's ``predict``
    :param seed: the episode's seed
    :param render_every: keep a frame every this many steps (0: none)
    :param max_steps: stop early after this many steps
    :return: (one row per step, frames, outcome)
    """
    obs, info = env.reset(seed=int(seed))
    rows, frames, done, t = [], [], False, 0
    while not done and (max_steps is None or t < max_steps):
        action, _ = policy.predict(obs, deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        done, t = terminated or truncated, t + 1
        rows.append({"time": info["time"], "x": info["x"], "speed": info["speed"], "lane": info["lane"],
                     "delay": info.get("delay", 0), "safety_override": bool(info.get("safety_override", False)),
                     "darom_reward": darom_reward(info["rewards"]),
                     **{f"r_{k}": v for k, v in info["rewards"].items()}})
        if render_every and t % render_every == 0:
            frames.append(env.render())
    return pd.DataFrame(rows), frames, info.get("outcome", "no_merge") if done else "cut short"


def save_gif(frames: list[np.ndarray], path: str | os.PathLike, fps: int = 10) -> Path:
    """Write frames as an animated GIF (atomically)."""
    import imageio.v2 as imageio

    if not frames:
        raise ValueError("no frames to save: call rollout(..., render_every=N) with a render_mode env")
    return atomic_write(path, lambda tmp: imageio.mimsave(tmp, frames, format="GIF", duration=1.0 / fps, loop=0))
