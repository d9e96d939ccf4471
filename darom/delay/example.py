"""The paper's augmented-state example (Table "augmented state construction"),
recomputed by :class:`RandomDelayWrapper` on a counter environment whose state
s_t is just t, so that o_t can be read as "s_k".

The paper's t = 1..8 are the first eight steps after ``reset()`` (whose s_0 is
received at once); ``delays`` are d_1..d_8. With the definitions, t = 7 gives
o_7 = s_3 and ω_7 = 4: the paper's table prints s_4 and 3, a slip (s_4 has
d_4 = 5 and arrives only at t = 9).
"""
from __future__ import annotations

from typing import Any, Sequence

import gymnasium as gym
import numpy as np
import pandas as pd

from darom.delay.wrapper import RandomDelayWrapper

PAPER_DELAYS: tuple[int, ...] = (0, 1, 0, 5, 4, 2, 1, 0)


class CounterEnv(gym.Env):
    """s_t = [t]; a 1-D action that does nothing (its index is what the buffer shows)."""

    observation_space = gym.spaces.Box(0.0, 1e6, shape=(1,), dtype=np.float32)
    action_space = gym.spaces.Box(0.0, 1e6, shape=(1,), dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self.t = 0
        return np.array([0.0], dtype=np.float32), {}

    def step(self, action: np.ndarray):
        self.t += 1
        return np.array([self.t], dtype=np.float32), 0.0, False, False, {}


def augmented_state_example(delays: Sequence[int] = PAPER_DELAYS, max_delay: int = 20) -> pd.DataFrame:
    """One row per step t: d_t, o_t (as ``s_k``), u_t (oldest first, masked zeros omitted,
    as the paper prints it) and ω_t. Action a_t is encoded as the number t."""
    env = RandomDelayWrapper(CounterEnv(), profile=list(delays), max_delay=max_delay, view="full")
    x, _ = env.reset(seed=0)
    rows = []
    for t in range(1, len(delays) + 1):
        x, _, _, _, info = env.step(np.array([t - 1], dtype=np.float32))  # a_(t-1) leads to s_t
        o, u, omega = env.layout.split(x)
        k = int(round(float(o[0])))
        actions = [f"a{int(round(float(a)))}" for a in u[: int(omega), 0][::-1]]
        rows.append({"t": t, "d_t": int(delays[t - 1]), "o_t": f"s{k}", "u_t": "[" + ", ".join(actions) + "]",
                     "omega_t": int(omega)})
    env.close()
    return pd.DataFrame(rows)
