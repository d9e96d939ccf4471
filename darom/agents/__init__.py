"""Stage 3, the agents: the method registry, the environment stack a method sees, the Delay-Aware
Encoders, the safety controller, the MPC, scripted policies and the fast SAC.
"""
from __future__ import annotations

from typing import Any

# the names of the old module ``darom.agents`` (now :mod:`darom.agents.stack`), imported on first use
_STACK = ("merge_layout", "ScaleAugmented", "make_env", "env_factory", "EGO_SCALE", "NEIGHBOUR_SCALE", "ACTION_SCALE")


def __getattr__(name: str) -> Any:
    if name in _STACK:
        from darom.agents import stack

        return getattr(stack, name)
    raise AttributeError(f"module 'darom.agents' has no attribute {name!r}")
