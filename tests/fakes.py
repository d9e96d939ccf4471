"""Pure-numpy stand-ins shared by tests (no SUMO).

:class:`FakeMergeEnv` has the merge env's interface (obs Box (31, 3) float32,
action Box [-5, 5]^2, ``undelayed_rows = (0,)``, ``linear_predictor``) and
states that encode their step index t, so a test can tell which state s_k the
agent received:

* row 0 (ego, absolute frame): [x, y, v] = [t, 0, 10];
* rows 1..n_vehicles (neighbours): [dx, dy, dv] = [t, i, i] for row i
  (so dx encodes t, dv = i is non-zero and known);
* the remaining rows: zero padding (no vehicle).

The episode is truncated after ``max_steps`` steps; the reward is t.
"""
from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from darom.spec import ACTION_HIGH, ACTION_LOW, DT, OBS_SHAPE


class FakeMergeEnv(gym.Env):
    """Merge-env look-alike whose state s_t encodes t (see module docstring).

    :param n_vehicles: neighbour rows filled (<= 30); the rest is padding
    :param max_steps: truncation after this many steps
    """

    metadata: dict[str, Any] = {"render_modes": []}
    undelayed_rows: tuple[int, ...] = (0,)
    dt: float = DT

    def __init__(self, n_vehicles: int = 4, max_steps: int = 50) -> None:
        self.n_vehicles = int(n_vehicles)
        self.max_steps = int(max_steps)
        self.observation_space = spaces.Box(-1e4, 1e4, OBS_SHAPE, dtype=np.float32)
        self.action_space = spaces.Box(ACTION_LOW, ACTION_HIGH, dtype=np.float32)
        self.t = 0
        self.actions: list[np.ndarray] = []  # a_0, a_1, ... as applied

    def state(self, t: int) -> np.ndarray:
        """s_t, the undelayed observation at step t."""
        s = np.zeros(OBS_SHAPE, dtype=np.float32)
        s[0] = [t, 0.0, 10.0]
        for i in range(1, self.n_vehicles + 1):
            s[i] = [t, i, i]
        return s

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.t = 0
        self.actions = []
        return self.state(0), {"t": 0}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self.actions.append(np.asarray(action, dtype=np.float32).copy())
        self.t += 1
        return self.state(self.t), float(self.t), False, self.t >= self.max_steps, {"t": self.t}

    @staticmethod
    def linear_predictor(o: np.ndarray, omega: int) -> np.ndarray:
        """Merge env's constant-velocity predictor: dx += dv·ω·Δt on non-zero neighbour rows."""
        o_hat = np.array(o, dtype=np.float32, copy=True)
        rows = np.any(o_hat[1:] != 0, axis=1)
        o_hat[1:][rows, 0] += o_hat[1:][rows, 2] * omega * DT
        return o_hat


class RecordObs(gym.Wrapper):
    """Keeps the last raw observation of the wrapped env (s_t) in ``current``."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.current: np.ndarray | None = None

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self.current = np.array(obs, copy=True)
        return obs, info

    def step(self, action: Any) -> tuple[np.ndarray, Any, bool, bool, dict[str, Any]]:
        obs, *rest = self.env.step(action)
        self.current = np.array(obs, copy=True)
        return (obs, *rest)
