"""Budgets: ``smoke`` (seconds, for tests), ``quick`` (a laptop, the default of
``run_all.sh``) and ``paper`` (7M steps per agent, for GPUs and clusters).

A preset fixes the SAC hyper-parameters, the training budget, the in-training
evaluation and the evaluation protocol of the tables. Any key can be
overridden (``darom.train(..., overrides={...})``, ``--set key=value``).

The paper trains every agent for 7,000,000 steps at learning rate 3e-5 and
batch 512 and evaluates 500 episodes three times. On a 2-core CPU that is out
of reach (REFERENCE: ~64 env steps/s with the flat MLP, ~10 with a GRU), so
``quick`` scales the budget down and raises the learning rate to 3e-4, which
the prototype of this road learned with in ~60k steps undelayed. Both are
listed in the README's Deviations.

Two keys concern speed, not results: ``sac.trainer`` ("fast", the default:
:class:`darom.fast_sac.FastSAC`, SB3's math in a faster ``train()``; "sb3":
SB3's own ``SAC.train``) and ``n_envs`` (env worker processes collecting
experience, default 1; ``gradient_steps`` is multiplied by it so the updates
per env step stay the same). Both are part of a run's config and hash.
"""
from __future__ import annotations

import copy
from typing import Any

PRESETS: dict[str, dict[str, Any]] = {
    "smoke": {
        "timesteps": 300,             # env steps per agent
        "sac": {"learning_rate": 3e-4, "batch_size": 32, "buffer_size": 5_000,
                "learning_starts": 100, "train_freq": 1, "gradient_steps": 1,
                "trainer": "fast"},   # "fast" (darom.fast_sac.FastSAC, same math) or "sb3"
        "n_envs": 1,                  # env worker processes feeding the learner (1: in-process)
        "checkpoint_freq": 200,       # env steps between checkpoints (model + replay buffer)
        "eval_freq": 0,               # env steps between in-training evaluations (0: off)
        "eval_episodes": 0,           # episodes per in-training evaluation
        "train_seeds": [0],           # independent training seeds per (method, difficulty)
        "table_episodes": 2,          # evaluation episodes per seed for the tables
        "table_repeats": 1,           # evaluation repeats of one model (paper: 3) when one seed
        "env": {"episode_limit_s": 40.0},  # s, shorter episodes keep smoke runs fast
    },
    "quick": {
        "timesteps": 10_000,
        "sac": {"learning_rate": 3e-4, "batch_size": 128, "buffer_size": 100_000,
                "learning_starts": 1_000, "train_freq": 1, "gradient_steps": 1,
                "trainer": "fast"},
        "n_envs": 1,
        "checkpoint_freq": 5_000,
        "eval_freq": 0,
        "eval_episodes": 0,
        "train_seeds": [0],
        "table_episodes": 10,
        "table_repeats": 3,
        "env": {},
    },
    "paper": {
        "timesteps": 7_000_000,
        "sac": {"learning_rate": 3e-5, "batch_size": 512, "buffer_size": 1_000_000,
                "learning_starts": 100, "train_freq": 1, "gradient_steps": 1,
                "trainer": "fast"},
        "n_envs": 1,
        "checkpoint_freq": 100_000,
        "eval_freq": 100_000,
        "eval_episodes": 51,
        "train_seeds": [0],
        "table_episodes": 500,
        "table_repeats": 3,
        "env": {},
    },
}


def get_preset(name: str) -> dict[str, Any]:
    """A deep copy of a preset; ``ValueError`` names the allowed ones."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; allowed presets: {', '.join(PRESETS)}")
    return copy.deepcopy(PRESETS[name])


def apply_overrides(config: dict[str, Any], overrides: dict[str, Any] | None) -> dict[str, Any]:
    """Merge ``overrides`` into ``config`` (nested dicts merge; dotted keys like
    ``"sac.batch_size"`` reach inside). Unknown top-level keys raise ``ValueError``."""
    out = copy.deepcopy(config)
    for key, value in (overrides or {}).items():
        parts = key.split(".")
        target = out
        for part in parts[:-1]:
            if part not in target or not isinstance(target[part], dict):
                raise ValueError(f"unknown config key {key!r}; top-level keys: {', '.join(sorted(config))}")
            target = target[part]
        leaf = parts[-1]
        if len(parts) == 1 and leaf not in target:
            raise ValueError(f"unknown config key {key!r}; allowed: {', '.join(sorted(config))}")
        if isinstance(target.get(leaf), dict) and isinstance(value, dict):
            target[leaf] = {**target[leaf], **value}
        else:
            target[leaf] = value
    return out


def parse_set(items: list[str] | None) -> dict[str, Any]:
    """Parse CLI ``--set key=value`` items; values are read as JSON when they parse."""
    import json

    out: dict[str, Any] = {}
    for item in items or []:
        if "=" not in item:
            raise ValueError(f"--set expects key=value, got {item!r}")
        key, raw = item.split("=", 1)
        try:
            out[key] = json.loads(raw)
        except json.JSONDecodeError:
            out[key] = raw
    return out
