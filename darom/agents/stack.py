"""Build the environment stack a method sees, bottom to top:

1. the SUMO merge environment (``darom/OnRampMerge-v0``), undelayed MDP;
2. :class:`~darom.delay.RandomDelayWrapper` in the method's view -> x_t = (o_t, u_t, ω_t);
3. :class:`~darom.agents.safety.SafetyWrapper` when the method uses the safety controller;
4. :class:`ScaleAugmented` for learned methods: a fixed, documented rescaling
   of x_t to O(1) values for the networks (the controllers below it work in
   physical units).

The action buffer u_t records the actions that were executed (after the safety
controller), since those are the ones that moved the ego.
"""
from __future__ import annotations

from typing import Any, Callable

import gymnasium as gym
import numpy as np

from darom import ENV_ID, spec
from darom.delay.layout import AugmentedLayout
from darom.agents.methods import Method, check_difficulty, get_method, reward_weights

# Scales (divisors) of the ego row [x, y, v] and neighbour rows [dx, dy, dv].
EGO_SCALE = (100.0, 10.0, 10.0)  # m, m, m/s
NEIGHBOUR_SCALE = (50.0, 10.0, 10.0)  # m, m, m/s
ACTION_SCALE = 5.0  # m/s² and lane-change units


def merge_layout(view: str, max_delay: int = 20) -> AugmentedLayout:
    """The augmented-state layout of the merge env in a view."""
    return AugmentedLayout(obs_shape=spec.OBS_SHAPE, action_dim=2, max_delay=max_delay, view=view)


class ScaleAugmented(gym.ObservationWrapper):
    """Divide x_t elementwise by fixed scales: positions by 100 m (ego x) or
    50 m (neighbour dx), lateral offsets by 10 m, speeds by 10 m/s, actions
    in u_t by 5, and ω_t by Ω_max.

    :param env: an environment emitting the flat augmented state of ``layout``
    :param layout: its :class:`AugmentedLayout`
    """

    def __init__(self, env: gym.Env, layout: AugmentedLayout) -> None:
        super().__init__(env)
        self.layout = layout
        rows = np.array([EGO_SCALE] + [NEIGHBOUR_SCALE] * (spec.N_ROWS - 1), dtype=np.float32)
        u = np.full((layout.buffer_len, layout.action_dim), ACTION_SCALE, dtype=np.float32)
        omega = float(max(layout.max_delay, 1))
        self.scale = layout.join(rows, u if layout.has_actions else None,
                                 omega if layout.has_delay else None)
        low = np.asarray(env.observation_space.low, dtype=np.float32) / self.scale
        high = np.asarray(env.observation_space.high, dtype=np.float32) / self.scale
        self.observation_space = gym.spaces.Box(low=low, high=high, dtype=np.float32)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return (np.asarray(observation, dtype=np.float32) / self.scale).astype(np.float32)


def make_env(method: str | Method, difficulty: str = "hard", delay_profile: Any = "uniform",
             max_delay: int = 20, env_config: dict[str, Any] | None = None,
             train_reward: bool = True, render_mode: str | None = None) -> gym.Env:
    """The full environment stack of a method.

    :param method: a method name or :class:`Method`
    :param difficulty: ``"easy"``, ``"medium"`` or ``"hard"``
    :param delay_profile: profile name, trace or profile object of the delay layer
    :param max_delay: Ω_max in steps
    :param env_config: overrides of the merge env's ``default_config()``
    :param train_reward: use the method's training reward weights (else the DAROM reward)
    :param render_mode: passed to the merge env
    """
    from darom.delay import RandomDelayWrapper

    m = get_method(method) if isinstance(method, str) else method
    check_difficulty(difficulty)
    config = dict(env_config or {})
    weights = reward_weights(m.reward) if train_reward else {}
    if weights:
        config["reward_weights"] = {**config.get("reward_weights", {}), **weights}
    env = gym.make(ENV_ID, difficulty=difficulty, config=config, render_mode=render_mode)
    env = RandomDelayWrapper(env, profile=delay_profile, max_delay=max_delay, view=m.view)
    if m.safety:
        from darom.agents.safety import SafetyWrapper

        env = SafetyWrapper(env)
    if m.learned:
        env = ScaleAugmented(env, merge_layout(m.view, max_delay))
    return env


def env_factory(method: str, difficulty: str, delay_profile: Any = "uniform", max_delay: int = 20,
                env_config: dict[str, Any] | None = None, train_reward: bool = True,
                threads: int | None = None) -> Callable[[], gym.Env]:
    """A picklable zero-argument factory for ``SubprocVecEnv`` workers.

    :param threads: when given, the worker that builds the env first sizes its thread
        pools to it (:func:`darom.workers.limit_threads`; e.g. 1 for a collection worker)
    """
    def _make() -> gym.Env:
        if threads is not None:
            from darom.workers import limit_threads

            limit_threads(threads)
        return make_env(method, difficulty, delay_profile, max_delay, env_config, train_reward)
    return _make
