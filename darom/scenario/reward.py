"""The reward R_t of the merge MDP as a pure function (paper Section "Reward Function").

R_t = Σ_k w_k r_k over the components k (``info["rewards"]``):

* ``step``     r_step = -c_exist                            (c_exist = 0.3)
* ``progress`` r_prog = λ_prog (p_t - p_(t-1))              (λ_prog = 1.5 per m of ego x)
* ``comfort``  r_comf = -λ_jerk |a_lk(t) - a_lk(t-1)|        (λ_jerk = 1.5 per m/s²)
* ``gap``      r_safe = -λ_gap Σ_(k in ahead, behind) tanh(1 / (|d_k| + ε)) 1[d_k < d_safe]
               (λ_gap = 10, ε = 1e-3, d_safe = 20 m; d_k the bumper-to-bumper gap to the
               nearest same-lane vehicle ahead / behind)
* ``event``    at most one event a step, the first that holds in :data:`EVENT_PRIORITY`:
               collision -1000, goal +500, emergency stop -1000, first merge +500,
               timeout -1000, a non-keep lane-change command -5.

The constants are the authors' release; its total scale 0.1 is carried by the
default weights w_k = 0.1, so a clean success returns about +180 as in the paper.
Deviation from the release: the timeout is checked *before* the lane-change
command, so a lane change at the last step no longer masks the timeout penalty.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

COMPONENTS: tuple[str, ...] = ("step", "progress", "comfort", "gap", "event")
EVENT_PRIORITY: tuple[str, ...] = ("collision", "goal", "emergency_stop", "merge", "timeout", "lane_change")

_EVENT_SET = frozenset(EVENT_PRIORITY)
DEFAULT_REWARD_PARAMS: dict[str, Any] = {
    "step_cost": 0.3,        # c_exist, per step
    "progress_gain": 1.5,    # λ_prog, per m of ego x progress
    "jerk_gain": 1.5,        # λ_jerk, per m/s² of |a_lk(t) - a_lk(t-1)|
    "gap_gain": 10.0,        # λ_gap
    "gap_threshold": 20.0,   # d_safe, m (bumper to bumper)
    "gap_eps": 1e-3,         # ε, m
    "events": {              # event values (unscaled)
        "collision": -1000.0,
        "goal": 500.0,
        "emergency_stop": -1000.0,
        "merge": 500.0,
        "timeout": -1000.0,
        "lane_change": -5.0,
    },
}
DEFAULT_WEIGHTS: dict[str, float] = {name: 0.1 for name in COMPONENTS}  # the release's total scale 0.1


def select_event(flags: Mapping[str, bool]) -> str | None:
    """The one event of a step: the first of :data:`EVENT_PRIORITY` whose flag is set.

    :param flags: event name -> whether it happened this step (missing names count as False)
    :returns: the event name, or None
    """
    if not flags.keys() <= _EVENT_SET:
        unknown = set(flags) - _EVENT_SET
        raise ValueError(f"unknown event(s) {sorted(unknown)}; allowed: {', '.join(EVENT_PRIORITY)}")
    for name in EVENT_PRIORITY:
        if flags.get(name, False):
            return name
    return None


def gap_penalty(gap: float, params: Mapping[str, Any] = DEFAULT_REWARD_PARAMS) -> float:
    """-λ_gap tanh(1 / (|d| + ε)) if d < d_safe else 0, for one gap d (m; ``inf`` = no vehicle)."""
    if not gap < params["gap_threshold"]:
        return 0.0
    return -params["gap_gain"] * math.tanh(1.0 / (abs(gap) + params["gap_eps"]))


def reward_components(progress: float, a_lk: float, a_lk_prev: float, gap_ahead: float,
                      gap_behind: float, event: str | None,
                      params: Mapping[str, Any] = DEFAULT_REWARD_PARAMS) -> dict[str, float]:
    """The unweighted reward components r_k of one step.

    :param progress: p_t - p_(t-1), the ego's longitudinal (x) progress this step (m)
    :param a_lk: the applied (clipped) longitudinal acceleration a_lk(t) (m/s²)
    :param a_lk_prev: a_lk(t-1) (m/s²; 0 at the first step)
    :param gap_ahead: bumper-to-bumper gap to the nearest same-lane vehicle ahead (m, inf if none)
    :param gap_behind: the same behind (m, inf if none)
    :param event: the step's event (see :func:`select_event`) or None
    :param params: constants, as :data:`DEFAULT_REWARD_PARAMS`
    :returns: dict component name -> value, keys :data:`COMPONENTS`
    """
    if event is not None and event not in EVENT_PRIORITY:
        raise ValueError(f"unknown event {event!r}; allowed: {', '.join(EVENT_PRIORITY)} or None")
    return {
        "step": -float(params["step_cost"]),
        "progress": float(params["progress_gain"]) * float(progress),
        "comfort": -float(params["jerk_gain"]) * abs(float(a_lk) - float(a_lk_prev)),
        "gap": gap_penalty(gap_ahead, params) + gap_penalty(gap_behind, params),
        "event": float(params["events"][event]) if event is not None else 0.0,
    }


def total_reward(components: Mapping[str, float], weights: Mapping[str, float] = DEFAULT_WEIGHTS) -> float:
    """R_t = Σ_k w_k r_k.

    :param components: r_k by name (:func:`reward_components`)
    :param weights: w_k by name; every component needs a weight
    """
    return float(sum(weights[name] * value for name, value in components.items()))
