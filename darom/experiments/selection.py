"""Model selection: which in-training evaluation's checkpoint a run keeps for the tables.

Every rule is an order of evaluations (rows of ``evals.csv``: ``success_rate``, ``collision_rate``,
``avg_return`` on the run's held-out selection episodes, and ``env_steps``); the run keeps the
maximum (:func:`select`). :func:`darom.experiments.sac_run.selection_key` is the key of
:data:`DEFAULT_RULE`. The rules are the candidates of the pre-registered study
(``docs/selection_study.md``, ``scripts/selection_study.py``); the study measured which one picks the
checkpoint that then does best on fresh episodes.

A rule is *admissible* when, at equal success, it never ranks a checkpoint with more collisions above
one with fewer: a collision ends an episode at −1000 while a stall pays −1000 plus its step costs, so
ordering 0 %-success checkpoints by return rewards an early crash over a stall (``"return"`` does).
"""
from __future__ import annotations

import math
from typing import Any, Callable, Sequence

from darom.validation import check_choice


def _number(evaluation: dict[str, Any], key: str, missing: float) -> float:
    """A finite float of an evaluation row, ``missing`` where it is absent or not finite (NaN)."""
    value = evaluation.get(key)
    try:
        value = float(value)
    except (TypeError, ValueError):
        return missing
    return value if math.isfinite(value) else missing


def _success(e: dict[str, Any]) -> float:
    return _number(e, "success_rate", -math.inf)


def _fewer_collisions(e: dict[str, Any]) -> float:
    return -_number(e, "collision_rate", math.inf)  # an unknown collision rate ranks last


# name -> (key: larger is better, description)
RULES: dict[str, tuple[Callable[[dict[str, Any]], tuple[float, ...]], str]] = {
    "return": (lambda e: (_success(e), _number(e, "avg_return", -math.inf), int(e["env_steps"])),
               "higher success, then higher mean return, then the later step (rewards an early crash "
               "over a stall: not admissible)"),
    "collisions-later": (lambda e: (_success(e), _fewer_collisions(e), int(e["env_steps"])),
                         "higher success, then fewer collisions, then the later step"),
    "collisions-earlier": (lambda e: (_success(e), _fewer_collisions(e), -int(e["env_steps"])),
                           "higher success, then fewer collisions, then the earlier step"),
    "final": (lambda e: (float(int(e["env_steps"])),), "the last evaluated checkpoint (rliable's protocol)"),
}
ADMISSIBLE = ("collisions-later", "collisions-earlier", "final")
DEFAULT_RULE = "collisions-later"  # the study's pick (docs/selection_study.md section 5, applied in section 6)


def rule_key(evaluation: dict[str, Any], rule: str = DEFAULT_RULE) -> tuple[float, ...]:
    """The sort key of one evaluation under a rule (the kept checkpoint is the maximum).

    :param evaluation: a row of ``evals.csv`` (``success_rate``, ``collision_rate``, ``avg_return`` in % and
        return units, ``env_steps``)
    :param rule: a name of :data:`RULES`
    :raises ValueError: an unknown rule, naming the allowed ones
    """
    check_choice("selection rule", rule, tuple(RULES))
    return RULES[rule][0](evaluation)


def select(evaluations: Sequence[dict[str, Any]], rule: str = DEFAULT_RULE) -> dict[str, Any]:
    """The evaluation whose checkpoint a rule keeps.

    :param evaluations: rows of ``evals.csv`` (at least one)
    :param rule: a name of :data:`RULES`
    :raises ValueError: no evaluations, or an unknown rule
    """
    check_choice("selection rule", rule, tuple(RULES))
    if not evaluations:
        raise ValueError("no evaluations to select from")
    return max(evaluations, key=lambda e: rule_key(e, rule))
