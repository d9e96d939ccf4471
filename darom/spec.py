"""Constants of the paper's scenario and MDP shared by env, safety and MPC.

Units: metres, seconds, m/s, m/s². Coordinates are SUMO's: the road runs along
+x from x = 0 (start of the 5-lane upstream edge); y grows to the left. The
merge-section lane k (k = 0 is the dead-ending acceleration lane) has its
centre at y = k * LANE_WIDTH, so the mainline lane n of the paper (n = 1..5)
is at y = n * LANE_WIDTH, and the ramp lies below y = 0.

Observation (paper: state s, shape (N_ROWS, 3), float32)::

  row EGO_ROW = 0 : the ego [x, y, v] in the absolute frame (never delayed);
  rows 1..N_NEIGHBOURS : nearest vehicles within OBS_RADIUS as
                    [dx, dy, dv] = [x_i - x_ego, y_i - y_ego, v_i - v_ego],
                    positions being SUMO front-bumper positions; zero rows pad.

Bumper-to-bumper gap to a vehicle ahead is dx - VEHICLE_LENGTH, to one behind
-dx - VEHICLE_LENGTH.

Action a = [a_lk, a_lc] in Box([-5, -5], [5, 5]): a_lk the longitudinal
acceleration; a_lc split in thirds by :func:`decode_lane_change`.
"""
from __future__ import annotations

import numpy as np

DT: float = 0.1  # s, SUMO step length Δt
LANE_WIDTH: float = 3.2  # m
VEHICLE_LENGTH: float = 5.0  # m, every vehicle (vType default and ego)
N_MAINLINE_LANES: int = 5

UPSTREAM_LENGTH: float = 107.0  # m, 5 lanes
MERGE_LENGTH: float = 276.0  # m, 6 lanes, lane 0 = acceleration lane
DOWNSTREAM_LENGTH: float = 246.0  # m, 5 lanes
RAMP_LENGTH: float = 58.0  # m, 1 lane into merge lane 0
MERGE_START_X: float = UPSTREAM_LENGTH  # 107 m
MERGE_END_X: float = UPSTREAM_LENGTH + MERGE_LENGTH  # 383 m: acceleration lane dead end
ROAD_END_X: float = MERGE_END_X + DOWNSTREAM_LENGTH  # 629 m: goal
ACCEL_LANE_Y: float = 0.0  # m, centre of the acceleration lane

N_NEIGHBOURS: int = 30
N_ROWS: int = N_NEIGHBOURS + 1
OBS_SHAPE: tuple[int, int] = (N_ROWS, 3)
EGO_ROW: int = 0
COL_X, COL_Y, COL_V = 0, 1, 2  # ego row: x, y, v ; neighbour rows: dx, dy, dv
OBS_RADIUS: float = 50.0  # m

ACTION_LOW = np.array([-5.0, -5.0], dtype=np.float32)
ACTION_HIGH = np.array([5.0, 5.0], dtype=np.float32)
MAX_ACCEL: float = 5.0  # m/s², |a_lk| clip
MAX_BRAKE: float = 5.0  # m/s², |a_brake| of the safety controller
LANE_CHANGE_THRESHOLD: float = 5.0 / 3.0

KEEP, LEFT, RIGHT = 0, 1, -1


def decode_lane_change(a_lc: float) -> int:
    """Map a_lc to a lane-change command: RIGHT (-1) below -5/3, LEFT (+1) above 5/3, else KEEP (0)."""
    if a_lc > LANE_CHANGE_THRESHOLD:
        return LEFT
    if a_lc < -LANE_CHANGE_THRESHOLD:
        return RIGHT
    return KEEP


def encode_lane_change(command: int) -> float:
    """The a_lc value the policy-free controllers (safety, MPC) emit for a command: -5, 0 or +5."""
    return {LEFT: 5.0, KEEP: 0.0, RIGHT: -5.0}[int(command)]


def lane_offset(dy: np.ndarray | float) -> np.ndarray:
    """Relative lane of a neighbour from its lateral offset dy: round(dy / LANE_WIDTH)."""
    return np.rint(np.asarray(dy) / LANE_WIDTH).astype(int)


def merge_lane_of(y: float) -> int:
    """Merge-section lane index from an absolute y (0 = acceleration lane)."""
    return int(np.rint((y - ACCEL_LANE_Y) / LANE_WIDTH))
