"""A toy random-delay MDP for teaching: Pendulum-v1 under random observation delay.

Trained with SAC once on the delayed observation only (``delayed_only``: not
Markov, the agent cannot tell where the pendulum is now) and once on the full
augmented state (``full``: o_t, u_t, ω_t, which restores the Markov property),
the two learning curves show the loss and the repair. Runs in minutes on a CPU.
"""
from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pandas as pd

TOY_BUDGETS: dict[str, int] = {"smoke": 300, "quick": 12_000, "paper": 40_000}  # SAC steps per view


def make_delayed_pendulum(view: str = "full", max_delay: int = 5, profile: Any = "uniform") -> gym.Env:
    """Pendulum-v1 wrapped as a random-delay MDP.

    :param view: delay-layer view (``"delayed_only"`` or ``"full"``, or any other)
    :param max_delay: Ω_max in steps of Pendulum's 0.05 s
    :param profile: delay profile name, trace or object
    """
    from darom.delay import RandomDelayWrapper

    return RandomDelayWrapper(gym.make("Pendulum-v1"), profile=profile, max_delay=max_delay, view=view, dt=0.05)


def train_delayed_pendulum(view: str, timesteps: int = 15_000, max_delay: int = 5, seed: int = 0,
                           eval_episodes: int = 10) -> dict[str, Any]:
    """Train SAC on the delayed Pendulum in one view.

    :return: ``{"curve": DataFrame(env_steps, episode_return), "eval_return": mean deterministic
        return over ``eval_episodes`` fixed-seed episodes}``
    """
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.monitor import Monitor

    torch.set_num_threads(1)
    env = Monitor(make_delayed_pendulum(view, max_delay))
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
    eval_env = make_delayed_pendulum(view, max_delay)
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
