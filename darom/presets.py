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
"""
from __future__ import annotations

import copy
from typing import Any, Callable

from darom.validation import check_bool, check_number

PRESETS: dict[str, dict[str, Any]] = {
    "smoke": {
        "timesteps": 300,             # env steps per agent
        "sac": {"learning_rate": 3e-4, "batch_size": 32, "buffer_size": 5_000,
                "learning_starts": 100, "train_freq": 1, "gradient_steps": 1},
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
                "learning_starts": 1_000, "train_freq": 1, "gradient_steps": 1},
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
                "learning_starts": 100, "train_freq": 1, "gradient_steps": 1},
        "checkpoint_freq": 100_000,
        "eval_freq": 100_000,
        "eval_episodes": 51,
        "train_seeds": [0],
        "table_episodes": 500,
        "table_repeats": 3,
        "env": {},
    },
}


def _train_freq(name: str, value: Any) -> None:
    if isinstance(value, (list, tuple)):
        if len(value) != 2 or value[1] not in ("step", "episode"):
            raise ValueError(f"{name} must be a positive integer or [n, 'step' | 'episode'], got {value!r}")
        value = value[0]
    check_number(name, value, integer=True, low=1)


def _gradient_steps(name: str, value: Any) -> None:
    if check_number(name, value, integer=True, low=-1) == 0:
        raise ValueError(f"{name} must be a positive integer or -1 (as many as env steps), got 0")


def _auto_or_number(low: float | None, low_open: bool) -> Callable[[str, Any], None]:
    def check(name: str, value: Any) -> None:
        if isinstance(value, str) and (value == "auto" or value.startswith("auto_")):
            if value.startswith("auto_"):
                check_number(f"{name} initial value", _float_or_none(value[5:]), low=0, low_open=True)
            return
        check_number(name, value, low=low, low_open=low_open)
    return check


def _float_or_none(text: str) -> Any:
    try:
        return float(text)
    except ValueError:
        return text


def _number(**limits: Any) -> Callable[[str, Any], None]:
    return lambda name, value: check_number(name, value, **limits)


# The keys of "sac" a run may set (Stable-Baselines3 SAC keyword arguments) and the rule of each.
# A new key (e.g. a trainer option) needs an entry here, or check_run_config rejects it.
SAC_KEYS: dict[str, Callable[[str, Any], Any]] = {
    "learning_rate": _number(low=0, low_open=True),
    "buffer_size": _number(integer=True, low=1),
    "learning_starts": _number(integer=True, low=0),
    "batch_size": _number(integer=True, low=1),
    "tau": _number(low=0, high=1, low_open=True),
    "gamma": _number(low=0, high=1),
    "train_freq": _train_freq,
    "gradient_steps": _gradient_steps,
    "n_steps": _number(integer=True, low=1),
    "ent_coef": _auto_or_number(0, True),
    "target_update_interval": _number(integer=True, low=1),
    "target_entropy": _auto_or_number(None, False),
    "use_sde": check_bool,
    "sde_sample_freq": _number(integer=True, low=-1),
    "use_sde_at_warmup": check_bool,
    "optimize_memory_usage": check_bool,
    "stats_window_size": _number(integer=True, low=1),
}
# Every other preset key and its rule ("sac" and "env" have their own).
RUN_KEYS: dict[str, Callable[[str, Any], Any]] = {
    "timesteps": _number(integer=True, low=1),
    "checkpoint_freq": _number(integer=True, low=0),
    "eval_freq": _number(integer=True, low=0),
    "eval_episodes": _number(integer=True, low=0),
    "table_episodes": _number(integer=True, low=1),
    "table_repeats": _number(integer=True, low=1),
}


def check_run_config(config: dict[str, Any]) -> dict[str, Any]:
    """Check the type and range of every key of a preset-shaped config (``sac.*`` and ``env.*`` included).

    :param config: a preset with overrides applied (``train_seeds``/``table_*`` may be absent)
    :return: ``config``, unchanged
    :raises ValueError: the first bad key, naming its value and what is allowed
    """
    from darom.scenario.config import merge_config

    for key, value in config.items():
        if key in RUN_KEYS:
            RUN_KEYS[key](key, value)
        elif key == "train_seeds":
            if not isinstance(value, (list, tuple)) or not value:
                raise ValueError(f"train_seeds must be a non-empty list of seeds, got {value!r}")
            for seed in value:
                check_number("train_seeds entry", seed, integer=True, low=0)
        elif key == "sac":
            if not isinstance(value, dict):
                raise ValueError(f"sac must be a dict of SAC options, got {value!r}")
            for name, v in value.items():
                if name not in SAC_KEYS:
                    raise ValueError(f"unknown config key 'sac.{name}'; allowed: "
                                     f"{', '.join('sac.' + k for k in SAC_KEYS)}")
                SAC_KEYS[name](f"sac.{name}", v)
        elif key == "env":
            merge_config(value)
    return config


def get_preset(name: str) -> dict[str, Any]:
    """A deep copy of a preset; ``ValueError`` names the allowed ones."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; allowed presets: {', '.join(PRESETS)}")
    return copy.deepcopy(PRESETS[name])


def apply_overrides(config: dict[str, Any], overrides: dict[str, Any] | None) -> dict[str, Any]:
    """Merge ``overrides`` into ``config`` (nested dicts merge; dotted keys like
    ``"sac.batch_size"`` reach inside). Unknown top-level keys raise ``ValueError``;
    :func:`check_run_config` checks the values."""
    if overrides is not None and not isinstance(overrides, dict):
        raise ValueError(f"overrides must be a dict of preset keys, got {type(overrides).__name__} {overrides!r}")
    out = copy.deepcopy(config)
    for key, value in (overrides or {}).items():
        if not isinstance(key, str) or not key:
            raise ValueError(f"override keys must be names like 'sac.batch_size', got {key!r}")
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
