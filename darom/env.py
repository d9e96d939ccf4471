"""``darom/OnRampMerge-v0``: the paper's highway on-ramp merge as a Gymnasium env (SUMO via libsumo).

The ego enters the ramp after a warm-up, drives onto the acceleration lane
(merge-section lane 0, dead end at x = 383 m) and must merge left into the
mainline and reach the end of the downstream edge (x = 629 m).

* Observation s_t: Box (31, 3) float32, see :mod:`darom.scenario.observation`
  (row 0 ego [x, y, v]; rows 1..30 nearest vehicles within 50 m as [dx, dy, dv],
  ordered by relative lane then dx; zero padding). Built from one context
  subscription (radius + 1 m, filtered exactly) around the ego.
* Action a_t = [a_lk, a_lc] in Box([-5, -5], [5, 5]); values outside are clipped,
  NaN/inf or a wrong shape raise ``ValueError``. a_lk: the ego's speed is set to
  clip(v + a_lk·Δt, 0, 32) each step (exact under speedMode 32); a_lc is decoded
  by :func:`darom.spec.decode_lane_change` (LEFT = +1 lane) into
  ``changeLane(ego, lane ± 1, 0.1)``, ignored on the ramp, beyond the edge's
  lanes, and back into the acceleration lane once merged (still penalised).
* Reward: :mod:`darom.scenario.reward`; components in ``info["rewards"]``. The lane-change
  event charges the agent's own command: the executed one, or the one a filter announced
  with :meth:`OnRampMergeEnv.propose_lane_change` (``info["lane_change_charged"]``).
* Events: collision (ego in ``getCollidingVehiclesIDList``), goal (ego arrived),
  emergency stop (the ego's speed fell by more than ego_max_accel·Δt + tolerance
  in one step, as when it hits the dead end; does not terminate), first merge
  ("merged" = on the merge section in a lane other than 0, or beyond).
* terminated on success or collision; truncated at ``episode_limit_s`` of
  simulated time (warm-up included) -> outcome "no_merge".
* Seeding: ``reset(seed=s)`` seeds the env's numpy Generator, which draws SUMO's
  ``--seed`` and every driver profile; reset without a seed continues that stream.
* One libsumo per process: a second live env raises ``RuntimeError``; use one
  process per env (stable_baselines3 ``SubprocVecEnv``).
When the ego leaves the simulation (collision with ``remove``, or arrival) the
final observation's ego row is its kinematic prediction [x + v·Δt, y, v] and the
neighbour rows are those of the previous step.
"""
from __future__ import annotations

import math
import os
import shutil
import tempfile
import weakref
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from darom._sumo import require_libsumo, sumo_binary
from darom.scenario import demand as dm
from darom.scenario.config import default_config as _default_config, merge_config
from darom.scenario.network import DOWNSTREAM_EDGE, MERGE_EDGE, MERGE_END_JUNCTION, RAMP_EDGE, net_file
from darom.scenario.observation import linear_predictor as _linear_predictor, observe_states, same_lane_gaps
from darom.scenario.reward import reward_components, select_event, total_reward
from darom.spec import (
    ACTION_HIGH, ACTION_LOW, DT, EGO_ROW, KEEP, MERGE_START_X, N_NEIGHBOURS, OBS_SHAPE, decode_lane_change,
    merge_lane_of,
)
from darom.utils import atomic_write_text

EGO = dm.EGO_ID
_LS = require_libsumo()
_VAR_POSITION, _VAR_SPEED = _LS.VAR_POSITION, _LS.VAR_SPEED
_CONTEXT_MARGIN = 1.0  # m added to the subscription radius (SUMO's set is a superset); exact radius in numpy
_MERGE_END_PREFIX = f":{MERGE_END_JUNCTION}_"
_INSERT_GRACE_S = 60.0  # s after the warm-up within which the ego must have been inserted
_LOW, _HIGH = tuple(float(v) for v in ACTION_LOW), tuple(float(v) for v in ACTION_HIGH)


class OnRampMergeEnv(gym.Env):
    """The DAROM on-ramp merging environment.

    :param difficulty: "easy", "medium" or "hard" (mainline demand of the paper's table)
    :param config: overrides of :meth:`default_config`
    :param render_mode: None or "rgb_array"
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(round(1 / DT))}
    undelayed_rows: tuple[int, ...] = (EGO_ROW,)
    _live: ClassVar[weakref.ref | None] = None
    _live_pid: ClassVar[int] = -1

    @staticmethod
    def default_config() -> dict[str, Any]:
        """The default configuration (see :mod:`darom.scenario.config` for units)."""
        return _default_config()

    def __init__(self, difficulty: str = "hard", config: dict[str, Any] | None = None,
                 render_mode: str | None = None) -> None:
        if difficulty not in dm.DIFFICULTIES:
            raise ValueError(f"unknown difficulty {difficulty!r}; allowed: {', '.join(dm.DIFFICULTIES)}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unknown render_mode {render_mode!r}; allowed: None, 'rgb_array'")
        self.config = cfg = merge_config(config)
        self.difficulty = difficulty
        self.render_mode = render_mode
        self._ls = require_libsumo()
        self._sumo = {"started": False}  # shared with the finalizer: close libsumo only if we started it
        self._closed = True  # until the libsumo claim below succeeds
        data = dm.load_demand_data(cfg["data_file"])
        self.lane_vph = [float(v) for v in (cfg["demand_vph"] or dm.lane_demand(difficulty, data))]
        route = dm.route_xml(self.lane_vph, cfg["warmup_s"], depart_speed=cfg["depart_speed"],
                             ego_depart_speed=cfg["ego_depart_speed"], ego_max_speed=cfg["ego_max_speed"],
                             ego_accel=cfg["ego_max_accel"])
        self._flow_profile = dm.flow_profiles(cfg["profile_lanes"], dm.driver_profiles(data))
        self.net_file = str(net_file())
        self._claim_libsumo()  # after every check, so a bad argument never holds the claim
        self._closed = False
        self._tmpdir = tempfile.mkdtemp(prefix="darom-env-")
        self._finalizer = weakref.finalize(self, OnRampMergeEnv._release, self._ls, self._tmpdir, self._sumo)
        self.route_file = os.path.join(self._tmpdir, "onramp.rou.xml")
        atomic_write_text(self.route_file, route)
        self.observation_space = gym.spaces.Box(-1e3, 1e3, shape=OBS_SHAPE, dtype=np.float32)
        self.action_space = gym.spaces.Box(ACTION_LOW.copy(), ACTION_HIGH.copy(), dtype=np.float32)
        self._renderer = None
        self._obs = np.zeros(OBS_SHAPE, dtype=np.float32)
        self._done = True
        self._proposed_command: int | None = None  # see propose_lane_change
        self.sumo_seed: int | None = None

    # ------------------------------------------------------------------ libsumo ownership
    def _claim_libsumo(self) -> None:
        cls = OnRampMergeEnv
        other = cls._live() if cls._live is not None else None
        if other is not None and cls._live_pid == os.getpid() and not other._closed:
            raise RuntimeError(
                "another OnRampMergeEnv is live in this process: libsumo runs one simulation per process. "
                "close() it first, or run several environments in worker processes "
                "(stable_baselines3.common.vec_env.SubprocVecEnv)")
        cls._live, cls._live_pid = weakref.ref(self), os.getpid()

    @staticmethod
    def _release(ls: Any, tmpdir: str, sumo: dict[str, bool]) -> None:
        try:
            if sumo["started"] and ls.simulation.isLoaded():
                ls.close()
            sumo["started"] = False
        except Exception:  # pragma: no cover - best effort at interpreter exit
            pass
        shutil.rmtree(tmpdir, ignore_errors=True)

    def close(self) -> None:
        """Close SUMO and free this process's libsumo for another env (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._finalizer()
        if OnRampMergeEnv._live is not None and OnRampMergeEnv._live() is self:
            OnRampMergeEnv._live = None

    # ------------------------------------------------------------------ SUMO set-up
    def sumo_args(self, seed: int) -> list[str]:
        """SUMO command-line options (binary excluded) of an episode with SUMO seed ``seed``."""
        return [
            "--net-file", self.net_file, "--route-files", self.route_file,
            "--step-length", str(DT), "--seed", str(int(seed)),
            "--collision.check-junctions", "true", "--collision.action", self.config["collision_action"],
            "--time-to-teleport", "-1", "--no-step-log", "true", "--no-warnings", "true",
            "--duration-log.disable", "true", "--xml-validation", "never",
            *self.config["sumo_options"],
        ]

    def _apply_profiles(self, departed: tuple[str, ...]) -> None:
        """Sample and set the driver profile of every vehicle that departed this step."""
        ls, rng = self._ls, self.np_random
        for vid in departed:
            profile = self._flow_profile.get(vid.split(".", 1)[0])
            if profile is None:
                continue
            tau, max_speed = profile.sample(rng)
            ls.vehicle.setTau(vid, tau)
            ls.vehicle.setMaxSpeed(vid, max_speed)
            if profile.speed_mode is not None:
                ls.vehicle.setSpeedMode(vid, profile.speed_mode)

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode: (re)load SUMO, run the warm-up, insert the ego.

        :param seed: fixes the episode (SUMO seed and driver profiles)
        :param options: unused
        """
        if self._closed:
            raise RuntimeError("this OnRampMergeEnv is closed; create a new one")
        super().reset(seed=seed)
        ls = self._ls
        self.sumo_seed = int(self.np_random.integers(0, 2**31 - 1))
        args = self.sumo_args(self.sumo_seed)
        if self._sumo["started"]:
            ls.simulation.load(args)
        else:
            if ls.simulation.isLoaded():  # left over by other code or an env that was never closed
                ls.close()
            ls.start([sumo_binary("sumo"), *args])
            self._sumo["started"] = True
        deadline = self.config["warmup_s"] + _INSERT_GRACE_S
        while True:
            ls.simulationStep()
            departed = ls.simulation.getDepartedIDList()
            self._apply_profiles(departed)
            if EGO in departed:
                break
            if ls.simulation.getTime() > deadline:
                raise RuntimeError(f"the ego could not be inserted within {deadline} s")
        ls.vehicle.setSpeedMode(EGO, 32)
        ls.vehicle.setLaneChangeMode(EGO, 0)
        radius = float(self.config["obs_radius"])
        ls.vehicle.subscribeContext(EGO, ls.CMD_GET_VEHICLE_VARIABLE, radius + _CONTEXT_MARGIN,
                                    [ls.VAR_POSITION, ls.VAR_SPEED])
        self._merged = False
        self._a_prev = 0.0
        self._steps = 0
        self._done = False
        self._time = ls.simulation.getTime()
        observed = self._observe()
        if observed is None:
            raise RuntimeError("the ego is missing right after its insertion")
        obs, self._rel, self._ego = observed
        self._obs = obs
        self._road, self._lane_index = ls.vehicle.getRoadID(EGO), ls.vehicle.getLaneIndex(EGO)
        info = {"speed": float(self._ego[2]), "lane": self._lane_label(), "merged": False,
                "time": self._time, "x": float(self._ego[0]), "sumo_seed": self.sumo_seed}
        return obs.copy(), info

    def _observe(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(s_t, all neighbours [dx, dy, dv] within the radius, ego [x, y, v] in float64)
        from the context subscription, or None when the ego is gone."""
        res = self._ls.vehicle.getContextSubscriptionResults(EGO)
        ego = res.pop(EGO, None) if res else None
        if ego is None:
            return None
        pos, speed = _VAR_POSITION, _VAR_SPEED
        states = np.array([v[pos] + (v[speed],) for v in res.values()], dtype=np.float64).reshape(-1, 3)
        ego_row = np.array(ego[pos] + (ego[speed],), dtype=np.float64)
        obs, rel = observe_states(ego_row, states, self.config["obs_radius"], N_NEIGHBOURS)
        return obs, rel, ego_row

    def _check_action(self, action: Any) -> tuple[float, float]:
        """(a_lk, a_lc) clipped to the action box; ValueError for a wrong shape or NaN/inf."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,):
            raise ValueError(f"action must have shape (2,) = [a_lk, a_lc], got shape {a.shape}")
        a_lk, a_lc = float(a[0]), float(a[1])
        if not (math.isfinite(a_lk) and math.isfinite(a_lc)):
            raise ValueError(f"action must be finite, got {[a_lk, a_lc]}; allowed range [-5, 5] per entry")
        return min(max(a_lk, _LOW[0]), _HIGH[0]), min(max(a_lc, _LOW[1]), _HIGH[1])

    def _lane_target(self, command: int) -> int | None:
        """SUMO lane index to change to for a LEFT/RIGHT command, or None if not possible."""
        if self._road == MERGE_EDGE:
            lo, hi = (1 if self._merged else 0), 5
        elif self._road == DOWNSTREAM_EDGE:
            lo, hi = 0, 4
        else:
            return None
        target = self._lane_index + command
        return target if lo <= target <= hi else None

    def _lane_label(self) -> int:
        """The ego's lane in merge-section numbering (0 = acceleration lane, -1 = ramp)."""
        if self._road == MERGE_EDGE:
            return self._lane_index
        if self._road == DOWNSTREAM_EDGE:
            return self._lane_index + 1
        if self._road == RAMP_EDGE or self._obs[EGO_ROW, 0] < MERGE_START_X:
            return -1
        return merge_lane_of(float(self._obs[EGO_ROW, 1]))

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply a_t for one Δt = 0.1 s step; see the module docstring."""
        if self._done:
            raise RuntimeError("episode is over (or reset() was never called); call reset()")
        a_lk, a_lc = self._check_action(action)
        ls, cfg = self._ls, self.config
        a_lk = min(max(a_lk, -cfg["ego_max_accel"]), cfg["ego_max_accel"])
        command = decode_lane_change(a_lc)
        charged = command if self._proposed_command is None else self._proposed_command
        self._proposed_command = None
        x_prev, y_prev, v_prev = (float(c) for c in self._ego)
        v_cmd = min(max(v_prev + a_lk * DT, 0.0), float(cfg["ego_max_speed"]))
        ls.vehicle.setSpeed(EGO, v_cmd)
        if command != KEEP:
            target = self._lane_target(command)
            if target is not None:
                ls.vehicle.changeLane(EGO, target, cfg["lane_change_duration"])
        ls.simulationStep()
        self._steps += 1
        self._time = ls.simulation.getTime()
        self._apply_profiles(ls.simulation.getDepartedIDList())
        collided = EGO in ls.simulation.getCollidingVehiclesIDList()
        arrived = EGO in ls.simulation.getArrivedIDList()
        observed = None if arrived else self._observe()
        emergency = False
        if observed is None:  # the ego left the simulation: predict its row, keep the neighbours
            ego = np.array([x_prev + v_cmd * DT, y_prev, v_cmd])
            obs, rel = self._obs.copy(), self._rel
            obs[EGO_ROW] = ego
        else:
            obs, rel, ego = observed
            self._road, self._lane_index = ls.vehicle.getRoadID(EGO), ls.vehicle.getLaneIndex(EGO)
            emergency = v_prev - ego[2] > cfg["ego_max_accel"] * DT + cfg["emergency_stop_tolerance"]
        first_merge = False
        if not self._merged and (arrived or (self._road == MERGE_EDGE and self._lane_index >= 1)
                                 or self._road == DOWNSTREAM_EDGE or self._road.startswith(_MERGE_END_PREFIX)):
            self._merged = first_merge = True
        terminated = collided or arrived
        truncated = (not terminated) and self._time >= cfg["episode_limit_s"] - 1e-6
        event = select_event({"collision": collided, "goal": arrived and not collided,
                              "emergency_stop": emergency, "merge": first_merge,
                              "timeout": truncated, "lane_change": charged != KEEP})
        x_new, v_new = float(ego[0]), float(ego[2])
        gap_ahead, gap_behind = same_lane_gaps(rel)
        comps = reward_components(x_new - x_prev, a_lk, self._a_prev, gap_ahead, gap_behind, event,
                                  cfg["reward"])
        reward = total_reward(comps, cfg["reward_weights"])
        self._a_prev = a_lk
        self._obs, self._rel, self._ego = obs, rel, ego
        info: dict[str, Any] = {
            "rewards": comps, "event": event, "speed": v_new, "acceleration": (v_new - v_prev) / DT,
            "lane": self._lane_label(), "merged": self._merged, "time": self._time, "x": x_new,
            "lane_change": command, "lane_change_charged": charged, "a_lk": a_lk,
        }
        if terminated or truncated:
            self._done = True
            info["outcome"] = "collision" if collided else ("success" if arrived else "no_merge")
        return obs.copy(), reward, bool(terminated), bool(truncated), info

    def propose_lane_change(self, command: int) -> None:
        """The agent's own lane-change command for the next :meth:`step`, when a filter executes another.

        The lane-change event (-5) of that step then charges this proposed command rather than
        the executed one: the paper's reward r(x_t, a_t) is that of the agent's action a_t, so a
        command that the safety controller cancels is charged as one it lets through (README
        "Deviations"). Used by :class:`darom.safety.SafetyWrapper`; applies to one step only.

        :param command: -1 right, 0 keep, +1 left (:func:`darom.spec.decode_lane_change`)
        """
        if command not in (-1, 0, 1):
            raise ValueError(f"lane-change command must be -1, 0 or +1, got {command!r}")
        self._proposed_command = int(command)

    # ------------------------------------------------------------------ delay layer and rendering
    def linear_predictor(self, o: np.ndarray, omega: int) -> np.ndarray:
        """ô_t: copy of o with neighbour rows' dx moved forward by dv·ω·Δt (padding rows untouched).

        :param o: an observation (31, 3) (or a batch (..., 31, 3))
        :param omega: ω_t, its age in steps
        """
        return _linear_predictor(o, omega, DT)

    def render(self) -> np.ndarray | None:
        """A top-down RGB frame (H, W, 3) uint8 of the road, the ego in red (render_mode "rgb_array")."""
        if self.render_mode != "rgb_array":
            return None
        from darom.render import RoadRenderer, vehicles_from_sumo

        if self._renderer is None:
            self._renderer = RoadRenderer(self.net_file, px_per_m=self.config["render_px_per_m"],
                                          lane_px=self.config["render_lane_px"])
        vehicles = vehicles_from_sumo(self._ls) if self._sumo["started"] else []
        return self._renderer.draw(vehicles, ego=self._obs[EGO_ROW, :2])
