"""``python -m darom bench memory``: bytes of SB3's replay buffer for the paper preset.

The paper preset keeps SB3's default 1,000,000 transitions of the 134-value
full-view state x_t (float32). SB3 stores observations and next observations
separately unless ``optimize_memory_usage`` is on. The figures come from the
arrays SB3 allocates (``nbytes``) for a buffer of ``--steps`` transitions
(default here 1M when --steps is left at its CLI default), so nothing is
estimated by hand.
"""
from __future__ import annotations

import argparse
from typing import Any

import numpy as np


def buffer_bytes(n: int, obs_dim: int = 134, action_dim: int = 2, optimize: bool = False) -> int:
    """Bytes of the arrays of an SB3 ``ReplayBuffer`` of ``n`` transitions."""
    import gymnasium as gym
    from stable_baselines3.common.buffers import ReplayBuffer

    obs = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
    act = gym.spaces.Box(-1.0, 1.0, (action_dim,), np.float32)
    buf = ReplayBuffer(n, obs, act, device="cpu", optimize_memory_usage=optimize,
                       handle_timeout_termination=not optimize)
    arrays = [buf.observations, buf.actions, buf.rewards, buf.dones, buf.timeouts]
    if not optimize:
        arrays.append(buf.next_observations)
    return int(sum(a.nbytes for a in arrays))


def bench(args: argparse.Namespace) -> dict[str, Any]:
    n = 1_000_000 if args.steps == 3000 else int(args.steps)
    plain, optimized = buffer_bytes(n), buffer_bytes(n, optimize=True)
    return {"transitions": n, "obs_dim": 134, "replay_buffer_gb": plain / 1e9,
            "replay_buffer_gb_optimize_memory_usage": optimized / 1e9, "ratio_optimized": optimized / plain}
