"""How evaluation scores an episode, whatever reward the method trained on.

- :func:`darom_reward`: the paper's (DAROM) reward of a step from the
  unweighted components in ``info["rewards"]``, with the environment's
  default weights;
- :func:`jerk_stats`: the paper's jerk metric from ego speeds.
"""
from __future__ import annotations

from typing import Mapping

import numpy as np

from darom.scenario.reward import DEFAULT_WEIGHTS, total_reward
from darom.spec import DT


def darom_reward(components: Mapping[str, float]) -> float:
    """R_t = Σ_k w_k r_k with the DAROM (default) weights; 0 for an empty dict."""
    return total_reward(components, DEFAULT_WEIGHTS) if components else 0.0


def jerk_stats(speeds: np.ndarray, dt: float = DT) -> tuple[float, float]:
    """Mean signed and mean absolute jerk (m/s³) from ego speeds sampled every ``dt``:
    a_k = Δv/Δt, jerk_k = Δa/Δt. (nan, nan) for fewer than three samples."""
    v = np.asarray(speeds, dtype=float)
    if v.size < 3:
        return float("nan"), float("nan")
    jerk = np.diff(np.diff(v) / dt) / dt
    return float(jerk.mean()), float(np.abs(jerk).mean())
