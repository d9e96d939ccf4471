"""``python -m darom bench train``: SAC training speed per Delay-Aware Encoder.

Measures env steps per second of stock SB3 SAC (one gradient step per env
step, batch 512, the paper's learning rate 3e-5, one torch thread, CPU) with
each encoder in front of actor and critics, on a dummy environment whose
observation is the 134-value full-view augmented state x_t = (o_t, u_t, ω_t)
(Ω_max = 20). The dummy env costs next to nothing, so the figures are the
learner's cost; the real merge env adds its own (see ``bench env``). Its
states look like real ones where the encoders care: a random number of
neighbour rows then all-zero padding rows, ω_t ~ U{0..Ω_max} and u_t zero for
i >= ω_t (the GRU skips the zero part, the Transformer masks padding rows).

The baseline "none" (SB3's FlattenExtractor, the paper's No Encoder) runs in
the same call; ``ratio_vs_none`` is each encoder's speed over that baseline.
Use ``--steps 300`` for a quick figure (the CLI default, 3000, takes minutes
per encoder for the GRU).
"""
from __future__ import annotations

import argparse
import time
from typing import Any

import gymnasium as gym
import numpy as np

from darom import spec
from darom.delay.layout import AugmentedLayout

BENCH_ENCODERS: tuple[str, ...] = ("none", "mlp", "gru", "transformer")
MAX_DELAY: int = 20  # Ω_max (steps)
EPISODE_STEPS: int = 200


class DummyAugmentedEnv(gym.Env):
    """Cheap env emitting plausible flat augmented states x_t of ``layout`` (reward 0).

    :param layout: layout of x_t (view, Ω_max, o_t shape)
    :param seed: seed of the state generator
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, layout: AugmentedLayout, seed: int = 0) -> None:
        self.layout = layout
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (layout.size,), dtype=np.float32)
        self.action_space = gym.spaces.Box(spec.ACTION_LOW, spec.ACTION_HIGH, dtype=np.float32)
        self._rng = np.random.default_rng(seed)
        self._t = 0

    def _state(self) -> np.ndarray:
        lay, rng = self.layout, self._rng
        o = rng.normal(size=lay.obs_shape).astype(np.float32)
        o[1 + int(rng.integers(0, spec.N_NEIGHBOURS + 1)):] = 0.0  # padding rows
        omega = int(rng.integers(0, lay.max_delay + 1))
        u = rng.uniform(-5, 5, (lay.buffer_len, lay.action_dim)).astype(np.float32)
        u[omega:] = 0.0
        return lay.join(o, u if lay.has_actions else None, float(omega) if lay.has_delay else None)

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self._t = 0
        return self._state(), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self._t += 1
        return self._state(), 0.0, False, self._t >= EPISODE_STEPS, {}


def sac_steps_per_second(encoder: str, steps: int, batch_size: int = 512,
                         learning_starts: int = 100, seed: int = 0) -> tuple[float, float]:
    """Env steps/s of SAC training with ``encoder`` (timed after a warm-up of learning_starts + 10 steps).

    :return: (steps per wall-clock second, steps per CPU second of this process);
        the second is less disturbed by other processes on a shared machine

    :param encoder: a name in ``darom.encoders.ENCODERS``
    :param steps: timed env steps N (one gradient step each)
    :param batch_size: SAC batch size (paper: 512)
    :param learning_starts: untimed steps before learning starts
    :param seed: seed of env and learner
    """
    from stable_baselines3 import SAC

    from darom.encoders import check_encoder, policy_kwargs_for

    check_encoder(encoder)
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    layout = AugmentedLayout(spec.OBS_SHAPE, 2, MAX_DELAY, "full")
    env = DummyAugmentedEnv(layout, seed=seed)
    model = SAC("MlpPolicy", env, learning_rate=3e-5, batch_size=batch_size,
                learning_starts=learning_starts, buffer_size=max(10_000, learning_starts + steps + 20),
                seed=seed, device="cpu", verbose=0, policy_kwargs=policy_kwargs_for(encoder, layout))
    model.learn(learning_starts + 10)  # fill the buffer, first updates
    wall, cpu = time.perf_counter(), time.process_time()
    model.learn(steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - wall), steps / (time.process_time() - cpu)


def bench(args: argparse.Namespace) -> dict[str, Any]:
    """SAC env steps/s per encoder and the ratio to "none", on one torch thread
    (wall clock, and per CPU second of this process).

    :param args: ``steps`` (timed env steps per encoder, default 300), ``seed``;
        optional ``encoders`` (list), ``batch_size`` (512), ``learning_starts`` (100)
    """
    import torch

    steps = int(getattr(args, "steps", None) or 300)
    seed = int(getattr(args, "seed", 0) or 0)
    encoders = list(getattr(args, "encoders", None) or BENCH_ENCODERS)
    if "none" not in encoders:
        encoders.insert(0, "none")  # the baseline always runs in the same call
    batch_size = int(getattr(args, "batch_size", 512))
    learning_starts = int(getattr(args, "learning_starts", 100))
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        speed = {e: sac_steps_per_second(e, steps, batch_size, learning_starts, seed) for e in encoders}
    finally:
        torch.set_num_threads(threads)
    wall = {e: v[0] for e, v in speed.items()}
    cpu = {e: v[1] for e, v in speed.items()}
    return {
        "steps": steps, "batch_size": batch_size, "torch_threads": 1,
        "obs_size": AugmentedLayout(spec.OBS_SHAPE, 2, MAX_DELAY, "full").size,
        "steps_per_s": {e: round(v, 2) for e, v in wall.items()},
        "ratio_vs_none": {e: round(v / wall["none"], 3) for e, v in wall.items()},
        "steps_per_cpu_s": {e: round(v, 2) for e, v in cpu.items()},
        "cpu_ratio_vs_none": {e: round(v / cpu["none"], 3) for e, v in cpu.items()},
    }
