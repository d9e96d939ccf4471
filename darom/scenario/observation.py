"""The observation s_t of the merge MDP as pure functions of vehicle arrays.

s_t has shape (N_ROWS, 3) = (31, 3), float32 (see :mod:`darom.spec`):

* row 0: the ego [x, y, v] in the absolute frame (m, m, m/s);
* rows 1..30: the nearest surrounding vehicles whose front bumper lies within
  ``radius`` (Euclidean, inclusive) of the ego's front bumper, as
  [dx, dy, dv] = [x_i - x_ego, y_i - y_ego, v_i - v_ego]. The 30 rows are
  *chosen* by distance (nearest first, ties by input order) and then *ordered*
  by relative lane round(dy / 3.2) ascending (right lanes first), then dx
  ascending (rear to front); unused rows are zero.

The environment feeds these functions from one SUMO context subscription;
tests feed them hand-built arrays.
"""
from __future__ import annotations

import numpy as np

from darom.delay.compensation import compensate_delay
from darom.spec import (
    DT, EGO_ROW, LANE_WIDTH, N_NEIGHBOURS, N_ROWS, OBS_RADIUS, VEHICLE_LENGTH,
)


def neighbours_within(ego: np.ndarray, states: np.ndarray, radius: float = OBS_RADIUS
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Relative states of the vehicles within ``radius`` of the ego.

    :param ego: the ego [x, y, v] (m, m, m/s)
    :param states: (n, 3) rows [x, y, v] of the other vehicles (front bumper, m; m/s)
    :param radius: observation radius (m), inclusive
    :returns: (rel, dist2): rel (m, 3) rows [dx, dy, dv] in input order, dist2 (m,) squared distances (m²)
    """
    rel = states - ego
    dist2 = rel[:, 0] * rel[:, 0] + rel[:, 1] * rel[:, 1]
    keep = dist2 <= radius * radius
    if keep.all():
        return rel, dist2
    return rel[keep], dist2[keep]


def order_neighbours(rel: np.ndarray, dist2: np.ndarray, n_neighbours: int = N_NEIGHBOURS) -> np.ndarray:
    """Choose the ``n_neighbours`` nearest rows, then order them by (relative lane, dx).

    :param rel: (m, 3) rows [dx, dy, dv]
    :param dist2: (m,) (squared) distances of those rows, only their order matters
    :param n_neighbours: how many rows to keep (30 in the paper)
    :returns: (min(m, n_neighbours), 3) ordered rows
    """
    if rel.shape[0] > n_neighbours:
        nearest = np.argsort(dist2, kind="stable")[:n_neighbours]
        nearest.sort()  # back to input order so ties in the ordering below stay stable
        rel = rel[nearest]
    # one sort key: relative lane first, then dx (|dx| is far below the key's lane spacing)
    key = np.rint(rel[:, 1] * (1.0 / LANE_WIDTH)) * _LANE_KEY + rel[:, 0]
    return rel[key.argsort(kind="stable")]


_LANE_KEY = 1e6  # m; larger than any |dx| within an observation radius


def observe_states(ego: np.ndarray, states: np.ndarray, radius: float = OBS_RADIUS,
                   n_neighbours: int = N_NEIGHBOURS) -> tuple[np.ndarray, np.ndarray]:
    """The observation s_t and all neighbours within the radius, from state rows.

    :param ego: the ego [x, y, v] (m, m, m/s), float64
    :param states: (n, 3) float64 rows [x, y, v] of the other vehicles (ego excluded)
    :param radius: observation radius (m)
    :param n_neighbours: neighbour rows (30)
    :returns: (obs, rel): obs (n_neighbours + 1, 3) float32; rel (m, 3) float64 [dx, dy, dv]
        of *every* vehicle within the radius (for the gap penalty)
    """
    obs = np.zeros((n_neighbours + 1, 3), dtype=np.float32)
    obs[EGO_ROW] = ego
    if states.shape[0] == 0:
        return obs, states.reshape(0, 3)
    rel, dist2 = neighbours_within(ego, states, radius)
    rows = order_neighbours(rel, dist2, n_neighbours)
    obs[1:1 + rows.shape[0]] = rows
    return obs, rel


def build_observation(ego: np.ndarray, positions: np.ndarray, speeds: np.ndarray,
                      radius: float = OBS_RADIUS, n_neighbours: int = N_NEIGHBOURS
                      ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`observe_states` from separate positions and speeds.

    :param ego: the ego [x, y, v] (m, m, m/s)
    :param positions: (n, 2) front-bumper positions of the other vehicles (m), ego excluded
    :param speeds: (n,) their speeds (m/s)
    :param radius: observation radius (m)
    :param n_neighbours: neighbour rows (30)
    """
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    speeds = np.asarray(speeds, dtype=np.float64).reshape(-1)
    if positions.shape[0] != speeds.shape[0]:
        raise ValueError(f"positions ({positions.shape[0]} rows) and speeds ({speeds.shape[0]}) differ in length")
    states = np.column_stack((positions, speeds))
    return observe_states(np.asarray(ego, dtype=np.float64), states, radius, n_neighbours)


def same_lane_gaps(rel: np.ndarray, vehicle_length: float = VEHICLE_LENGTH) -> tuple[float, float]:
    """Bumper-to-bumper gaps d to the nearest same-lane vehicles ahead and behind.

    Same lane: round(dy / LANE_WIDTH) == 0. Ahead: dx >= 0, gap dx - L; behind:
    dx < 0, gap -dx - L (negative when the vehicles overlap).

    :param rel: (m, 3) rows [dx, dy, dv] (m, m, m/s)
    :param vehicle_length: L (m), the same for every vehicle
    :returns: (gap_ahead, gap_behind) in m, ``inf`` where there is no such vehicle
    """
    rel = np.asarray(rel, dtype=np.float64)
    if rel.shape[0] == 0:
        return float("inf"), float("inf")
    dx = rel[np.rint(rel[:, 1] / LANE_WIDTH) == 0, 0]
    ahead = dx[dx >= 0.0]
    behind = dx[dx < 0.0]
    gap_ahead = float(ahead.min()) - vehicle_length if ahead.size else float("inf")
    gap_behind = -float(behind.max()) - vehicle_length if behind.size else float("inf")
    return gap_ahead, gap_behind


def linear_predictor(o: np.ndarray, omega: int | float | np.ndarray, dt: float = DT) -> np.ndarray:
    """ô_t of the Linear State Predictor ablation: the paper rule x̂ = dx + dv · ω_t · Δt.

    The one implementation is :func:`darom.delay.compensation.compensate_delay` (without the
    ego-motion option: the view has no ego history); the ego row and padding rows are unchanged.

    :param o: observation(s) of shape (..., N_ROWS, 3)
    :param omega: ω_t, the observation's age in steps (>= 0), scalar or one per leading index
    :param dt: Δt (s)
    :returns: a corrected copy of ``o`` (same dtype)
    """
    return compensate_delay(o, omega, dt)
