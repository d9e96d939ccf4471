"""``darom/OnRampMerge-v0``: the paper's highway on-ramp merge as a Gymnasium env (SUMO via libsumo or TraCI).

The ego enters the ramp after a warm-up (10 s on the paper's road), drives onto the acceleration lane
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
  in one step, as when it hits the dead end; ends the episode as "no_merge" when
  ``emergency_stop_terminates``, the release's rule), first merge
  ("merged" = on the merge section in a lane other than 0, or beyond).
* terminated on success, collision (or emergency stop, above); truncated when the ego
  has driven ``ego_time_limit_s`` (190 s) since its entry (the release's 200 s limit
  counted its 10 s warm-up) -> outcome "no_merge". Options beyond the paper (off by
  default; the learnability study of ``docs/steady_road_study.md`` uses them in training):
  ``timeout_terminates`` makes that limit terminal instead of truncated, and
  ``idle_limit_s`` > 0 ends the episode as a timeout (terminal, "no_merge",
  ``info["idle_end"]``) once the ego has stood still (v < 0.1 m/s) that long.
* Roads (config ``road``, :mod:`darom.scenario.config`): ``"paper"`` (default, the release's) replays
  10 s of traffic from an empty road at every reset and inserts the ego at t = 10 s; ``"steady"``
  (this package's extension) restores a saved warm state of a road after 120 s
  (:mod:`darom.scenario.warmstate`).
* Seeding: ``reset(seed=s)`` seeds the env's numpy Generator, which draws the SUMO seed
  (``"replay"``) or the warm-state bucket (``"restore"``), the settling time
  U{0, Δt, .., settle_max_s}, the seed of the driver profiles drawn until the ego is in, and every
  driver profile after that; reset without a seed continues that stream. ``info`` reports
  ``sumo_seed``, ``warm_bucket`` (None on a replayed road), ``settle_s`` and ``entry_time``.
  A SUMO fault while reset() sets up the road starts a fresh SUMO and sets up the same road again,
  up to ``RESET_ATTEMPTS`` times, then raises ``RuntimeError``.
* Backends (config ``backend``): ``libsumo``, ``traci`` or ``auto`` (:mod:`darom.scenario.session`);
  both give the same episode for a seed.
* SUMO faults: a SUMO error inside ``step`` (the TraCI process died, the ego was
  removed behind the env's back) ends the episode, truncated, with
  ``info["outcome"] = "sim_error"`` and the error in ``info["sim_error"]``; the
  next ``reset()`` starts a fresh SUMO.

When the ego leaves the simulation (collision with ``remove``, or arrival) the
final observation's ego row is its kinematic prediction [x + v·Δt, y, v] and the
neighbour rows are those of the previous step.
"""
from __future__ import annotations

import math
import os
import tempfile
import weakref
from typing import Any

import gymnasium as gym
import numpy as np

from darom._sumo import require_libsumo, require_traci, sumo_home
from darom.scenario import demand as dm, warmstate as ws
from darom.scenario.config import default_config as _default_config, merge_config, split_buckets
from darom.scenario.network import DOWNSTREAM_EDGE, MERGE_EDGE, MERGE_END_JUNCTION, RAMP_EDGE, net_file
from darom.scenario.observation import linear_predictor as _linear_predictor, observe_states, same_lane_gaps
from darom.scenario.reward import COMPONENTS, reward_components, select_event, total_reward
from darom.scenario.session import SIM_ERRORS, SumoSession
from darom.spec import (
    ACTION_HIGH, ACTION_LOW, DT, EGO_ROW, KEEP, MERGE_START_X, N_NEIGHBOURS, OBS_SHAPE, decode_lane_change,
    merge_lane_of,
)
from darom.utils import atomic_write_text

EGO = dm.EGO_ID
sumo_home()  # fail fast with the install hint when SUMO is missing
_TC = require_traci().constants  # the same values in libsumo
_VAR_POSITION, _VAR_SPEED = _TC.VAR_POSITION, _TC.VAR_SPEED
IDLE_SPEED = 0.1  # m/s: below it the ego counts as standing still (config idle_limit_s)
_CONTEXT_MARGIN = 1.0  # m added to the subscription radius (SUMO's set is a superset); exact radius in numpy
_MERGE_END_PREFIX = f":{MERGE_END_JUNCTION}_"
_INSERT_GRACE_S = 60.0  # s after vehicle.add within which the ego must have been inserted
RESET_ATTEMPTS = 3  # a SUMO fault while reset() sets up the road: this many fresh starts, then an error
_LOW, _HIGH = tuple(float(v) for v in ACTION_LOW), tuple(float(v) for v in ACTION_HIGH)


class OnRampMergeEnv(SumoSession, ws.WarmStates, gym.Env):
    """The DAROM on-ramp merging environment.

    :param difficulty: "easy", "medium" or "hard" (mainline demand of the paper's table)
    :param config: overrides of :meth:`default_config`
    :param render_mode: None or "rgb_array"
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(round(1 / DT))}
    undelayed_rows: tuple[int, ...] = (EGO_ROW,)

    @staticmethod
    def default_config() -> dict[str, Any]:
        """The default configuration (see :mod:`darom.scenario.config` for units)."""
        return _default_config()

    def __init__(self, difficulty: str = "hard", config: dict[str, Any] | None = None,
                 render_mode: str | None = None) -> None:
        dm.check_difficulty(difficulty)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unknown render_mode {render_mode!r}; allowed: None, 'rgb_array'")
        self.config = cfg = merge_config(config)
        self.difficulty = difficulty
        self.render_mode = render_mode
        self.backend = self._choose_backend(cfg["backend"])
        self._ls: Any = require_libsumo() if self.backend == "libsumo" else None  # or a TraCI connection
        # shared with the finalizer: close libsumo only if we started it; the TraCI connection and process
        self._sumo: dict[str, Any] = {"started": False, "backend": self.backend, "conn": None, "process": None}
        self._closed = True  # until the libsumo claim below succeeds
        data = dm.load_demand_data(cfg["data_file"])
        self.lane_vph = [float(v) for v in (cfg["demand_vph"] or dm.lane_demand(difficulty, data))]
        self._route_xml = route = dm.route_xml(self.lane_vph, None, depart_speed=cfg["depart_speed"],
                                               ego_max_speed=cfg["ego_max_speed"], ego_accel=cfg["ego_max_accel"])
        self._flow_profile = dm.flow_profiles(cfg["profile_lanes"], dm.driver_profiles(data))
        self.net_file = str(net_file())
        if self.backend == "libsumo":
            self._claim_libsumo()  # after every check, so a bad argument never holds the claim
        self._closed = False
        self._tmpdir = tempfile.mkdtemp(prefix="darom-env-")
        self._finalizer = weakref.finalize(self, SumoSession._release, self._tmpdir, self._sumo)
        self.route_file = os.path.join(self._tmpdir, "onramp.rou.xml")
        atomic_write_text(self.route_file, route)
        self.observation_space = gym.spaces.Box(-1e3, 1e3, shape=OBS_SHAPE, dtype=np.float32)
        self.action_space = gym.spaces.Box(ACTION_LOW.copy(), ACTION_HIGH.copy(), dtype=np.float32)
        self._renderer = None
        self._obs = np.zeros(OBS_SHAPE, dtype=np.float32)
        self._done = True
        self._proposed_command: int | None = None  # see propose_lane_change
        self.sumo_seed: int | None = None
        self.warm_bucket: int | None = None
        self.settle_s = 0.0
        self._warm_cache = ws.WarmStateCache(cfg["warm_state_dir"] or ws.default_cache_dir())

    # ------------------------------------------------------------------ gym API
    def _set_up_traffic(self, bucket: int | None, sumo_seed: int | None, settle_steps: int,
                        rng: np.random.Generator) -> None:
        """The road until the ego is in: replay ``warmup_s`` from an empty road with SUMO seed
        ``sumo_seed`` (bucket None), or restore ``bucket``'s warm state; then ``settle_steps`` more
        steps and the ego's insertion. Driver profiles until then come from ``rng``."""
        cfg = self.config
        if bucket is None:
            self._start_traffic(sumo_seed)
            steps = int(round(cfg["warmup_s"] / DT)) + settle_steps
        else:
            every = self._state_every_steps()
            self._bring_to_warm_state(bucket, settle_steps // every)  # the saved state nearest below
            steps = settle_steps % every  # seed-dependent settling: different seeds of a bucket differ
        ls = self._ls
        for _ in range(steps):
            self._traffic_step(rng)
        self._t_entry = ls.simulation.getTime()
        self._deadline = self._t_entry + cfg["ego_time_limit_s"]
        ls.vehicle.add(EGO, dm.EGO_ROUTE_ID, typeID=dm.EGO_TYPE, depart="now", departLane="0",
                       departSpeed=str(cfg["ego_depart_speed"]))
        deadline = self._t_entry + _INSERT_GRACE_S
        while EGO not in self._traffic_step(rng):
            if ls.simulation.getTime() > deadline:
                raise RuntimeError(f"the ego could not be inserted within {_INSERT_GRACE_S} s")

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode: (re)load SUMO, run the warm-up, insert the ego.

        :param seed: fixes the episode (SUMO seed and driver profiles)
        :param options: unused
        """
        if self._closed:
            raise RuntimeError("this OnRampMergeEnv is closed; create a new one")
        super().reset(seed=seed)
        cfg, rng = self.config, self.np_random
        replay = cfg["warm_start"] == "replay"
        if replay:  # the paper's road: this episode's own traffic from an empty road
            bucket, sumo_seed = None, int(rng.integers(0, 2**31 - 1))
        else:  # a saved warm state; evaluation episodes draw from buckets of their own
            bucket = split_buckets(cfg["warm_state_split"], cfg["warm_state_buckets"])[
                int(rng.integers(0, cfg["warm_state_buckets"]))]
        settle_steps = int(rng.integers(0, int(round(cfg["settle_max_s"] / DT)) + 1))
        traffic_seed = int(rng.integers(0, 2**63 - 1))  # driver profiles until the ego is in
        for attempt in range(1, RESET_ATTEMPTS + 1):
            try:
                self._set_up_traffic(bucket, sumo_seed if replay else None, settle_steps,
                                     np.random.default_rng(traffic_seed))
                break
            except SIM_ERRORS as exc:  # SUMO died or failed: a fresh one replays the same set-up
                self._sumo["dead"] = True
                if attempt == RESET_ATTEMPTS:
                    raise RuntimeError(f"SUMO failed in reset() {RESET_ATTEMPTS} times in a row (SUMO seed "
                                       f"{self.sumo_seed}, warm bucket {bucket}); last error: "
                                       f"{type(exc).__name__}: {' '.join(str(exc).split())}") from None
        ls = self._ls  # after the load: a TraCI backend may have started a fresh SUMO
        self.warm_bucket, self.settle_s = bucket, round(settle_steps * DT, 1)
        ls.vehicle.setSpeedMode(EGO, 32)
        ls.vehicle.setLaneChangeMode(EGO, 0)
        radius = float(self.config["obs_radius"])
        ls.vehicle.subscribeContext(EGO, _TC.CMD_GET_VEHICLE_VARIABLE, radius + _CONTEXT_MARGIN,
                                    [_VAR_POSITION, _VAR_SPEED])
        self._merged = False
        self._a_prev = 0.0
        self._idle_s = 0.0  # s the ego has stood still (idle_limit_s)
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
                "time": self._time, "x": float(self._ego[0]), "sumo_seed": self.sumo_seed,
                "warm_bucket": bucket, "settle_s": self.settle_s, "entry_time": self._t_entry}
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
        try:
            return self._step(a_lk, a_lc)
        except SIM_ERRORS as exc:
            return self._sim_error(exc)

    def _sim_error(self, exc: BaseException) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """End the episode after a SUMO fault (truncated, outcome "sim_error"); reset() starts a fresh SUMO."""
        self._done = True
        self._sumo["dead"] = True
        info: dict[str, Any] = {
            "rewards": {k: 0.0 for k in COMPONENTS}, "event": None, "speed": float(self._ego[2]),
            "acceleration": 0.0, "lane": self._lane_label(), "merged": self._merged, "time": self._time,
            "x": float(self._ego[0]), "lane_change": KEEP, "a_lk": 0.0, "outcome": "sim_error",
            "sim_error": f"{type(exc).__name__}: {' '.join(str(exc).split())}"}
        return self._obs.copy(), 0.0, False, True, info

    def _step(self, a_lk: float, a_lc: float) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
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
        self._apply_profiles(ls.simulation.getDepartedIDList(), self.np_random)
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
        x_new, v_new = float(ego[0]), float(ego[2])
        self._idle_s = self._idle_s + DT if v_new < IDLE_SPEED else 0.0
        idle_up = cfg["idle_limit_s"] > 0 and self._idle_s >= cfg["idle_limit_s"] - 1e-9
        terminated = collided or arrived or (emergency and cfg["emergency_stop_terminates"])
        timeout = (not terminated) and (self._time >= self._deadline - 1e-6 or idle_up)
        # the paper's time limit truncates (bootstrapped); timeout_terminates or the idle limit end it for good
        terminated = terminated or (timeout and (idle_up or cfg["timeout_terminates"]))
        truncated = timeout and not terminated
        event = select_event({"collision": collided, "goal": arrived and not collided,
                              "emergency_stop": emergency, "merge": first_merge,
                              "timeout": timeout, "lane_change": charged != KEEP})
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
        if collided:
            info["collision"] = self._collision_info()
        if terminated or truncated:
            self._done = True
            info["outcome"] = "collision" if collided else ("success" if arrived else "no_merge")
            info["idle_end"] = bool(timeout and idle_up)
        return obs.copy(), reward, bool(terminated), bool(truncated), info

    def _collision_info(self) -> dict[str, Any]:
        """Who hit whom in this step's ego collision (SUMO's ``simulation.getCollisions()``):
        ``ego_role`` ("collider": the ego ran into ``partner``; "victim": ``partner`` ran into the
        ego), ``partner``, ``ego_speed`` and ``partner_speed`` (m/s, at the collision), the SUMO
        collision ``type`` and ``lane``. Empty when SUMO lists none for the ego."""
        for c in self._ls.simulation.getCollisions():
            if EGO in (c.collider, c.victim):
                collider = c.collider == EGO
                return {"ego_role": "collider" if collider else "victim",
                        "partner": c.victim if collider else c.collider,
                        "ego_speed": float(c.colliderSpeed if collider else c.victimSpeed),
                        "partner_speed": float(c.victimSpeed if collider else c.colliderSpeed),
                        "type": str(c.type), "lane": str(c.lane)}
        return {}

    def propose_lane_change(self, command: int) -> None:
        """The agent's own lane-change command for the next :meth:`step`, when a filter executes another.

        The lane-change event (-5) of that step then charges this proposed command rather than
        the executed one: the paper's reward r(x_t, a_t) is that of the agent's action a_t, so a
        command that the safety controller cancels is charged as one it lets through
        (docs/scenario.md). Used by :class:`darom.agents.safety.SafetyWrapper`; applies to one step only.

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
        from darom.scenario.render import RoadRenderer, vehicles_from_sumo

        if self._renderer is None:
            self._renderer = RoadRenderer(self.net_file, px_per_m=self.config["render_px_per_m"],
                                          lane_px=self.config["render_lane_px"])
        vehicles = vehicles_from_sumo(self._ls) if self._sumo["started"] else []
        return self._renderer.draw(vehicles, ego=self._obs[EGO_ROW, :2])
