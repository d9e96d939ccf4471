"""Scripted policies for the merge env, with Stable-Baselines3's ``predict`` signature.

They read the undelayed observation s_t (31 x 3, see :mod:`darom.spec`) and
return a_t = [a_lk, a_lc]; a batch (n, 31, 3) gives (n, 2). Used in tests and
notebooks as reference behaviour:

* :class:`KeepLanePolicy`: track a speed, never change lane -> ends at the
  acceleration lane's dead end ("no_merge").
* :class:`GapMergePolicy`: track about 20 m/s, change left from the
  acceleration lane once the target gap is free (leader and follower in the
  left lane far enough given the closing speed), then keep the lane.
* :class:`CutInPolicy`: change left at once and keep cutting across the
  mainline at low speed, with no gap check (collides in dense traffic).
"""
from __future__ import annotations

from typing import Any

import numpy as np

from darom.spec import (
    COL_V, COL_X, COL_Y, EGO_ROW, LANE_WIDTH, MAX_ACCEL, MAX_BRAKE, MERGE_START_X, N_ROWS, VEHICLE_LENGTH,
    encode_lane_change, KEEP, LEFT,
)


def _as_batch(obs: Any) -> tuple[np.ndarray, bool]:
    o = np.asarray(obs, dtype=np.float64)
    if o.shape == (N_ROWS, 3) or o.shape == (N_ROWS * 3,):
        return o.reshape(1, N_ROWS, 3), False
    if o.ndim >= 2 and o.shape[-2:] == (N_ROWS, 3):
        return o.reshape(-1, N_ROWS, 3), True
    if o.ndim == 2 and o.shape[1] == N_ROWS * 3:
        return o.reshape(-1, N_ROWS, 3), True
    raise ValueError(f"observation shape {o.shape} is not ({N_ROWS}, 3), ({N_ROWS * 3},) or a batch of them")


def lane_rows(o: np.ndarray, offset: int) -> np.ndarray:
    """Real (non-padding) neighbour rows of one observation whose relative lane is ``offset``."""
    rows = o[1:]
    real = np.any(rows != 0, axis=1)
    return rows[real & (np.rint(rows[:, COL_Y] / LANE_WIDTH) == offset)]


class ScriptedPolicy:
    """Base class: subclasses implement :meth:`act` for one observation.

    :param target_speed: speed to track (m/s)
    :param gain: proportional gain of the speed tracking (1/s)
    """

    def __init__(self, target_speed: float = 20.0, gain: float = 1.0) -> None:
        if not target_speed >= 0:
            raise ValueError(f"target_speed must be >= 0 m/s, got {target_speed}")
        self.target_speed = float(target_speed)
        self.gain = float(gain)

    def track(self, o: np.ndarray) -> float:
        """a_lk: track the target speed, and follow a same-lane leader closer than 5 m + 1.5 s (m/s²).

        Following is a linear gap controller: 0.3 (gap - s*) + 0.8 dv, s* = 5 m + 1.5 s · v.
        """
        v = o[EGO_ROW, COL_V]
        a = self.gain * (self.target_speed - v)
        ahead = lane_rows(o, 0)
        ahead = ahead[ahead[:, COL_X] >= 0]
        if ahead.size:
            lead = ahead[np.argmin(ahead[:, COL_X])]
            gap = lead[COL_X] - VEHICLE_LENGTH
            desired = 5.0 + 1.5 * v
            if gap < desired:
                a = min(a, 0.3 * (gap - desired) + 0.8 * lead[COL_V])
        return float(np.clip(a, -MAX_BRAKE, MAX_ACCEL))

    def act(self, o: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        """SB3-style: (action (2,) or (n, 2) float32, None)."""
        batch, batched = _as_batch(observation)
        actions = np.stack([self.act(o) for o in batch]).astype(np.float32)
        return (actions if batched else actions[0]), None


class KeepLanePolicy(ScriptedPolicy):
    """Track ``target_speed`` and never change lane."""

    def act(self, o: np.ndarray) -> np.ndarray:
        return np.array([self.track(o), encode_lane_change(KEEP)])


class GapMergePolicy(ScriptedPolicy):
    """Track ``target_speed``; merge left from the acceleration lane when the gap is free.

    :param target_speed: speed to track (m/s)
    :param min_x: no lane change before this ego x (m)
    :param front_gap: least bumper gap to the target-lane leader (m), plus its closing speed's stopping distance
    :param rear_gap: least bumper gap to the target-lane follower (m), plus ``rear_time`` s of its closing speed
    :param rear_time: time headway on the follower's closing speed (s)
    """

    def __init__(self, target_speed: float = 20.0, min_x: float = MERGE_START_X + 10.0, front_gap: float = 8.0,
                 rear_gap: float = 8.0, rear_time: float = 2.0, gain: float = 1.0) -> None:
        super().__init__(target_speed, gain)
        self.min_x, self.front_gap, self.rear_gap, self.rear_time = min_x, front_gap, rear_gap, rear_time

    def gap_free(self, o: np.ndarray) -> bool:
        """Whether the left lane has room for the ego now."""
        for dx, _, dv in lane_rows(o, LEFT):
            if dx >= 0:  # leader: ego must not run into it
                if dx - VEHICLE_LENGTH < self.front_gap + max(0.0, -dv) ** 2 / (2 * MAX_BRAKE):
                    return False
            elif -dx - VEHICLE_LENGTH < self.rear_gap + self.rear_time * max(0.0, dv):
                return False
        return True

    def act(self, o: np.ndarray) -> np.ndarray:
        x, y = o[EGO_ROW, COL_X], o[EGO_ROW, COL_Y]
        in_accel_lane = abs(y) < LANE_WIDTH / 2 and x >= MERGE_START_X
        command = LEFT if in_accel_lane and x >= self.min_x and self.gap_free(o) else KEEP
        return np.array([self.track(o), encode_lane_change(command)])


class CutInPolicy(ScriptedPolicy):
    """Cut left across the mainline at once, at low speed, without looking.

    :param target_speed: speed to hold (m/s; low, so mainline traffic runs into the ego)
    :param lanes: how many lanes to cross from the acceleration lane
    """

    def __init__(self, target_speed: float = 10.0, lanes: int = 3, gain: float = 1.0) -> None:
        super().__init__(target_speed, gain)
        self.lanes = int(lanes)

    def act(self, o: np.ndarray) -> np.ndarray:
        x, y, v = o[EGO_ROW]
        a = float(np.clip(self.gain * (self.target_speed - v), -MAX_ACCEL, MAX_ACCEL))
        command = LEFT if x >= MERGE_START_X and y < (self.lanes - 0.5) * LANE_WIDTH else KEEP
        return np.array([a, encode_lane_change(command)])
