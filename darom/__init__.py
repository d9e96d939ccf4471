"""DAROM: Delay-Aware RL for highway On-Ramp Merging under stochastic latency.

Importing the package registers the Gymnasium environment
``darom/OnRampMerge-v0`` and needs no SUMO: the delay layer (:mod:`darom.delay`),
the encoders, the MPC and the safety controller are pure numpy/torch. The
environment (:mod:`darom.scenario.env`, ``gym.make``) checks that SUMO (pip
``eclipse-sumo`` + ``libsumo``) is usable and fails fast with
:class:`SumoNotFoundError` and an install hint otherwise. Heavy parts (torch,
SB3) load lazily: ``darom.train``, ``darom.evaluate`` and ``darom.load_policy`` (a shipped policy
folder's actor, :mod:`darom.agents.policy_file`) import them on first use.
"""
from __future__ import annotations

from typing import Any

from darom._sumo import SumoNotFoundError

__version__ = "0.1.0"

import gymnasium as _gym  # noqa: E402

ENV_ID = "darom/OnRampMerge-v0"
if ENV_ID not in _gym.registry:
    _gym.register(id=ENV_ID, entry_point="darom.scenario.env:OnRampMergeEnv")

_LAZY = {"train": ("darom.experiments.training", "train"), "evaluate": ("darom.experiments.evaluation", "evaluate"),
         "make_env": ("darom.agents.stack", "make_env"), "load_policy": ("darom.agents.policy_file", "load_policy")}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        return getattr(importlib.import_module(module), attr)
    raise AttributeError(f"module 'darom' has no attribute {name!r}")


__all__ = ["ENV_ID", "SumoNotFoundError", "make_env", "train", "evaluate", "load_policy", "__version__"]
