"""Safety controller (darom.agents.safety) on hand-built observations o_t in the (31, 3) layout."""
from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from darom import spec
from darom.delay.layout import AugmentedLayout
from darom.agents.safety import SafetyConfig, SafetyReport, SafetyWrapper, safety_filter

L = spec.VEHICLE_LENGTH
W = spec.LANE_WIDTH
LEFT_CMD, RIGHT_CMD = 4.0, -4.0  # a_lc values decoding to LEFT / RIGHT


def make_obs(ego: tuple[float, float, float] = (200.0, 2 * W, 20.0),
             neighbours: list[tuple[float, float, float]] | None = None,
             rows: list[int] | None = None) -> np.ndarray:
    """o_t with the ego row and neighbour rows [dx, dy, dv] (at the given row indices, default 1, 2, ...)."""
    o = np.zeros(spec.OBS_SHAPE, dtype=np.float32)
    o[0] = ego
    neighbours = neighbours or []
    rows = rows or list(range(1, len(neighbours) + 1))
    for r, n in zip(rows, neighbours):
        o[r] = n
    return o


def test_unsafe_gap_ahead_brakes() -> None:
    o = make_obs(neighbours=[(L + 7.0, 0.0, 0.0)])  # gap 7 m < g_min 10 m, no closing speed
    a, rep = safety_filter(o, 0, np.array([2.0, 0.0]))
    assert a.tolist() == [-spec.MAX_BRAKE, 0.0]
    assert rep.braked and rep.overridden and not rep.cancelled_lane_change
    assert rep.gap_ahead == pytest.approx(7.0) and "ahead" in rep.reason


def test_closing_speed_enters_stopping_distance() -> None:
    # gap 20 m: safe at equal speed, unsafe when closing at 12 m/s (d_stop = 144 / 10 = 14.4 m)
    safe, rep_safe = safety_filter(make_obs(neighbours=[(L + 20.0, 0.0, 0.0)]), 0, np.array([1.0, 0.0]))
    unsafe, rep = safety_filter(make_obs(neighbours=[(L + 20.0, 0.0, -12.0)]), 0, np.array([1.0, 0.0]))
    assert safe[0] == 1.0 and not rep_safe.overridden
    assert unsafe[0] == -spec.MAX_BRAKE and rep.closing_ahead == pytest.approx(12.0)


def test_safe_action_passes_untouched() -> None:
    # padding rows are all zero: they must not count as vehicles at dx = 0
    o = make_obs(neighbours=[(L + 35.0, 0.0, 2.0), (-L - 30.0, 0.0, -1.0), (L + 40.0, W, 0.0)])
    action = np.array([1.25, 0.3], dtype=np.float32)
    a, rep = safety_filter(o, 0, action)
    assert np.array_equal(a, action) and a is not action
    assert rep == SafetyReport(lane_change=spec.KEEP, gap_ahead=pytest.approx(35.0),
                               closing_ahead=pytest.approx(-2.0))
    a, rep = safety_filter(make_obs(), 0, np.array([0.5, LEFT_CMD]))  # empty road: lane change allowed
    assert a.tolist() == [0.5, LEFT_CMD] and not rep.overridden and rep.lane_change == spec.LEFT


@pytest.mark.parametrize("command, dy", [(LEFT_CMD, W), (RIGHT_CMD, -W)])
def test_unsafe_lane_change_is_cancelled(command: float, dy: float) -> None:
    # follower in the target lane 3 m behind the ego's rear bumper
    o = make_obs(neighbours=[(-L - 3.0, dy, 0.0)])
    a, rep = safety_filter(o, 0, np.array([1.0, command]))
    assert a.tolist() == [1.0, 0.0]  # keep; current lane is free, so no braking
    assert rep.cancelled_lane_change and rep.overridden and not rep.braked
    assert rep.target_gap_behind == pytest.approx(3.0) and "behind" in rep.reason
    # a leader in the target lane closing fast also vetoes: gap 20 < 14.4 + 10
    a, rep = safety_filter(make_obs(neighbours=[(L + 20.0, dy, -12.0)]), 0, np.array([1.0, command]))
    assert a[1] == 0.0 and rep.cancelled_lane_change and "ahead" in rep.reason
    # the same vehicle in the other lane does not matter
    a, rep = safety_filter(make_obs(neighbours=[(-L - 3.0, -dy, 0.0)]), 0, np.array([1.0, command]))
    assert a[1] == command and not rep.overridden


def test_vehicle_alongside_in_target_lane_cancels() -> None:
    o = make_obs(neighbours=[(2.0, W, 0.0)])  # overlapping: gap -3 m
    a, rep = safety_filter(o, 0, np.array([0.0, LEFT_CMD]))
    assert a[1] == 0.0 and rep.target_gap_ahead == pytest.approx(-3.0)


def test_cancelled_lane_change_rechecks_current_lane() -> None:
    o = make_obs(neighbours=[(-L - 3.0, W, 0.0), (L + 5.0, 0.0, 0.0)])
    a, rep = safety_filter(o, 0, np.array([3.0, LEFT_CMD]))
    assert a.tolist() == [-spec.MAX_BRAKE, 0.0] and rep.cancelled_lane_change and rep.braked


def test_safe_lane_change_does_not_brake_for_current_leader() -> None:
    o = make_obs(neighbours=[(L + 5.0, 0.0, 0.0)])  # close leader, but the ego leaves the lane
    a, rep = safety_filter(o, 0, np.array([1.0, LEFT_CMD]))
    assert a.tolist() == [1.0, LEFT_CMD] and not rep.overridden


def test_vehicle_closing_from_behind_never_brakes() -> None:
    for dv in (0.0, 5.0, 15.0, 30.0):
        o = make_obs(neighbours=[(-L - 1.0, 0.0, dv)])  # same lane, 1 m behind, closing at dv
        a, rep = safety_filter(o, 20, np.array([2.0, 0.0]))
        assert a.tolist() == [2.0, 0.0] and not rep.braked and not rep.overridden
    # ... but it does veto a lane change into its lane
    a, rep = safety_filter(make_obs(neighbours=[(-L - 20.0, W, 15.0)]), 0, np.array([2.0, LEFT_CMD]))
    assert a.tolist() == [2.0, 0.0] and rep.cancelled_lane_change and not rep.braked


def test_no_lane_change_before_min_x() -> None:
    for x, allowed in ((120.0, False), (149.9, False), (150.0, True), (200.0, True)):
        a, rep = safety_filter(make_obs(ego=(x, W, 15.0)), 0, np.array([0.0, LEFT_CMD]))
        assert bool(a[1] == LEFT_CMD) is allowed and rep.cancelled_lane_change is (not allowed)
    a, _ = safety_filter(make_obs(ego=(120.0, W, 15.0)), 0, np.array([0.0, LEFT_CMD]),
                         SafetyConfig(min_lane_change_x=100.0))
    assert a[1] == LEFT_CMD


def test_delay_compensation_changes_the_verdict() -> None:
    # leader with a 30 m gap, ego 10 m/s faster: d_stop = 10 m, needs 20 m -> safe now;
    # 20 steps (2 s) stale it has moved 10 * 2 = 20 m closer: gap 10 m < 20 m -> unsafe
    o = make_obs(neighbours=[(L + 30.0, 0.0, -10.0)])
    a0, rep0 = safety_filter(o, 0, np.array([1.0, 0.0]))
    a20, rep20 = safety_filter(o, 20, np.array([1.0, 0.0]))
    assert a0[0] == 1.0 and rep0.gap_ahead == pytest.approx(30.0)
    assert a20[0] == -spec.MAX_BRAKE and rep20.gap_ahead == pytest.approx(10.0)
    a, _ = safety_filter(o, 20, np.array([1.0, 0.0]), SafetyConfig(compensate_delay=False))
    assert a[0] == 1.0
    # a leader pulling away is moved further ahead: unsafe at ω = 0, safe at ω = 10
    o = make_obs(neighbours=[(L + 8.0, 0.0, 3.0)])
    assert safety_filter(o, 0, np.array([1.0, 0.0]))[0][0] == -spec.MAX_BRAKE
    assert safety_filter(o, 10, np.array([1.0, 0.0]))[0][0] == 1.0


def test_ego_lane_change_during_the_delay_is_accounted_for() -> None:
    # o_t measured 10 steps ago, when the ego was one lane to the right: the vehicle then
    # "one lane left" (dy = +W) is in the ego's lane now, 5 m ahead
    omega, v = 10, 20.0
    ego_now = (300.0, 3 * W, v)
    ego_past = np.array([300.0 - v * omega * spec.DT, 2 * W, v])
    o = make_obs(ego=ego_now, neighbours=[(L + 5.0, W, 0.0)])
    a, rep = safety_filter(o, omega, np.array([1.0, 0.0]), ego_past=ego_past)
    assert a[0] == -spec.MAX_BRAKE and rep.gap_ahead == pytest.approx(5.0)
    a, rep = safety_filter(o, omega, np.array([1.0, 0.0]))  # paper rule: still read as "left lane"
    assert a[0] == 1.0 and rep.gap_ahead is None
    a, _ = safety_filter(o, omega, np.array([1.0, 0.0]), SafetyConfig(ego_motion=False), ego_past=ego_past)
    assert a[0] == 1.0
    # and a lane change to the left is now checked against the lane that *is* left
    a, rep = safety_filter(make_obs(ego=ego_now, neighbours=[(-L - 2.0, W, 0.0)]), omega,
                           np.array([0.0, LEFT_CMD]), ego_past=ego_past)
    assert a[1] == LEFT_CMD and not rep.cancelled_lane_change  # that follower is now in the ego's lane


def test_ego_speed_change_during_the_delay_is_accounted_for() -> None:
    # 2 s ago: ego at 20 m/s, leader 30 m ahead at 10 m/s; since then the ego braked to 10 m/s
    # (covering 30 m) and the leader covered 20 m: gap now 20 m, closing 0 -> safe.
    # The paper rule (constant relative speed) predicts gap 10 m closing at 10 m/s -> unsafe.
    o = make_obs(ego=(330.0, 2 * W, 10.0), neighbours=[(L + 30.0, 0.0, -10.0)])
    past = np.array([300.0, 2 * W, 20.0])
    a, rep = safety_filter(o, 20, np.array([1.0, 0.0]), ego_past=past)
    assert a[0] == 1.0 and rep.gap_ahead == pytest.approx(20.0) and rep.closing_ahead == pytest.approx(0.0)
    a, rep = safety_filter(o, 20, np.array([1.0, 0.0]))
    assert a[0] == -spec.MAX_BRAKE and rep.gap_ahead == pytest.approx(10.0)
    with pytest.raises(ValueError, match="ego_past"):
        safety_filter(o, 20, np.array([1.0, 0.0]), ego_past=np.array([1.0, 2.0]))


def test_reads_all_rows_and_takes_nearest() -> None:
    # 29 vehicles in other lanes / far away, the dangerous leader in the last row
    neighbours = [(float(-40 + 3 * i), 2 * W if i % 2 else -2 * W, 0.0) for i in range(29)]
    neighbours.append((L + 4.0, 0.0, 0.0))
    o = make_obs(neighbours=neighbours)
    assert np.all(np.any(o[1:] != 0, axis=1))
    a, rep = safety_filter(o, 0, np.array([1.0, 0.0]))
    assert a[0] == -spec.MAX_BRAKE and rep.gap_ahead == pytest.approx(4.0)
    # nearest leader decides: a far, fast-closing one behind a safe near one is ignored
    o = make_obs(neighbours=[(L + 45.0, 0.0, -20.0), (L + 25.0, 0.0, 0.0)])
    a, rep = safety_filter(o, 0, np.array([1.0, 0.0]))
    assert a[0] == 1.0 and rep.gap_ahead == pytest.approx(25.0)


def test_lane_change_off_the_road_is_cancelled() -> None:
    cases = [((200.0, 0.0, 15.0), RIGHT_CMD, False),  # right of the acceleration lane: off the road
             ((200.0, 0.0, 15.0), LEFT_CMD, True),  # the merge itself
             ((200.0, W, 15.0), RIGHT_CMD, False),  # back into the acceleration lane
             ((450.0, W, 15.0), RIGHT_CMD, False),  # downstream: lane 1 is the rightmost
             ((200.0, 2 * W, 15.0), RIGHT_CMD, True),
             ((200.0, 5 * W, 15.0), LEFT_CMD, False),  # left of the 5th mainline lane
             ((450.0, 4 * W, 15.0), LEFT_CMD, True)]
    for ego, cmd, allowed in cases:
        a, rep = safety_filter(make_obs(ego=ego), 0, np.array([0.0, cmd]))
        assert bool(a[1] == cmd) is allowed, (ego, cmd)
        assert (not allowed) is ("no mainline lane" in rep.reason)
    a, _ = safety_filter(make_obs(ego=(200.0, 0.0, 15.0)), 0, np.array([0.0, RIGHT_CMD]),
                         SafetyConfig(check_road_edges=False))
    assert a[1] == RIGHT_CMD


def test_already_braking_is_not_an_override() -> None:
    o = make_obs(neighbours=[(L + 2.0, 0.0, 0.0)])
    a, rep = safety_filter(o, 0, np.array([-spec.MAX_BRAKE, 0.0]))
    assert a[0] == -spec.MAX_BRAKE and not rep.overridden and not rep.braked


@pytest.mark.parametrize("kwargs, name", [({"g_min": -1.0}, "g_min"), ({"brake": 0.0}, "brake"),
                                          ({"dt": math.nan}, "dt"), ({"min_lane_change_x": math.inf}, "min_lane_change_x"),
                                          ({"compensate_delay": "yes"}, "compensate_delay")])
def test_bad_config(kwargs: dict[str, Any], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        SafetyConfig(**kwargs)


def test_bad_input() -> None:
    o = make_obs()
    with pytest.raises(ValueError, match="shape"):
        safety_filter(np.zeros((30, 3)), 0, np.zeros(2))
    for omega in (-1, 1.5, True):
        with pytest.raises(ValueError, match="omega"):
            safety_filter(o, omega, np.zeros(2))  # type: ignore[arg-type]
    for action in (np.zeros(3), np.array([np.nan, 0.0])):
        with pytest.raises(ValueError, match="action"):
            safety_filter(o, 0, action)
    assert safety_filter(o.ravel(), 0, np.zeros(2))[0].tolist() == [0.0, 0.0]  # flat o is accepted


class _LeaderEnv(gym.Env):
    """Minimal merge-like env: ego in lane 2 behind a leader that it closes on at its own speed."""

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self) -> None:
        self.observation_space = gym.spaces.Box(-1000.0, 1000.0, spec.OBS_SHAPE, dtype=np.float32)
        self.action_space = gym.spaces.Box(spec.ACTION_LOW, spec.ACTION_HIGH, dtype=np.float32)
        self.executed: list[np.ndarray] = []

    def _obs(self) -> np.ndarray:
        return make_obs(ego=(200.0 + self.x, 2 * W, self.v), neighbours=[(self.gap + L, 0.0, -self.v)])

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self.x, self.v = 0.0, 10.0
        self.gap = float((options or {}).get("gap", self.np_random.uniform(12.0, 30.0)))
        self.t = 0
        return self._obs(), {}

    def step(self, action: np.ndarray):
        self.executed.append(np.array(action))
        self.v = float(np.clip(self.v + spec.DT * float(np.clip(action[0], -5, 5)), 0.0, 30.0))
        self.x += spec.DT * self.v
        self.gap -= spec.DT * self.v  # leader stands still
        self.t += 1
        return self._obs(), 0.0, self.gap <= 0.0, self.t >= 50, {"inner": True}


class _ReceivedWrapper(gym.Wrapper):
    """Stands in for the delay wrapper's interface: exposes ``last_received`` = (o_t, ω_t)."""

    def __init__(self, env: gym.Env, omega: int) -> None:
        super().__init__(env)
        self.omega = omega
        self._o: np.ndarray | None = None
        layout = AugmentedLayout(spec.OBS_SHAPE, 2, 20, "delay")
        self.observation_space = gym.spaces.Box(-1000.0, 1000.0, (layout.size,), dtype=np.float32)

    @property
    def last_received(self) -> tuple[np.ndarray, int]:
        assert self._o is not None
        return self._o, self.omega

    def _flat(self, o: np.ndarray) -> np.ndarray:
        self._o = o
        return np.concatenate([o.ravel(), [self.omega]]).astype(np.float32)

    def reset(self, **kwargs: Any):
        o, info = self.env.reset(**kwargs)
        return self._flat(o), info

    def step(self, action: np.ndarray):
        o, r, term, trunc, info = self.env.step(action)
        return self._flat(o), r, term, trunc, info


def test_wrapper_filters_and_reports() -> None:
    inner = _LeaderEnv()
    env = SafetyWrapper(inner)
    env.reset(seed=3)
    overrides = []
    for _ in range(40):
        _, _, term, trunc, info = env.step(np.array([3.0, 0.0], dtype=np.float32))
        assert isinstance(info["safety_override"], bool) and info["inner"]
        assert set(info["safety"]) >= {"overridden", "braked", "cancelled_lane_change", "reason", "gap_ahead"}
        assert info["safety"]["overridden"] == info["safety_override"]
        overrides.append(info["safety_override"])
        if term or trunc:
            break
    assert any(overrides) and not term  # braking kicked in before the ego hit the leader
    for executed, overridden in zip(inner.executed, overrides):  # what was passed down
        assert executed[0] == (-spec.MAX_BRAKE if overridden else 3.0)


def test_wrapper_reads_last_received_with_delay() -> None:
    # leader 30 m ahead closing at 10 m/s: only the delay-compensated view (ω = 20) brakes
    for omega, brakes in ((0, False), (20, True)):
        env = SafetyWrapper(_ReceivedWrapper(_LeaderEnv(), omega))
        env.reset(seed=0, options={"gap": 30.0})
        _, _, _, _, info = env.step(np.array([1.0, 0.0], dtype=np.float32))
        assert info["safety"]["braked"] is brakes, omega


@pytest.mark.filterwarnings("ignore::UserWarning")  # "wrapped env" and "normalise the Box" advice
def test_wrapper_passes_env_checker() -> None:
    check_env(SafetyWrapper(_LeaderEnv()), skip_render_check=True)
    check_env(SafetyWrapper(_ReceivedWrapper(_LeaderEnv(), 5)), skip_render_check=True)


def test_wrapper_over_the_delay_wrapper() -> None:
    """With RandomDelayWrapper inside: (o_t, ω_t) come from last_received, the gap is
    compensated by dv·ω·Δt, and the executed action is what the buffer u_t records."""
    from darom.delay import RandomDelayWrapper
    from fakes import FakeMergeEnv

    inner = FakeMergeEnv(n_vehicles=4, max_steps=60)  # row 1: same lane, dx = received step, dv = 1
    delayed = RandomDelayWrapper(inner, "uniform", 20, "full")
    env = SafetyWrapper(delayed)
    x, info = env.reset(seed=5)
    braked = []
    for t in range(60):
        received, omega = info["received_step"], info["delay"]
        x, _, term, trunc, info = env.step(np.array([1.0, LEFT_CMD], dtype=np.float32))
        rep = info["safety"]
        gap = received + 1.0 * omega * spec.DT - L
        assert rep["gap_ahead"] == pytest.approx(gap, abs=1e-4)
        assert rep["braked"] is (gap < 10.0) and rep["cancelled_lane_change"]  # ego x = t < 150 m
        assert inner.actions[-1].tolist() == [-spec.MAX_BRAKE if rep["braked"] else 1.0, 0.0]
        _, u, w = delayed.layout.split(x)
        if w > 0:
            assert u[0].tolist() == inner.actions[-1].tolist()  # u_t holds the executed a_(t-1)
        braked.append(rep["braked"])
        if term or trunc:
            break
    assert any(braked) and not all(braked)


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_wrapper_over_the_delay_wrapper_passes_env_checker() -> None:
    from darom.delay import RandomDelayWrapper
    from fakes import FakeMergeEnv

    check_env(SafetyWrapper(RandomDelayWrapper(FakeMergeEnv(), "bursty", 20, "full")), skip_render_check=True)


class _LaneChangeEnv(gym.Env):
    """The ego (10 m/s, x = 200 + t m) moves from lane 2 to lane 3 at step 15; a vehicle in
    lane 3 drives 7 m ahead of it (bumper to bumper) at the same speed. Ignores actions."""

    metadata: dict[str, Any] = {"render_modes": []}
    undelayed_rows = (0,)  # like the merge env: the ego row is never delayed

    def __init__(self) -> None:
        self.observation_space = gym.spaces.Box(-1000.0, 1000.0, spec.OBS_SHAPE, dtype=np.float32)
        self.action_space = gym.spaces.Box(spec.ACTION_LOW, spec.ACTION_HIGH, dtype=np.float32)

    def _obs(self) -> np.ndarray:
        y = (2 if self.t < 15 else 3) * W
        return make_obs(ego=(200.0 + self.t, y, 10.0), neighbours=[(L + 7.0, 3 * W - y, 0.0)])

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self.t = 0
        return self._obs(), {}

    def step(self, action: np.ndarray):
        self.t += 1
        return self._obs(), 0.0, False, self.t >= 40, {}


@pytest.mark.parametrize("ego_motion, first_brake", [(True, 15), (False, 25)])
def test_wrapper_tracks_the_ego_for_delayed_rows(ego_motion: bool, first_brake: int) -> None:
    """Constant delay 10: with the ego's history the new lane's leader is seen at once
    (t = 15), with the paper rule only once a state from after the lane change arrives."""
    from darom.delay import RandomDelayWrapper

    env = SafetyWrapper(RandomDelayWrapper(_LaneChangeEnv(), [10] * 60, 20, "full"),
                        SafetyConfig(ego_motion=ego_motion))
    env.reset(seed=0)
    braked = [env.step(np.array([1.0, 0.0], dtype=np.float32))[4]["safety"]["braked"] for _ in range(35)]
    assert braked.index(True) == first_brake and all(braked[first_brake:])


@pytest.mark.sumo
def test_cancelled_lane_change_is_charged_like_an_unfiltered_one() -> None:
    """On the ramp the controller cancels a LEFT command (x < 150 m) that the bare env would
    ignore but penalise: the paper's way charges it the same -5, the release's way does not."""
    from darom.scenario.env import OnRampMergeEnv

    def first_steps(wrap, n: int = 3) -> list[tuple]:
        env = wrap(OnRampMergeEnv(difficulty="easy"))
        try:
            env.reset(seed=5)
            return [env.step(np.array([0.0, LEFT_CMD], dtype=np.float32)) for _ in range(n)]
        finally:
            env.close()

    bare = first_steps(lambda e: e)
    paper = first_steps(SafetyWrapper)
    release = first_steps(lambda e: SafetyWrapper(e, SafetyConfig(charge_proposed_lane_change=False)))
    for (_, r_bare, *_, i_bare), (_, r_paper, *_, i_paper), (_, r_rel, *_, i_rel) in zip(bare, paper, release):
        assert i_paper["safety"]["cancelled_lane_change"] and i_rel["safety"]["cancelled_lane_change"]
        assert i_bare["x"] < 150.0 and i_bare["event"] == "lane_change" == i_paper["event"]
        assert i_paper["lane_change"] == spec.KEEP and i_paper["lane_change_charged"] == spec.LEFT
        assert r_paper == pytest.approx(r_bare)  # same charge with and without the controller
        assert i_rel["event"] is None and i_rel["rewards"]["event"] == 0.0
        assert r_rel == pytest.approx(r_bare + 0.5)  # w_event · 5 = 0.1 · 5 not charged


def test_propose_lane_change_rejects_a_bad_command() -> None:
    from darom.scenario.env import OnRampMergeEnv

    with pytest.raises(ValueError, match="-1, 0 or \\+1"):
        OnRampMergeEnv.propose_lane_change(object.__new__(OnRampMergeEnv), 2)
