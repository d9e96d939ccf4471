"""Physics-based safety controller (paper, "Physics-Based Safety Controller").

The controller intercepts the agent's action a_t = [a_lk, a_lc] before it is
executed and reads the received observation o_t (layout of
:mod:`darom.spec`: row 0 the ego [x, y, v] absolute, rows 1..30 [dx, dy, dv]
relative, all-zero rows padding) with its delay ω_t (steps):

1. Delay compensation (:func:`estimate_neighbours`, through the one
   implementation :func:`darom.delay.compensation.compensate_delay`, shared
   with the MPC and the Linear State Predictor): every neighbour's position is
   moved forward by dv·ω_t·Δt (the paper's rule: constant relative speed over
   the ω_t stale steps; the ego row is never delayed). The rows of o_t are
   relative to the ego as it was at t - ω_t; when that ego state is known
   (``ego_past``, which :class:`SafetyWrapper` keeps) the compensation's
   ego-motion option also accounts for the ego's own motion since then, above
   all its lane changes (added here: the paper is silent). The relative lane
   is ``spec.lane_offset(dy)``.
2. For a lane (relative offset 0 = current, +1 left, -1 right): the nearest
   vehicle ahead and the nearest behind among **all 30 rows**, with gap
   g = dx - VEHICLE_LENGTH ahead and g = -dx - VEHICLE_LENGTH behind (dx
   compensated) and closing speed v (ahead: v_ego - v_lead = -dv; behind:
   v_follower - v_ego = dv); d_stop = max(0, v)² / (2·brake); the side is
   unsafe if g < d_stop + g_min. A vehicle alongside (|dx| < VEHICLE_LENGTH)
   has g < 0 and is always unsafe. A vehicle is ahead if its compensated
   dx >= 0, except one in the ego's lane both when measured and now: it keeps
   the side it had in o_t, since within a lane the order cannot change
   without a collision (a follower predicted past the ego stays a follower
   with a negative gap: it vetoes lane changes and never brakes the ego; a
   leader predicted behind stays a leader: brake).
3. A lane-change command (``spec.decode_lane_change(a_lc)``) is cancelled
   (a_lc -> 0, keep) when the ego is before ``min_lane_change_x``; when the
   target is not a mainline lane (``check_road_edges``: merge-section index
   ``spec.merge_lane_of(y) + command`` outside 1..5, i.e. off the road or back
   into the acceleration lane, both of which the merge env ignores; decided
   here, the paper is silent); or when the target lane is unsafe ahead or
   behind.
4. While keeping the lane (commanded or after a cancellation), an unsafe gap
   ahead in the current lane sets a_lk = -brake. A vehicle closing from behind
   never causes braking: it only vetoes lane changes (the release brakes for it
   too, and reads only 5 rows: both not copied).

The report's ``overridden`` is True exactly when the executed action differs
from the proposed one (``braked`` is False when the agent already braked at
-brake or harder).
"""
from __future__ import annotations

from collections import deque
from dataclasses import asdict, dataclass
from math import isfinite
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from darom import spec
from darom.delay.compensation import compensate_delay


@dataclass(frozen=True)
class SafetyConfig:
    """Parameters of the safety controller.

    :param g_min: minimum desired gap g_min (m)
    :param brake: braking deceleration |a_brake| (m/s²), used in d_stop and as the fallback
    :param min_lane_change_x: no lane change while the ego's x is below this (m)
    :param dt: step length Δt (s) of the delay compensation
    :param compensate_delay: move neighbours forward by dv·ω·Δt before the checks
    :param ego_motion: when the ego's state at t - ω is known, compensate with the ego's
        actual motion since then (lane changes, speed changes), see :func:`estimate_neighbours`
    :param check_road_edges: cancel a lane change whose target is not a mainline lane (1..5)
    :param charge_proposed_lane_change: the env's lane-change penalty charges the agent's
        proposed command, also when the controller cancels it (the paper's r(x_t, a_t);
        docs/scenario.md); False charges the executed command (the release)
    """

    g_min: float = 10.0
    brake: float = spec.MAX_BRAKE
    min_lane_change_x: float = 150.0
    dt: float = spec.DT
    compensate_delay: bool = True
    ego_motion: bool = True
    check_road_edges: bool = True
    charge_proposed_lane_change: bool = True

    def __post_init__(self) -> None:
        for name, low, strict in (("g_min", 0.0, False), ("brake", 0.0, True), ("dt", 0.0, True)):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not isfinite(value) or \
                    (value <= low if strict else value < low):
                raise ValueError(f"SafetyConfig.{name} must be a finite number "
                                 f"{'>' if strict else '>='} {low}, got {value!r}")
        if not isinstance(self.min_lane_change_x, (int, float)) or not isfinite(self.min_lane_change_x):
            raise ValueError(f"SafetyConfig.min_lane_change_x must be a finite number, "
                             f"got {self.min_lane_change_x!r}")
        for name in ("compensate_delay", "ego_motion", "check_road_edges", "charge_proposed_lane_change"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"SafetyConfig.{name} must be True or False, got {getattr(self, name)!r}")


@dataclass
class SafetyReport:
    """What the controller decided for one step.

    :param overridden: the executed action differs from the proposed one
    :param cancelled_lane_change: a lane-change command was turned into keep
    :param braked: a_lk was replaced by -brake
    :param reason: why ("" when untouched); several reasons joined by "; "
    :param lane_change: the proposed command (-1 right, 0 keep, +1 left)
    :param gap_ahead: compensated gap to the current lane's leader (m), None without one
    :param closing_ahead: its closing speed v_ego - v_lead (m/s), None without one
    :param target_gap_ahead: gap to the target lane's leader (m), None without one or when keeping
    :param target_gap_behind: gap to the target lane's follower (m), None without one or when keeping
    """

    overridden: bool = False
    cancelled_lane_change: bool = False
    braked: bool = False
    reason: str = ""
    lane_change: int = spec.KEEP
    gap_ahead: float | None = None
    closing_ahead: float | None = None
    target_gap_ahead: float | None = None
    target_gap_behind: float | None = None

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly dict (for ``info["safety"]``)."""
        return asdict(self)


@dataclass(frozen=True)
class _Side:
    """Nearest vehicle on one side of one lane: gap (m), closing speed (m/s), verdict."""

    gap: float | None = None
    closing: float | None = None
    unsafe: bool = False


def _check_observation(o: np.ndarray) -> np.ndarray:
    o = np.asarray(o, dtype=np.float64)
    if o.shape != spec.OBS_SHAPE:
        if o.size == spec.N_ROWS * 3:
            o = o.reshape(spec.OBS_SHAPE)
        else:
            raise ValueError(f"observation o must have shape {spec.OBS_SHAPE} (or be its flat "
                             f"{spec.N_ROWS * 3} values), got shape {o.shape}")
    return o


# merge-section lane indices (spec.merge_lane_of) a lane change may target: mainline lanes 1..5
# (lane 0, the acceleration lane, is never a target: the ego leaves it and may not go back)
TARGET_LANES: tuple[int, int] = (1, spec.N_MAINLINE_LANES)


def estimate_neighbours(o: np.ndarray, omega: int, config: SafetyConfig,
                        ego_past: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    """The neighbours' estimated current state relative to the ego (delay compensation).

    :func:`darom.delay.compensation.compensate_delay`: the paper rule
    dx += dv·ω·Δt (``ego_past`` None or ``config.ego_motion`` False), or with the
    ego row of step t - ω (when the neighbour rows were measured) and
    ``ego_motion`` the ego-motion correction (offsets from the ego's actual
    current state; without it, every lane change of the ego leaves ω_t steps
    in which all lanes are misread). With ``compensate_delay`` False, o_t is
    taken as it is.

    :param o: received observation o_t, shape (31, 3)
    :param omega: ω_t in steps
    :param config: controller parameters
    :param ego_past: ego row [x, y, v] at step t - ω_t, or None
    :return: (valid, is_ahead, dx, dv, lane) over the 30 neighbour rows: valid = not
        padding; is_ahead as used by the checks (see module docstring); dx (m), dv (m/s)
        estimated now; lane the relative lane now (+1 left)
    """
    rows = o[1:]
    valid = np.any(rows != 0.0, axis=1)
    dx, lane_then = rows[:, spec.COL_X], spec.lane_offset(rows[:, spec.COL_Y])
    if config.compensate_delay:
        past = ego_past if _uses_ego_history(config, ego_past) else None
        est = compensate_delay(o, float(omega), config.dt, ego_past=past)[1:]
    else:
        est = rows
    dx_now, dv, lane = est[:, spec.COL_X], est[:, spec.COL_V], spec.lane_offset(est[:, spec.COL_Y])
    # a vehicle in the ego's lane then and now keeps its side (no overtaking within a lane)
    same_lane = (lane_then == 0) & (lane == 0)
    is_ahead = np.where(same_lane, dx >= 0.0, dx_now >= 0.0)
    return valid, is_ahead, dx_now, dv, lane


def _uses_ego_history(config: SafetyConfig, ego_past: np.ndarray | None) -> bool:
    """Whether :func:`estimate_neighbours` uses the ego's own motion since the measurement.

    :param config: controller parameters
    :param ego_past: ego row at t - ω, or None
    """
    return ego_past is not None and config.compensate_delay and config.ego_motion


def safety_filter(o: np.ndarray, omega: int, action: np.ndarray, config: SafetyConfig | None = None,
                  ego_past: np.ndarray | None = None) -> tuple[np.ndarray, SafetyReport]:
    """Apply the safety controller to the proposed action a_t.

    :param o: received observation o_t, shape (31, 3) (a flat 93-vector is reshaped)
    :param omega: its delay ω_t in steps (>= 0); 0 for an undelayed observation
    :param action: proposed a_t = [a_lk (m/s²), a_lc]
    :param config: parameters (default :class:`SafetyConfig`)
    :param ego_past: the ego row [x, y, v] at step t - ω_t, when o_t's neighbour rows were
        measured (see :func:`estimate_neighbours`); None = paper rule
    :return: (executed action as a new float32 array, report)
    :raises ValueError: bad shapes, negative or non-integer ω, non-finite action
    """
    cfg = config if config is not None else SafetyConfig()
    o = _check_observation(o)
    if isinstance(omega, bool) or not float(omega).is_integer() or omega < 0:
        raise ValueError(f"omega (ω) must be an integer number of steps >= 0, got {omega!r}")
    a = np.array(action, dtype=np.float32).reshape(-1)
    if a.shape != (2,) or not np.all(np.isfinite(a)):
        raise ValueError(f"action must be 2 finite values [a_lk, a_lc], got {action!r}")
    if ego_past is not None:
        ego_past = np.asarray(ego_past, dtype=np.float64).reshape(-1)
        if ego_past.shape != (3,) or not np.all(np.isfinite(ego_past)):
            raise ValueError(f"ego_past must be a finite ego row [x, y, v], got {ego_past!r}")

    ego_x, ego_y, _ = o[spec.EGO_ROW]
    valid, is_ahead, dx, dv, lane = estimate_neighbours(o, int(omega), cfg, ego_past)

    def side(target: int, ahead: bool) -> _Side:
        mask = valid & (lane == target) & (is_ahead if ahead else ~is_ahead)
        if not mask.any():
            return _Side()
        gaps = np.where(mask, (dx if ahead else -dx) - spec.VEHICLE_LENGTH, np.inf)
        i = int(np.argmin(gaps))
        gap, closing = float(gaps[i]), float(-dv[i] if ahead else dv[i])
        d_stop = max(0.0, closing) ** 2 / (2.0 * cfg.brake)
        return _Side(gap, closing, gap < d_stop + cfg.g_min)

    command = spec.decode_lane_change(float(a[1]))
    report = SafetyReport(lane_change=command)
    reasons: list[str] = []
    if command != spec.KEEP:
        lowest, highest = TARGET_LANES
        target_index = spec.merge_lane_of(float(ego_y)) + command
        front, back = side(command, True), side(command, False)
        report.target_gap_ahead, report.target_gap_behind = front.gap, back.gap
        if ego_x < cfg.min_lane_change_x:
            reasons.append(f"lane change before x = {cfg.min_lane_change_x:g} m")
        elif cfg.check_road_edges and not lowest <= target_index <= highest:
            reasons.append(f"no mainline lane {target_index} to change to")
        elif front.unsafe or back.unsafe:
            reasons.append("unsafe target lane " + " and ".join(
                name for name, s in (("ahead", front), ("behind", back)) if s.unsafe))
        if reasons:
            a[1] = spec.encode_lane_change(spec.KEEP)
            report.cancelled_lane_change = True
            command = spec.KEEP
    current = side(0, True)
    report.gap_ahead, report.closing_ahead = current.gap, current.closing
    if command == spec.KEEP and current.unsafe and a[0] > -cfg.brake:
        a[0] = -cfg.brake
        report.braked = True
        reasons.append("unsafe gap ahead")
    report.overridden = report.cancelled_lane_change or report.braked
    report.reason = "; ".join(reasons)
    return a, report


class SafetyWrapper(gym.Wrapper):
    """Run :func:`safety_filter` on every action before the inner environment executes it.

    Reads (o_t, ω_t) from the inner environment's ``last_received`` attribute
    when it has one (:class:`darom.delay.wrapper.RandomDelayWrapper`); for a
    plain merge environment it uses the last observation with ω_t = 0. It keeps
    the ego rows of the last Ω_max + 1 steps (the ego row is never delayed) to
    pass the ego state of step t - ω_t as ``ego_past``. Inside
    a delay wrapper's stack the executed (filtered) action is what enters the
    action buffer u_t. With ``charge_proposed_lane_change`` (default) it tells the
    merge env the agent's proposed lane-change command
    (:meth:`darom.scenario.env.OnRampMergeEnv.propose_lane_change`), so a cancelled command
    is charged the -5 lane-change penalty as without the controller. Every step sets ``info["safety_override"]`` (bool) and
    ``info["safety"]`` (:meth:`SafetyReport.as_dict`).

    :param env: the merge environment, or a delay wrapper around it
    :param config: controller parameters (default :class:`SafetyConfig`)
    """

    def __init__(self, env: gym.Env, config: SafetyConfig | None = None) -> None:
        super().__init__(env)
        self.config = config if config is not None else SafetyConfig()
        self._last_obs: np.ndarray | None = None
        self.last_report: SafetyReport | None = None
        try:
            horizon = int(env.get_wrapper_attr("max_delay")) + 1  # Ω_max + 1 ego rows
        except AttributeError:
            horizon = 1
        self._ego_rows: deque[np.ndarray] = deque(maxlen=horizon)  # ego row of steps t - horizon + 1 .. t

    def _received(self) -> tuple[np.ndarray, int]:
        """(o_t, ω_t): what the agent received with its last observation."""
        try:
            o, omega = self.env.get_wrapper_attr("last_received")
        except AttributeError:
            if self._last_obs is None:
                raise RuntimeError("SafetyWrapper.step called before reset") from None
            o, omega = self._last_obs, 0
        return np.asarray(o), int(omega)

    def _ego_past(self, omega: int) -> np.ndarray | None:
        """Ego row of step t - ω_t, or None when not recorded (then the paper's rule applies)."""
        return self._ego_rows[-1 - omega] if omega < len(self._ego_rows) else None

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        """Reset the inner environment and remember its observation.

        :param seed: seed of the inner environment
        :param options: passed on
        """
        obs, info = self.env.reset(seed=seed, options=options)
        self._last_obs = np.asarray(obs)
        self.last_report = None
        self._ego_rows.clear()
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        """Filter a_t, step the inner environment with the executed action.

        :param action: proposed a_t = [a_lk, a_lc]
        """
        o, omega = self._received()
        o = _check_observation(o)
        self._ego_rows.append(o[spec.EGO_ROW].copy())  # the ego at step t (never delayed)
        executed, report = safety_filter(o, omega, np.asarray(action), self.config,
                                         ego_past=self._ego_past(omega))
        propose = getattr(self.env.unwrapped, "propose_lane_change", None)
        if self.config.charge_proposed_lane_change and callable(propose):
            propose(report.lane_change)  # the env charges the agent's command, not the executed one
        obs, reward, terminated, truncated, info = self.env.step(executed)
        self._last_obs = np.asarray(obs)
        self.last_report = report
        info = dict(info)
        info["safety_override"] = report.overridden
        info["safety"] = report.as_dict()
        return obs, reward, terminated, truncated, info
