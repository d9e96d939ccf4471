"""The paper's MPC baseline: a three-phase receding-horizon merging controller.

Phases, from the ego's longitudinal position x and the merge flag (ego lane
``spec.merge_lane_of(y) >= 1``):

1. **pre-merge** — not merged and ``x < merge_zone_start_x`` (150 m, where the
   safety controller starts allowing lane changes): keep the lane;
2. **merge zone** — not merged and ``x >= merge_zone_start_x``: candidate lane
   sequences are "never change" and "one LEFT change (+1 lane, into the
   mainline) at planning step m" for m in ``merge_steps``;
3. **post-merge** — merged: keep the lane.

Prediction. The ego follows the discrete kinematic model over N planning
steps of length τ = ``plan_dt``: v_{k+1} = clip(v_k + a_k τ, 0, v_max) and
x_{k+1} = x_k + (v_k + v_{k+1}) τ / 2, i.e. x_k + v_k τ + ½ a_k τ² while the
speed does not saturate (where it does, the acceleration saturates with it, so
braking never moves the ego backwards). Neighbours move at constant velocity
after the delay correction of :func:`darom.delay.compensation.compensate_delay`
(the ego row is current). The paper's rule is x̂ = dx + dv · ω_t · Δt with a
neighbour's speed v_ego + dv; but the rows of o_t are relative to the ego as
it was ω_t steps ago, so in the ω_t steps after the MPC's own lane change that
rule reads every neighbour one lane off (the target lane's leader looks like
one in the lane beside it). The controller therefore keeps its own ego rows of
the last Ω_max + 1 steps (one per ``predict`` call, which must be one per env
step) and, with ``ego_motion`` (default), passes the ego row of step t - ω_t
to the compensation, which then expresses each neighbour relative to the ego
now (lane, position and speed); ``ego_motion=False`` is the paper's rule.

Cost of one lane sequence (merge at step m, or none), over states k = 1..N::

    w_speed (v_k - v_ref)² + w_accel a_k² + w_jerk (a_k - a_{k-1})²
    + w_gap max(0, d_safe - g)²   leader gaps g in the ego's lane before step m and
                                  in the target lane from m on, follower gaps in
                                  the target lane from m on (m = 0: from the current
                                  state); d_safe = safe_gap + time_headway · speed
                                  of the rear vehicle of the pair
    + w_dead_end max(0, x_k - (dead_end_x - stop_margin))²   in lane 0, k <= m
    + w_saturation (requested speed v_k + a_k τ outside [0, v_max])²
    + merge_bonus (1 + urgency_gain u²) per planning interval in lane 0 (merge
      zone only; u in [0, 1] = how far the ego is through the merge zone)

so each interval spent in the mainline earns merge_bonus back, and staying in
the acceleration lane costs more the nearer the dead end. Target-lane vehicles
are split into leaders and followers by where they will be at step m relative
to the ego at constant speed (gap selection).

Each sequence's bounded problem (|a_k| <= a_bound) is solved by
``scipy.optimize.minimize(method="L-BFGS-B")`` with an analytic gradient,
warm-started from the previous solution shifted by Δt. Sequences are solved
earliest merge first; one whose lane-0 cost alone (a lower bound of its cost)
exceeds the best cost so far is skipped. The cheapest sequence's first
acceleration and lane-change command are applied as ``[a_lk, a_lc]``.

Choices and deviations: the paper says "a single merge-right"; in SUMO's frame
the mainline lies to the LEFT of the acceleration lane (+1 lane), so the MPC
emits LEFT. It plans at τ = 0.5 s over 5 s (N = 10), not at Δt, for speed.
v_ref = 30 m/s: the paper gives no reference speed; 30 m/s is near the
ego's 32 m/s cap (the network's speed limit is 60 m/s; see docs/roads.md). Gap, merge and dead-end weights
were set on hand-built states and checked on episodes whose seeds differ from
the evaluation seeds.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import minimize

from darom import spec
from darom.delay.compensation import compensate_delay
from darom.agents.mpc_config import MPCConfig
from darom.delay.layout import AugmentedLayout

PHASES: tuple[str, ...] = ("pre-merge", "merge-zone", "post-merge")


@dataclass
class Scene:
    """The MPC's reading of one observation o_t (delay-corrected).

    :param x0: ego x [m]; :param v0: ego speed [m/s]; :param lane: ego merge-section lane
    :param rel_x: compensated x̂ of each real neighbour relative to the ego now [m] (front bumper
        to front bumper)
    :param v: each neighbour's speed v0 + dv̂ [m/s]; :param rel_lane: lane_offset(dŷ), relative lane now
    :param phase: one of :data:`PHASES`; :param omega: ω_t [steps]
    """

    x0: float
    v0: float
    lane: int
    rel_x: np.ndarray
    v: np.ndarray
    rel_lane: np.ndarray
    phase: str
    omega: float


def perceive(o: np.ndarray, omega: float, config: MPCConfig, ego_past: np.ndarray | None = None) -> Scene:
    """Read o_t of shape (31, 3) with delay ω_t into a :class:`Scene`.

    :param o: the (possibly delayed) observation; row 0 the current ego [x, y, v]
    :param omega: ω_t in steps (0 for an undelayed observation)
    :param config: supplies the phase boundary and ``ego_motion``
    :param ego_past: the ego row [x, y, v] of step t - ω_t, when the neighbour rows were
        measured (used when ``config.ego_motion``); None = the paper's rule
    """
    o = np.asarray(o, dtype=np.float64)
    x0, y0, v0 = (float(c) for c in o[spec.EGO_ROW])
    omega = max(float(omega), 0.0) if np.isfinite(omega) else 0.0
    past = ego_past if config.ego_motion else None
    est = compensate_delay(o, omega, spec.DT, ego_past=past)[spec.EGO_ROW + 1:]
    rows = est[np.any(o[spec.EGO_ROW + 1:] != 0.0, axis=1)]
    lane = spec.merge_lane_of(y0)
    phase = "post-merge" if lane >= 1 else ("pre-merge" if x0 < config.merge_zone_start_x else "merge-zone")
    return Scene(x0, max(v0, 0.0), lane, rows[:, spec.COL_X], np.maximum(v0 + rows[:, spec.COL_V], 0.0),
                 spec.lane_offset(rows[:, spec.COL_Y]).reshape(-1), phase, omega)


class _SequenceCost:
    """Cost J(a) and gradient of one lane sequence (merge step m or None)."""

    def __init__(self, scene: Scene, cfg: MPCConfig, merge_step: int | None, a_prev: float) -> None:
        n, tau = cfg.horizon, cfg.plan_dt
        self.cfg, self.v0, self.a_prev, self.tau = cfg, scene.v0, a_prev, tau
        t = tau * np.arange(n + 1)
        pos = scene.rel_x[:, None] + scene.v[:, None] * t  # m, neighbour x(t_k) - ego x0
        steps = np.arange(n + 1)
        in_target = np.zeros(n + 1, dtype=bool) if merge_step is None else steps >= merge_step
        same = (scene.rel_lane == 0)[:, None] & ~in_target[None] & (steps >= 1)[None]
        target = (scene.rel_lane == 1)[:, None] & in_target[None]  # m = 0 includes the current state
        if merge_step is None:
            ahead_target = np.zeros(len(scene.rel_x), dtype=bool)
        else:  # gap selection: where each target-lane car is at the merge step vs the ego at v0
            ahead_target = pos[:, merge_step] - scene.v0 * t[merge_step] >= 0.0
        ahead_now = scene.rel_x >= 0.0
        lead = (same & ahead_now[:, None]) | (target & ahead_target[:, None])
        follow = target & ~ahead_target[:, None]
        is_lead = lead.any(1)
        keep = is_lead | follow.any(1)  # only the vehicles that enter the cost
        # safe-gap violation of row i at state k: max(c_ik + s_i X_k + h_i V_k, 0) [m]
        c_lead = cfg.safe_gap + spec.VEHICLE_LENGTH - pos
        c_follow = cfg.safe_gap + spec.VEHICLE_LENGTH + pos + cfg.time_headway * scene.v[:, None]
        c = np.where(lead, c_lead, np.where(follow, c_follow, -np.inf))
        self.c = c[keep]
        self.sign = np.where(is_lead, 1.0, -1.0)[keep]
        self.headway = np.where(is_lead, cfg.time_headway, 0.0)[keep]
        # in lane 0 at x_k for 1 <= k <= m: the ego reaches state m before it changes lane
        in_lane0 = (scene.lane == 0) & ((steps <= merge_step) if merge_step is not None else True)
        end_mask = in_lane0 & (steps >= 1)
        self.x_stop = np.where(end_mask, cfg.dead_end_x - cfg.stop_margin - scene.x0, np.inf)
        self.constant = 0.0
        if scene.phase == "merge-zone":
            span = cfg.dead_end_x - cfg.merge_zone_start_x
            u = min(max((scene.x0 - cfg.merge_zone_start_x) / span, 0.0), 1.0)
            lane0_steps = n if merge_step is None else merge_step  # intervals [t_k, t_k+1) in lane 0
            self.constant = cfg.merge_bonus * (1.0 + cfg.urgency_gain * u * u) * lane0_steps
        self.lower = np.tri(n, n, dtype=bool)  # [k, j]: j <= k
        self.jac_free = np.vstack(self._jacobians(np.ones(n, dtype=bool)))  # d[V; X]/da
        self.sign_col, self.headway_col = self.sign[:, None], self.headway[:, None]

    def _jacobians(self, free: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """dV/da and dX/da, (N+1, N): dv_{k+1}/da_j = τ when no step j..k saturates."""
        n, tau = len(free), self.tau
        zeros = np.concatenate(([0], np.cumsum(~free)))
        jv = np.zeros((n + 1, n))
        jv[1:] = tau * (self.lower & (zeros[1:, None] == zeros[None, :n]))
        jx = np.zeros((n + 1, n))
        jx[1:] = np.cumsum(0.5 * tau * (jv[:-1] + jv[1:]), axis=0)
        return jv, jx

    def rollout(self, a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray]:
        """Ego speeds V (N+1) [m/s], displacements X (N+1) from x0 [m], the unsaturated mask
        (None: no step saturates) and the requested speeds v_k + a_k τ (N) [m/s]."""
        cfg, tau, n = self.cfg, self.tau, len(a)
        v = np.empty(n + 1)
        v[0] = self.v0
        np.cumsum(a, out=v[1:])
        v[1:] = self.v0 + tau * v[1:]
        free = None
        if v[1:].min() < 0.0 or v[1:].max() > cfg.v_max:  # saturation: the sequential model
            free = np.ones(n, dtype=bool)
            for k, ak in enumerate(a.tolist()):
                nv = v[k] + ak * tau
                if nv < 0.0 or nv > cfg.v_max:  # at exactly 0 / v_max: one-sided (free) derivative
                    nv, free[k] = min(max(nv, 0.0), cfg.v_max), False
                v[k + 1] = nv
        x = np.zeros(n + 1)
        np.cumsum(v[:-1] + v[1:], out=x[1:])
        x[1:] *= 0.5 * tau
        return v, x, free, v[:-1] + tau * a

    def __call__(self, a: np.ndarray) -> tuple[float, np.ndarray]:
        """J(a) and dJ/da for accelerations a of shape (N,)."""
        cfg, n = self.cfg, len(a)
        v, x, free, requested = self.rollout(a)
        jac = self.jac_free if free is None else np.vstack(self._jacobians(free))
        gs = np.zeros(2 * n + 2)  # dJ/d[V; X]
        gv, gx = gs[:n + 1], gs[n + 1:]
        dv = v[1:] - cfg.v_ref
        da = np.empty(n)
        da[0] = a[0] - self.a_prev
        da[1:] = a[1:] - a[:-1]
        cost = self.constant + cfg.w_speed * dv @ dv + cfg.w_accel * a @ a + cfg.w_jerk * da @ da
        gv[1:] = 2.0 * cfg.w_speed * dv
        ga = 2.0 * cfg.w_jerk * da
        ga[:-1] -= ga[1:].copy()
        ga += 2.0 * cfg.w_accel * a
        if free is not None:  # requested speed outside [0, v_max]: w_saturation (excess)²
            excess = requested - np.clip(requested, 0.0, cfg.v_max)
            cost += cfg.w_saturation * excess @ excess
            ge = 2.0 * cfg.w_saturation * excess  # d/d requested_k; requested_k = v_k + τ a_k
            ga += self.tau * ge
            gv[:-1] += ge
        over = np.maximum(x - self.x_stop, 0.0)
        cost += cfg.w_dead_end * over @ over
        gx += 2.0 * cfg.w_dead_end * over
        if self.c.size:
            viol = np.maximum(self.c + self.sign_col * x + self.headway_col * v, 0.0)
            cost += cfg.w_gap * float(np.vdot(viol, viol))
            gx += 2.0 * cfg.w_gap * (self.sign @ viol)
            gv += 2.0 * cfg.w_gap * (self.headway @ viol)
        return float(cost), ga + jac.T @ gs


@dataclass
class MPCPlan:
    """One decision: the chosen sequence, its plan, and every candidate's optimal cost.

    :param action: [a_lk, a_lc] as emitted; :param merge_step: chosen m, or None (no change)
    :param accelerations: the chosen a_0..a_{N-1} [m/s²]
    :param ego_v: predicted speeds [m/s]; :param ego_x: predicted absolute x [m]
    :param costs: optimal cost per candidate (key None = no change)
    :param scene: the delay-corrected reading of o_t
    """

    action: np.ndarray
    merge_step: int | None
    accelerations: np.ndarray
    ego_v: np.ndarray
    ego_x: np.ndarray
    costs: dict[int | None, float]
    scene: Scene


@dataclass
class _WarmStart:
    """Per-vehicle memory: shifted previous solutions per sequence, last a_lk, last ego x, and
    the ego rows of the last Ω_max + 1 steps (newest last) for the delay compensation."""

    solutions: dict[int | None, np.ndarray] = field(default_factory=dict)
    a_prev: float = 0.0
    last_x: float | None = None
    ego_rows: deque[np.ndarray] = field(default_factory=lambda: deque(maxlen=21))  # Ω_max + 1

    def ego_past(self, omega: float) -> np.ndarray | None:
        """Ego row of step t - ω_t (the current row was appended last), None when not recorded."""
        k = int(round(omega))
        return self.ego_rows[-1 - k] if 0 <= k < len(self.ego_rows) else None


class MPCController:
    """SB3-style ``predict`` around the three-phase MPC.

    :param config: an :class:`MPCConfig`, a dict of overrides, or None for the defaults
    :param max_delay: Ω_max of the delay layer whose ``"delay"`` view x_t = (o_t, ω_t) it reads
    """

    def __init__(self, config: MPCConfig | dict[str, Any] | None = None, max_delay: int = 20) -> None:
        self.config = MPCConfig.from_any(config)
        self.layout = AugmentedLayout(obs_shape=spec.OBS_SHAPE, action_dim=2,
                                      max_delay=int(max_delay), view="delay")
        self._memory: list[_WarmStart] = []
        self.last_plans: list[MPCPlan] = []

    def reset(self) -> None:
        """Forget every warm start and ego history (as at an episode start)."""
        self._memory = []

    def _new_memory(self) -> _WarmStart:
        """Empty memory for one vehicle, keeping the ego rows of the last Ω_max + 1 steps."""
        return _WarmStart(ego_rows=deque(maxlen=self.layout.max_delay + 1))

    def _split(self, obs: Any) -> tuple[np.ndarray, np.ndarray, bool]:
        x = np.asarray(obs, dtype=np.float64)
        if x.shape[-2:] == spec.OBS_SHAPE:  # raw o_t, ω = 0
            batched = x.ndim == 3
            o = x.reshape(-1, *spec.OBS_SHAPE)
            return o, np.zeros(len(o)), batched
        if x.ndim in (1, 2) and x.shape[-1] == self.layout.size:
            o, _, omega = self.layout.split(x.reshape(-1, self.layout.size))
            return o, np.asarray(omega, dtype=np.float64), x.ndim == 2
        raise ValueError(f"obs of shape {x.shape}: expected ({self.layout.size},), (n, {self.layout.size}) "
                         f"(the 'delay' view x_t) or {spec.OBS_SHAPE} / (n, *{spec.OBS_SHAPE}) (raw o_t)")

    def predict(self, obs: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Actions [a_lk, a_lc] for x_t (one, or a batch: one planner memory per row).

        :param obs: x_t of the "delay" view, a batch of them, or a raw (31, 3) o_t (ω = 0)
        :param state: passed through (the MPC keeps its warm start itself)
        :param episode_start: bool or one bool per row; True resets that row's warm start
        :param deterministic: ignored (the MPC is deterministic)
        :return: (action of shape (2,) or (n, 2), float32; state)
        """
        o, omega, batched = self._split(obs)
        starts = np.broadcast_to(np.asarray(False if episode_start is None else episode_start,
                                            dtype=bool).reshape(-1), (len(o),))
        while len(self._memory) < len(o):
            self._memory.append(self._new_memory())
        self.last_plans = []
        actions = np.empty((len(o), 2), dtype=np.float32)
        for i in range(len(o)):
            x_ego = float(o[i, spec.EGO_ROW, spec.COL_X])
            mem = self._memory[i]
            if starts[i] or (mem.last_x is not None and x_ego < mem.last_x - 1e-6):
                mem = self._memory[i] = self._new_memory()
            mem.ego_rows.append(o[i, spec.EGO_ROW].copy())  # the ego at step t (never delayed)
            plan = self.plan(o[i], float(omega[i]), mem)
            mem.last_x = x_ego
            self.last_plans.append(plan)
            actions[i] = plan.action
        return (actions if batched else actions[0]), state

    def plan(self, o: np.ndarray, omega: float = 0.0, memory: _WarmStart | None = None) -> MPCPlan:
        """Solve every candidate lane sequence for o_t and pick the cheapest.

        :param o: observation of shape (31, 3)
        :param omega: ω_t [steps]
        :param memory: warm-start memory updated in place (a fresh one if None); its ego rows
            (current row last, as :meth:`predict` appends it) give the ego row of step t - ω_t
        """
        cfg = self.config
        mem = memory if memory is not None else self._new_memory()
        scene = perceive(o, omega, cfg, ego_past=mem.ego_past(omega))
        # merges first, earliest first: their lane-0 costs (lower bounds) increase along the list
        keys: list[int | None] = (list(cfg.merge_steps) if scene.phase == "merge-zone" else []) + [None]
        bounds = [(-cfg.a_bound, cfg.a_bound)] * cfg.horizon
        best: tuple[float, int | None, np.ndarray, _SequenceCost] | None = None
        costs: dict[int | None, float] = {}
        solutions: dict[int | None, np.ndarray] = {}
        for key in keys:
            problem = _SequenceCost(scene, cfg, key, mem.a_prev)
            if best is not None and problem.constant >= best[0]:
                continue  # its lane-0 cost alone is a lower bound above the best cost: cannot win
            a0 = mem.solutions.get(key)
            if a0 is None:
                a0 = mem.solutions.get(None, np.zeros(cfg.horizon))
            res = minimize(problem, np.clip(a0, -cfg.a_bound, cfg.a_bound), jac=True, method="L-BFGS-B",
                           bounds=bounds, options={"maxiter": cfg.max_iter, "gtol": cfg.pgtol})
            a = np.clip(np.asarray(res.x, dtype=np.float64), -cfg.a_bound, cfg.a_bound)
            cost = float(problem(a)[0])
            costs[key], solutions[key] = cost, a
            if best is None or cost < best[0] - 1e-9:
                best = (cost, key, a, problem)
        assert best is not None
        _, key, a, problem = best
        v, x, _, _ = problem.rollout(a)
        command = spec.LEFT if key == 0 else spec.KEEP
        a_lk = float(np.clip(a[0], -cfg.a_bound, cfg.a_bound))
        if not math.isfinite(a_lk):
            a_lk = -cfg.a_bound
        action = np.array([a_lk, spec.encode_lane_change(command)], dtype=np.float32)
        # shift each solution by Δt: new block k = (1 - f) old[k] + f old[k + 1], f = Δt / τ
        f = spec.DT / cfg.plan_dt
        mem.solutions = {k: (1.0 - f) * s + f * np.append(s[1:], s[-1]) for k, s in solutions.items()}
        mem.a_prev = a_lk
        return MPCPlan(action, key, a, v, scene.x0 + x, costs, scene)
