"""The MPC baseline (darom.agents.mpc) on hand-built states, and one real SUMO episode."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import check_grad

from darom import spec
from darom.delay.layout import AugmentedLayout
from darom.agents.mpc import MPCConfig, MPCController, _SequenceCost, perceive

LAYOUT = AugmentedLayout(spec.OBS_SHAPE, action_dim=2, max_delay=20, view="delay")
LANE = spec.LANE_WIDTH


def make_obs(ego: list[float], neighbours: list[list[float]] = ()) -> np.ndarray:
    """o_t with the ego row [x, y, v] and neighbour rows [dx, dy, dv]."""
    o = np.zeros(spec.OBS_SHAPE, dtype=np.float32)
    o[0] = ego
    for i, row in enumerate(neighbours):
        o[1 + i] = row
    return o


def act(o: np.ndarray, omega: float = 0.0, config: dict | None = None) -> np.ndarray:
    """One decision of a fresh controller on x_t = (o_t, ω_t)."""
    action, _ = MPCController(config).predict(LAYOUT.join(o, None, omega))
    return action


def command(action: np.ndarray) -> int:
    return spec.decode_lane_change(float(action[1]))


def test_brakes_for_stopped_leader() -> None:
    free = act(make_obs([450.0, LANE, 20.0]))
    stopped = act(make_obs([450.0, LANE, 20.0], [[30.0, 0.0, -20.0]]))
    assert free[0] > 0.5  # below v_ref on an empty lane: speeds up
    assert stopped[0] <= -4.0  # 25 m bumper gap to a stopped car at 20 m/s: hard braking
    assert command(stopped) == spec.KEEP


def test_ignores_leader_in_other_lane_after_merge() -> None:
    a = act(make_obs([450.0, LANE, 20.0], [[30.0, LANE, -20.0]]))
    assert a[0] > 0.5 and command(a) == spec.KEEP


def test_merges_into_wide_gap() -> None:
    a = act(make_obs([200.0, 0.0, 15.0], [[40.0, LANE, 0.0], [-40.0, LANE, 0.0]]))
    assert command(a) == spec.LEFT
    assert float(a[1]) == spec.encode_lane_change(spec.LEFT)


def test_waits_when_target_gap_closing() -> None:
    closing = act(make_obs([200.0, 0.0, 15.0], [[-10.0, LANE, 8.0], [60.0, LANE, 0.0]]))
    steady = act(make_obs([200.0, 0.0, 15.0], [[-30.0, LANE, 0.0], [60.0, LANE, 0.0]]))
    assert command(closing) == spec.KEEP
    assert command(steady) == spec.LEFT


def test_no_lane_change_before_merge_zone() -> None:
    a = act(make_obs([120.0, 0.0, 15.0]))
    assert command(a) == spec.KEEP and a[0] > 0.5
    ctrl = MPCController()
    ctrl.predict(make_obs([120.0, 0.0, 15.0]))
    assert ctrl.last_plans[0].scene.phase == "pre-merge"
    assert list(ctrl.last_plans[0].costs) == [None]  # one candidate: keep the lane


def test_stops_before_dead_end_when_mainline_blocked() -> None:
    wall = [[dx, LANE, 0.0] for dx in (-30.0, -15.0, 0.0, 15.0, 30.0)]
    ctrl = MPCController()
    a, _ = ctrl.predict(make_obs([340.0, 0.0, 20.0], wall))
    plan = ctrl.last_plans[0]
    assert command(a) == spec.KEEP and a[0] < -2.0
    assert plan.ego_x.max() <= spec.MERGE_END_X  # the plan stops short of the dead end


def test_delay_compensation_moves_predictions() -> None:
    o = make_obs([200.0, 0.0, 15.0], [[-40.0, LANE, 10.0], [25.0, 0.0, -3.0]])
    cfg = MPCConfig()
    s0, s20 = perceive(o, 0, cfg), perceive(o, 20, cfg)
    np.testing.assert_allclose(s0.rel_x, [-40.0, 25.0])
    np.testing.assert_allclose(s20.rel_x, [-40.0 + 10.0 * 20 * spec.DT, 25.0 - 3.0 * 20 * spec.DT])
    np.testing.assert_allclose(s20.v, [25.0, 12.0])  # speeds v_ego + dv, not corrected
    # the same received follower is far enough without delay, too close 2 s later
    target_follower = make_obs([200.0, 0.0, 15.0], [[-40.0, LANE, 10.0]])
    assert command(act(target_follower, omega=0)) == spec.LEFT
    assert command(act(target_follower, omega=20)) == spec.KEEP


def test_delay_compensation_brakes_harder_for_slower_leader() -> None:
    o = make_obs([450.0, LANE, 20.0], [[60.0, 0.0, -5.0]])
    assert act(o, omega=20)[0] < act(o, omega=0)[0] - 0.5


def test_actions_valid_over_random_states() -> None:
    rng = np.random.default_rng(7)
    ctrl = MPCController()
    low, high = spec.ACTION_LOW, spec.ACTION_HIGH
    for i in range(120):
        o = np.zeros(spec.OBS_SHAPE, dtype=np.float32)
        o[0] = [rng.uniform(0.0, spec.ROAD_END_X), LANE * rng.integers(-1, 6), rng.uniform(0.0, 32.0)]
        k = int(rng.integers(0, spec.N_NEIGHBOURS + 1))
        o[1:1 + k] = np.column_stack([rng.uniform(-50, 50, k), LANE * rng.integers(-3, 4, k),
                                      rng.uniform(-20, 20, k)])
        x = LAYOUT.join(o, None, float(rng.integers(0, 21)))
        a, _ = ctrl.predict(x, episode_start=bool(i % 10 == 0))
        assert a.shape == (2,) and a.dtype == np.float32
        assert np.all(np.isfinite(a)) and np.all(a >= low) and np.all(a <= high)
        assert float(a[1]) in (spec.encode_lane_change(spec.KEEP), spec.encode_lane_change(spec.LEFT))


def test_analytic_gradient_matches_finite_differences() -> None:
    rng = np.random.default_rng(3)
    cfg = MPCConfig()
    o = make_obs([300.0, 0.0, 12.0], [[20.0, LANE, -2.0], [-8.0, LANE, 5.0], [15.0, 0.0, -6.0]])
    scene = perceive(o, 7, cfg)
    for merge_step in (None, 0, 2, 6):
        cost = _SequenceCost(scene, cfg, merge_step, a_prev=1.0)
        for _ in range(5):  # includes plans that saturate the speed at 0 and 32 m/s
            a = rng.uniform(-5.0, 5.0, cfg.horizon)
            err = check_grad(lambda z: cost(z)[0], lambda z: cost(z)[1], a, epsilon=1e-7)
            assert err <= 1e-4 * (1.0 + np.linalg.norm(cost(a)[1]))


@pytest.mark.parametrize("config, field", [
    ({"horizon": 0}, "horizon"), ({"w_speed": -1.0}, "w_speed"), ({"w_gap": float("nan")}, "w_gap"),
    ({"plan_dt": 0.15}, "plan_dt"), ({"merge_steps": (0, 12)}, "merge_steps"),
    ({"merge_steps": ()}, "merge_steps"), ({"merge_steps": (1.5,)}, "merge_steps"),
    ({"merge_steps": 3}, "merge_steps"), ({"v_ref": 40.0}, "v_ref"), ({"a_bound": 6.0}, "a_bound"),
    ({"dead_end_x": 100.0}, "dead_end_x"), ({"horizont": 10}, "horizont"),
])
def test_bad_config_names_the_field(config: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        MPCController(config)


def test_bad_config_message_gives_range_and_allowed_keys() -> None:
    with pytest.raises(ValueError, match=r"allowed \[0"):
        MPCConfig(w_accel=-0.1)
    with pytest.raises(ValueError, match="allowed: horizon"):
        MPCConfig.from_any({"speed": 3})
    with pytest.raises(ValueError, match="MPCConfig"):
        MPCController(config=[1, 2])


def test_bad_obs_shape_raises() -> None:
    with pytest.raises(ValueError, match="expected"):
        MPCController().predict(np.zeros(50, dtype=np.float32))


def test_batch_predict_matches_single() -> None:
    obs = [make_obs([200.0, 0.0, 15.0], [[40.0, LANE, 0.0], [-40.0, LANE, 0.0]]),
           make_obs([450.0, LANE, 20.0], [[30.0, 0.0, -20.0]]),
           make_obs([200.0, 0.0, 15.0], [[-10.0, LANE, 8.0]])]
    batch = np.stack([LAYOUT.join(o, None, w) for o, w in zip(obs, (0, 5, 12))])
    actions, state = MPCController().predict(batch, episode_start=np.ones(3, dtype=bool))
    assert actions.shape == (3, 2) and state is None
    for row, x in zip(actions, batch):
        np.testing.assert_allclose(row, MPCController().predict(x)[0], atol=1e-6)


def test_raw_observation_means_no_delay() -> None:
    o = make_obs([200.0, 0.0, 15.0], [[-40.0, LANE, 10.0], [30.0, LANE, -1.0]])
    raw, _ = MPCController().predict(o)
    flat, _ = MPCController().predict(LAYOUT.join(o, None, 0.0))
    np.testing.assert_array_equal(raw, flat)
    assert MPCController().predict(o[None])[0].shape == (1, 2)


def test_warm_start_reset_on_episode_start_and_backward_jump() -> None:
    first = make_obs([200.0, 0.0, 15.0], [[40.0, 0.0, -6.0], [-20.0, LANE, 3.0]])
    fresh = MPCController().predict(first)[0]
    ctrl = MPCController()
    for x in (230.0, 240.0, 250.0):  # build up a warm start and a previous a_lk
        ctrl.predict(make_obs([x, 0.0, 15.0], [[30.0, 0.0, -6.0]]))
    assert ctrl._memory[0].solutions and ctrl._memory[0].last_x == 250.0
    np.testing.assert_allclose(ctrl.predict(first)[0], fresh, atol=1e-6)  # x went back: reset
    for x in (230.0, 240.0):
        ctrl.predict(make_obs([x, 0.0, 15.0], [[30.0, 0.0, -6.0]]))
    later = make_obs([260.0, 0.0, 15.0], [[40.0, 0.0, -6.0], [-20.0, LANE, 3.0]])
    np.testing.assert_allclose(ctrl.predict(later, episode_start=True)[0],
                               MPCController().predict(later)[0], atol=1e-6)


@pytest.mark.sumo
def test_mpc_drives_an_easy_episode_through_the_delay_layer() -> None:
    import gymnasium as gym

    from darom import ENV_ID
    from darom.delay import RandomDelayWrapper

    env = RandomDelayWrapper(gym.make(ENV_ID, difficulty="easy"), profile="uniform",
                             max_delay=20, view="delay")
    ctrl = MPCController(max_delay=20)
    try:
        obs, info = env.reset(seed=11)
        done, start, steps, omegas, lane_change_xs = False, True, 0, [], []
        while not done:
            action, _ = ctrl.predict(obs, episode_start=start)
            start = False
            assert env.action_space.contains(action)
            if command(action) != spec.KEEP:
                lane_change_xs.append(ctrl.last_plans[0].scene.x0)
            omegas.append(ctrl.last_plans[0].scene.omega)
            obs, _, terminated, truncated, info = env.step(action)
            done, steps = terminated or truncated, steps + 1
    finally:
        env.close()
    assert info["outcome"] == "success" and info["merged"]
    assert lane_change_xs and min(lane_change_xs) >= MPCConfig().merge_zone_start_x
    assert max(omegas) > 0  # it really ran on delayed observations
    assert steps < 400  # merged and reached the goal in well under the 200 s limit


@pytest.mark.sumo
def test_reference_speed_sets_the_mpcs_speed_on_the_papers_road() -> None:
    """The paper's MPC drives 19.2 m/s; ours tracks v_ref (30 m/s by default, 20 m/s here)."""
    from darom.agents.stack import make_env
    from darom.experiments.evaluation import play_episode

    env = make_env("mpc", "hard", "uniform", 20, train_reward=False)
    try:
        fast = play_episode(env, MPCController(max_delay=20), seed=3)
        slow = play_episode(env, MPCController({"v_ref": 20.0}, max_delay=20), seed=3)
    finally:
        env.close()
    assert fast["outcome"] == slow["outcome"] == "success"
    assert fast["velocity"] > 26.0 and 18.0 < slow["velocity"] < 21.0


def _lane_change_history(ctrl: MPCController, omega: int) -> np.ndarray:
    """Feed ``omega`` undelayed steps in the acceleration lane, then return o_t just after the
    ego's own lane change: ego now in lane 1, neighbour rows as measured ω steps ago."""
    measured = make_obs([300.0, 0.0, 20.0], [[22.0, LANE, -12.0]])  # target-lane leader, 8 m/s
    for k in range(omega):  # steps t-ω .. t-1: the ego drives on in lane 0 at 20 m/s
        x = 300.0 + 20.0 * spec.DT * k
        ctrl.predict(LAYOUT.join(make_obs([x, 0.0, 20.0], [[22.0 - 12.0 * spec.DT * k, LANE, -12.0]]), None, 0))
    o = measured.copy()
    o[0] = [300.0 + 20.0 * spec.DT * omega, LANE, 20.0]  # current ego row: merged into lane 1
    return o


@pytest.mark.parametrize("ego_motion", [True, False])
def test_lane_read_right_after_own_lane_change(ego_motion: bool) -> None:
    omega = 5
    ctrl = MPCController({"ego_motion": ego_motion})
    o = _lane_change_history(ctrl, omega)
    a, _ = ctrl.predict(LAYOUT.join(o, None, omega))
    scene = ctrl.last_plans[0].scene
    assert scene.phase == "post-merge"
    if ego_motion:  # the leader is in the ego's lane now, 12 m ahead at 8 m/s: brake
        assert scene.rel_lane.tolist() == [0]
        np.testing.assert_allclose(scene.rel_x, [22.0 - 12.0 * omega * spec.DT])
        np.testing.assert_allclose(scene.v, [8.0])
        assert a[0] <= -3.0
    else:  # the paper's rule reads it one lane to the left: drives on towards v_ref
        assert scene.rel_lane.tolist() == [1]
        assert a[0] > 0.5


def test_ego_history_restarts_with_the_episode() -> None:
    ctrl = MPCController()
    _lane_change_history(ctrl, 5)
    assert len(ctrl._memory[0].ego_rows) == 5
    ctrl.predict(LAYOUT.join(make_obs([10.0, 0.0, 10.0]), None, 0), episode_start=True)
    assert len(ctrl._memory[0].ego_rows) == 1  # only the new episode's first ego row
    assert ctrl._memory[0].ego_past(3) is None  # not recorded: the paper's rule applies
