"""``darom/OnRampMerge-v0`` against real SUMO (libsumo): API, physics, rewards, seeding, policies."""
from __future__ import annotations

import functools
import warnings

import gymnasium as gym
import numpy as np
import pytest

import darom
from darom import spec
from darom._sumo import require_libsumo
from darom.scenario.env import OnRampMergeEnv
from darom.agents.policies import CutInPolicy, GapMergePolicy, KeepLanePolicy
from darom.scenario.observation import build_observation, same_lane_gaps
from darom.scenario.reward import gap_penalty

pytestmark = pytest.mark.sumo
ls = require_libsumo()
INFO_KEYS = {"rewards", "speed", "acceleration", "lane", "merged", "time", "x"}


@pytest.fixture()
def make_env():
    """Factory of envs made with gym.make; every env is closed at teardown."""
    made = []

    def _make(difficulty: str = "easy", **kwargs):
        env = gym.make(darom.ENV_ID, difficulty=difficulty, **kwargs)
        made.append(env)
        return env

    yield _make
    for env in made:
        env.close()


def run_episode(env, policy, seed: int, max_steps: int = 5000):
    obs, _ = env.reset(seed=seed)
    infos, rewards = [], []
    for _ in range(max_steps):
        action, _ = policy.predict(obs)
        obs, r, terminated, truncated, info = env.step(action)
        infos.append(info)
        rewards.append(r)
        if terminated or truncated:
            return infos, rewards, terminated, truncated
    raise AssertionError("episode did not end")


# ----------------------------------------------------------------------------- API
def test_config_and_bad_arguments(make_env) -> None:
    cfg = OnRampMergeEnv.default_config()
    assert cfg["road"] == "paper" and cfg["warmup_s"] == 10.0 and cfg["settle_max_s"] == 0.0
    assert cfg["warm_start"] == "replay" and cfg["ego_time_limit_s"] == 190.0 and cfg["ego_max_speed"] == 32.0
    assert cfg["speed_limit"] == 60.0 and cfg["emergency_stop_terminates"] is True
    assert cfg["reward"]["events"]["collision"] == -1000.0 and cfg["reward_weights"]["event"] == 0.1
    with pytest.raises(ValueError, match="allowed: easy, medium, hard"):
        make_env("extreme")
    with pytest.raises(ValueError, match="unknown config key 'warmup'"):
        make_env("easy", config={"warmup": 5})
    with pytest.raises(ValueError, match=r"unknown config key reward\.'gain'"):
        make_env("easy", config={"reward": {"gain": 1.0}})
    with pytest.raises(ValueError, match="must exceed the release's warm-up"):  # the old key: the release's limit
        make_env("easy", config={"episode_limit_s": 10.0})
    with pytest.raises(ValueError, match="ego_time_limit_s' must be a number > 0"):
        make_env("easy", config={"ego_time_limit_s": 0.0})
    with pytest.raises(ValueError, match="given together"):
        make_env("easy", config={"episode_limit_s": 30.0, "ego_time_limit_s": 20.0})
    from darom.scenario.config import merge_config  # the old key is the same limit, its 10 s warm-up included
    assert merge_config({"episode_limit_s": 50.0}) == merge_config({"ego_time_limit_s": 40.0})
    with pytest.raises(ValueError, match="warm_state_buckets"):
        make_env("easy", config={"warm_state_buckets": 0})
    with pytest.raises(ValueError, match="unknown road 'release'; allowed: paper, steady"):
        make_env("easy", config={"road": "release"})
    with pytest.raises(ValueError, match="unknown warm_start 'cache'; allowed: replay, restore"):
        make_env("easy", config={"warm_start": "cache"})
    env = make_env("hard", config={"warmup_s": 20.0, "reward": {"events": {"merge": 100.0}}})
    base = env.unwrapped
    assert base.config["warmup_s"] == 20.0 and base.config["reward"]["events"]["merge"] == 100.0
    assert base.config["reward"]["events"]["goal"] == 500.0  # nested merge keeps the other keys
    assert base.lane_vph == [1394.0, 1460.0, 1390.0, 1374.0, 1490.0]
    assert env.observation_space.shape == (31, 3) and env.observation_space.dtype == np.float32
    np.testing.assert_array_equal(env.action_space.low, [-5, -5])
    assert base.undelayed_rows == (0,)


def test_checkers_pass() -> None:
    from gymnasium.utils.env_checker import check_env as gym_check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    # constructed directly, with render_mode; gym.make(...).unwrapped is checked below
    env = OnRampMergeEnv(difficulty="easy", config={"ego_time_limit_s": 10.0, "warmup_s": 30.0, "warm_state_buckets": 2},
                         render_mode="rgb_array")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            gym_check_env(env)
            sb3_check_env(env, warn=True)
    finally:
        env.close()
    env.close()  # idempotent


def test_second_live_libsumo_env_raises_until_closed(make_env) -> None:
    env = make_env("easy", config={"backend": "libsumo"})
    env.reset(seed=0)
    with pytest.raises(RuntimeError, match="backend='traci'"):
        make_env("easy", config={"backend": "libsumo"})
    env.close()
    other = make_env("easy", config={"backend": "libsumo"})
    obs, _ = other.reset(seed=0)
    assert obs.shape == (31, 3)


def test_gymnasium_checker_passes_on_gym_make_unwrapped() -> None:
    """The checker's documented use: it builds a second env from the spec while the first is live."""
    from gymnasium.utils.env_checker import check_env as gym_check_env

    env = gym.make(darom.ENV_ID, config={"ego_time_limit_s": 10.0}).unwrapped
    try:
        assert env.backend == "libsumo"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            gym_check_env(env)
    finally:
        env.close()


def test_two_live_envs_libsumo_and_traci_play_the_same_episode(make_env) -> None:
    first, second = make_env("hard"), make_env("hard")  # a notebook holding two envs
    assert (first.unwrapped.backend, second.unwrapped.backend) == ("libsumo", "traci")
    policy = GapMergePolicy(target_speed=20.0)
    for seed in (3, 4):
        o1, i1 = first.reset(seed=seed)
        o2, i2 = second.reset(seed=seed)
        np.testing.assert_array_equal(o1, o2)
        assert i1 == i2
        steps, done = 0, False
        while not done:
            action, _ = policy.predict(o1)
            o1, r1, te1, tr1, i1 = first.step(action)
            o2, r2, te2, tr2, i2 = second.step(action)
            np.testing.assert_array_equal(o1, o2)
            assert (r1, te1, tr1) == (r2, te2, tr2) and i1 == i2
            steps, done = steps + 1, te1 or tr1
        assert steps > 100 and i1["outcome"] in ("success", "collision", "no_merge")


def test_a_killed_traci_sumo_ends_the_episode_and_reset_starts_a_fresh_one(make_env) -> None:
    import os
    import signal

    env = make_env("easy", config={"backend": "traci", "ego_time_limit_s": 20.0})
    env.reset(seed=0)
    env.step(np.zeros(2))
    dead = env.unwrapped.sumo_process
    os.kill(dead.pid, signal.SIGKILL)
    dead.wait(timeout=10)
    obs, reward, terminated, truncated, info = env.step(np.zeros(2))
    assert truncated and not terminated and reward == 0.0 and obs.shape == (31, 3)
    assert info["outcome"] == "sim_error" and "FatalTraCIError" in info["sim_error"]
    with pytest.raises(RuntimeError, match="episode is over"):
        env.step(np.zeros(2))
    env.reset(seed=0)
    assert env.unwrapped.sumo_process.pid != dead.pid
    infos, _, _, _ = run_episode(env, KeepLanePolicy(), seed=0)
    assert infos[-1]["outcome"] in ("success", "collision", "no_merge")
    between = env.unwrapped.sumo_process
    os.kill(between.pid, signal.SIGKILL)  # dies between episodes: reset notices and starts another
    between.wait(timeout=10)
    obs, _ = env.reset(seed=1)
    assert env.unwrapped.sumo_process.pid != between.pid and obs.shape == (31, 3)


def test_a_libsumo_error_inside_a_step_ends_the_episode(make_env) -> None:
    env = make_env("easy", config={"backend": "libsumo", "ego_time_limit_s": 20.0})
    env.reset(seed=0)
    ls.vehicle.remove(darom_ego())  # behind the env's back: its next command fails in SUMO
    obs, reward, terminated, truncated, info = env.step(np.zeros(2))
    assert truncated and info["outcome"] == "sim_error" and "not known" in info["sim_error"]
    infos, _, _, _ = run_episode(env, KeepLanePolicy(), seed=0)
    assert infos[-1]["outcome"] in ("success", "collision", "no_merge")


def darom_ego() -> str:
    from darom.scenario.demand import EGO_ID

    return EGO_ID


def test_reset_step_info_and_observation_is_exact(make_env) -> None:
    env = make_env("hard")
    obs, info = env.reset(seed=3)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    assert info["entry_time"] == pytest.approx(10.0) and info["settle_s"] == 0.0 and info["warm_bucket"] is None
    assert info["time"] == pytest.approx(info["entry_time"] + 0.1) and info["lane"] == -1 and not info["merged"]
    assert obs[0, 2] == pytest.approx(10.0) and obs[0, 1] < 0  # ego on the ramp at 10 m/s
    policy = GapMergePolicy()

    def brute_force() -> np.ndarray:
        """s_t from every vehicle in SUMO, one query each: the env's observation must equal it."""
        ids = [v for v in ls.vehicle.getIDList() if v != "ego"]
        pos = np.array([ls.vehicle.getPosition(v) for v in ids]).reshape(-1, 2)
        vel = np.array([ls.vehicle.getSpeed(v) for v in ids])
        ego = np.array([*ls.vehicle.getPosition("ego"), ls.vehicle.getSpeed("ego")])
        return build_observation(ego, pos, vel)[0]

    np.testing.assert_allclose(obs, brute_force(), atol=1e-4)
    checked = gaps_seen = 0
    for _ in range(200):
        obs, reward, terminated, truncated, info = env.step(policy.predict(obs)[0])
        assert INFO_KEYS <= info.keys() and set(info["rewards"]) == {"step", "progress", "comfort", "gap", "event"}
        assert reward == pytest.approx(0.1 * sum(info["rewards"].values()))
        if terminated or truncated:
            break
        np.testing.assert_allclose(obs, brute_force(), atol=1e-4)
        checked += int(np.any(obs[1:] != 0))
        rows = obs[1:][np.any(obs[1:] != 0, axis=1)].astype(np.float64)
        ahead, behind = same_lane_gaps(rows)
        assert info["rewards"]["gap"] == pytest.approx(gap_penalty(ahead) + gap_penalty(behind), abs=1e-3)
        gaps_seen += int(info["rewards"]["gap"] < 0)
    assert checked > 50 and gaps_seen > 0  # neighbours were really observed, some closer than 20 m
    # after a reset (simulation.load) the context subscription is renewed
    obs, _ = env.reset(seed=4)
    for _ in range(80):
        obs, *_ = env.step(np.array([1.0, 0.0]))
    np.testing.assert_allclose(obs, brute_force(), atol=1e-4)
    assert np.any(obs[1:] != 0)


def test_lane_centres_from_libsumo(make_env) -> None:
    env = make_env("easy")
    env.reset(seed=0)
    for k in range(6):
        shape = np.array(ls.lane.getShape(f"merge_{k}"))
        np.testing.assert_allclose(shape, [[107.0, 3.2 * k], [383.0, 3.2 * k]], atol=1e-6)
    for j in range(5):
        np.testing.assert_allclose(np.array(ls.lane.getShape(f"upstream_{j}"))[:, 1], 3.2 * (j + 1), atol=1e-6)
        np.testing.assert_allclose(np.array(ls.lane.getShape(f"downstream_{j}"))[:, 1], 3.2 * (j + 1), atol=1e-6)
    assert [link[0] for link in ls.lane.getLinks("merge_0")] == []  # dead end
    assert ls.lane.getMaxSpeed("merge_3") == 60.0  # config speed_limit (the release's), over the file's 30
    env.close()
    env = make_env("easy", config={"speed_limit": None, "warmup_s": 20.0, "warm_state_buckets": 1})
    env.reset(seed=0)
    assert ls.lane.getMaxSpeed("merge_3") == 30.0 and ls.lane.getMaxSpeed("downstream_0") == 30.0


# ----------------------------------------------------------------------------- seeding
def _rollout(env, seed: int | None, actions: np.ndarray) -> tuple[list[np.ndarray], list[float]]:
    obs, _ = env.reset(seed=seed)
    out, rewards = [obs], []
    for a in actions:
        obs, r, te, tr, _ = env.step(a)
        out.append(obs)
        rewards.append(r)
        if te or tr:
            break
    return out, rewards


def test_same_seed_same_episode_different_seed_different_traffic(make_env) -> None:
    env = make_env("hard")
    actions = np.random.default_rng(1).uniform([-1, -1.5], [3, 1.5], size=(150, 2)).astype(np.float32)
    a_obs, a_rew = _rollout(env, 11, actions)
    b_obs, b_rew = _rollout(env, 11, actions)
    assert len(a_obs) == len(b_obs) and a_rew == b_rew
    for x, y in zip(a_obs, b_obs):
        np.testing.assert_array_equal(x, y)
    c_obs, _ = _rollout(env, 12, actions)
    assert not np.array_equal(a_obs[0], c_obs[0])
    assert env.unwrapped.warm_bucket is None  # the paper's road: no saved states, a SUMO seed per episode
    # reset without a seed continues the stream: reproducible from the first seed, yet a new episode
    first, _ = env.reset(seed=11)
    nxt, _ = env.reset()
    env.reset(seed=11)
    again, _ = env.reset()
    np.testing.assert_array_equal(nxt, again)
    assert not np.array_equal(first, nxt)


def test_driver_profiles_applied_at_departure(make_env) -> None:
    env = make_env("hard")
    env.reset(seed=5)
    for _ in range(100):
        env.step(np.zeros(2, dtype=np.float32))
    seen = {"f_0": 0, "f_1": 0, "f_2": 0}
    for vid in ls.vehicle.getIDList():
        flow = vid.split(".")[0]
        tau, vmax, mode = ls.vehicle.getTau(vid), ls.vehicle.getMaxSpeed(vid), ls.vehicle.getSpeedMode(vid)
        if flow == "f_1":
            assert 0.1 <= tau <= 0.7 and 10.0 <= vmax <= 13.0 and mode == 32
        elif flow == "f_2":
            assert 0.6 <= tau <= 0.8 and 8.0 <= vmax <= 11.0 and mode == 31
        elif flow == "f_0":
            assert tau == 1.0 and vmax == 60.0 and mode == 31
        seen[flow] = seen.get(flow, 0) + 1
    assert min(seen["f_0"], seen["f_1"], seen["f_2"]) >= 2


# ----------------------------------------------------------------------------- ego physics, lane changes, events
def test_speed_update_is_exact_and_capped(make_env) -> None:
    env = make_env("easy")
    obs, _ = env.reset(seed=0)
    speeds = [float(obs[0, 2])]
    for _ in range(60):
        obs, _, te, tr, info = env.step(np.array([100.0, 0.0]))  # out of range: clipped to +5
        speeds.append(info["speed"])
    steps = np.diff(speeds)
    assert np.allclose(steps[:44], 0.5) and max(speeds) == pytest.approx(32.0)  # 10 -> 32 m/s, then capped
    assert info["acceleration"] == pytest.approx(0.0)
    for _ in range(10):
        _, _, _, _, info = env.step(np.array([-5.0, 0.0]))
    assert info["speed"] == pytest.approx(27.0) and info["acceleration"] == pytest.approx(-5.0)


def test_bad_actions_raise(make_env) -> None:
    env = make_env("easy")
    env.reset(seed=0)
    for bad in ([np.nan, 0.0], [0.0, np.inf], [1.0, 2.0, 3.0], [[1.0, 2.0]], 1.0):
        with pytest.raises(ValueError, match="action"):
            env.step(np.array(bad))


def test_lane_change_mapping(make_env) -> None:
    env = make_env("easy", config={"ego_time_limit_s": 30.0, "demand_vph": [0, 0, 0, 0, 0]})  # empty road
    env.reset(seed=4)
    _, _, _, _, info = env.step(np.array([0.0, 5.0]))  # LEFT on the ramp: ignored, still penalised
    assert info["lane"] == -1 and info["event"] == "lane_change" and info["rewards"]["event"] == -5.0
    while info["x"] < 120.0:
        _, _, _, _, info = env.step(np.array([5.0, 0.0]))
    assert info["lane"] == 0 and not info["merged"]
    _, _, _, _, info = env.step(np.array([0.0, 1.6]))  # inside the keep third
    assert info["lane"] == 0 and info["event"] is None
    _, _, _, _, info = env.step(np.array([0.0, 1.7]))  # LEFT (> 5/3): acceleration lane -> lane 1
    assert info["lane"] == 1 and info["merged"] and info["event"] == "merge" and info["rewards"]["event"] == 500.0
    _, _, _, _, info = env.step(np.array([0.0, -5.0]))  # RIGHT back into the acceleration lane: refused
    assert info["lane"] == 1 and info["event"] == "lane_change"
    for lane in (2, 3, 4, 5, 5):  # up to the leftmost lane, then refused
        _, _, _, _, info = env.step(np.array([0.0, 5.0]))
        assert info["lane"] == lane and info["event"] == "lane_change"  # merge reward only once
    while info["x"] < spec.MERGE_END_X + 5:
        _, _, _, _, info = env.step(np.array([0.0, 0.0]))
    assert info["lane"] == 5  # downstream lane 4 = merge-section numbering 5
    _, _, _, _, info = env.step(np.array([0.0, -5.0]))
    assert info["lane"] == 4


def test_keep_lane_hits_dead_end_and_the_emergency_stop_ends_it(make_env) -> None:
    env = make_env("easy", config={"ego_time_limit_s": 30.0})
    infos, rewards, terminated, truncated = run_episode(env, KeepLanePolicy(target_speed=20.0), seed=2)
    assert terminated and not truncated and infos[-1]["outcome"] == "no_merge"  # the release's rule
    assert infos[-1]["event"] == "emergency_stop" and infos[-1]["x"] == pytest.approx(spec.MERGE_END_X)


def test_keep_lane_hits_dead_end_and_times_out(make_env) -> None:
    env = make_env("easy", config={"ego_time_limit_s": 30.0, "emergency_stop_terminates": False})
    entry = env.reset(seed=2)[1]["entry_time"]
    infos, rewards, terminated, truncated = run_episode(env, KeepLanePolicy(target_speed=20.0), seed=2)
    assert truncated and not terminated and infos[-1]["outcome"] == "no_merge"
    # the ego gets ego_time_limit_s, counted from its entry
    assert infos[-1]["time"] == pytest.approx(entry + 30.0) and infos[-1]["event"] == "timeout"
    events = [i["event"] for i in infos]
    stop = events.index("emergency_stop")  # 20 m/s -> 0 at the dead end, without terminating
    assert infos[stop]["x"] == pytest.approx(spec.MERGE_END_X) and infos[stop]["speed"] == 0.0
    assert infos[stop]["rewards"]["event"] == -1000.0 and events.count("emergency_stop") == 1
    assert not any(i["merged"] for i in infos)


def test_timeout_not_masked_by_last_step_lane_change(make_env) -> None:
    env = make_env("easy", config={"ego_time_limit_s": 2.0})
    env.reset(seed=0)
    while True:
        _, r, te, tr, info = env.step(np.array([0.0, -5.0]))  # a lane-change command every step
        if te or tr:
            break
    assert tr and info["event"] == "timeout" and info["rewards"]["event"] == -1000.0


def test_timeout_terminates_option_ends_the_limit_for_good(make_env) -> None:
    env = make_env("easy", config={"ego_time_limit_s": 2.0, "timeout_terminates": True})
    entry = env.reset(seed=0)[1]["entry_time"]
    while True:
        _, r, te, tr, info = env.step(np.array([0.0, 0.0]))
        if te or tr:
            break
    # the ego's 2 s end as a terminal timeout (not bootstrapped), charged like the paper's truncation
    assert te and not tr and info["time"] == pytest.approx(entry + 2.0)
    assert info["event"] == "timeout" and info["outcome"] == "no_merge"
    assert info["rewards"]["event"] == -1000.0 and info["idle_end"] is False


def test_idle_limit_ends_an_episode_standing_still(make_env) -> None:
    env = make_env("easy", config={"idle_limit_s": 2.0})
    env.reset(seed=0)
    infos = []
    while True:
        _, r, te, tr, info = env.step(np.array([-5.0, 0.0]))  # brake to a stand on the ramp, then stay
        infos.append(info)
        if te or tr:
            break
    stopped = next(i for i, inf in enumerate(infos) if inf["speed"] < 0.1)  # 10 m/s -> 0 in 2 s
    assert te and not tr and info["idle_end"] and info["outcome"] == "no_merge" and info["event"] == "timeout"
    assert len(infos) - stopped == 20  # 2 s standing still, counted from the first step below 0.1 m/s
    assert info["rewards"]["event"] == -1000.0
    paper = make_env("easy", config={"ego_time_limit_s": 6.0, "backend": "traci"})  # idle_limit_s = 0: never
    paper.reset(seed=0)
    for _ in range(len(infos) + 5):
        _, _, te, tr, info = paper.step(np.array([-5.0, 0.0]))
        assert not te and not tr, "the paper's MDP has no idle rule"


def test_gap_merge_succeeds_in_easy(make_env) -> None:
    env = make_env("easy")
    outcomes, returns = [], []
    for seed in range(10):
        infos, rewards, terminated, _ = run_episode(env, GapMergePolicy(target_speed=20.0), seed=100 + seed)
        outcomes.append(infos[-1]["outcome"])
        returns.append(sum(rewards))
        if infos[-1]["outcome"] == "success":
            assert terminated and infos[-1]["event"] == "goal" and infos[-1]["x"] >= spec.ROAD_END_X - 1.0
            assert [i["event"] for i in infos].count("merge") == 1
    assert outcomes.count("success") >= 8, outcomes
    # merge and goal events (+100 after scaling) dominate; on the filled road the gap penalty costs more
    # than on the release's filling one, so the clean success of test_scenario (about 180) is an upper end
    assert 140 < max(returns) < 200


def test_cut_in_collides_in_hard(make_env) -> None:
    env = make_env("hard", config={"ego_time_limit_s": 20.0})
    outcomes = []
    for seed in range(6):
        infos, rewards, terminated, _ = run_episode(env, CutInPolicy(), seed=200 + seed)
        outcomes.append(infos[-1]["outcome"])
        if infos[-1]["outcome"] == "collision":
            assert terminated and infos[-1]["event"] == "collision" and rewards[-1] < -99.0
            hit = infos[-1]["collision"]  # SUMO's record of it: who hit whom, at what speeds
            assert hit["ego_role"] in ("collider", "victim") and hit["partner"].startswith("f_"), hit
            assert hit["ego_speed"] >= 0 and hit["partner_speed"] >= 0
        assert all("collision" not in i for i in infos[:-1])
    assert outcomes.count("collision") >= 2, outcomes


# ----------------------------------------------------------------------------- delay-layer hooks, render, vec env
def test_linear_predictor_hook(make_env) -> None:
    env = make_env("hard")
    obs, _ = env.reset(seed=1)
    pred = env.unwrapped.linear_predictor(obs, 4)
    real = np.any(obs[1:] != 0, axis=1)
    np.testing.assert_allclose(pred[1:][real, 0], obs[1:][real, 0] + 4 * 0.1 * obs[1:][real, 2], atol=1e-5)
    np.testing.assert_array_equal(pred[0], obs[0])


def test_rgb_frame(make_env) -> None:
    env = make_env("hard", render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(70):
        env.step(np.array([2.0, 0.0]))
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert frame.shape[0] >= 50 and frame.shape[1] >= 600
    red = np.all(frame == (230, 30, 30), axis=2)
    assert 10 < red.sum() < 500  # the ego, and only the ego, in red
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) >= 5  # road, borders and vehicle colours


@pytest.mark.slow
def test_subproc_vec_env_two_workers() -> None:
    from stable_baselines3.common.vec_env import SubprocVecEnv

    make = functools.partial(gym.make, f"darom:{darom.ENV_ID}", difficulty="easy", config={"ego_time_limit_s": 5.0})
    vec = SubprocVecEnv([make, make], start_method="spawn")
    try:
        vec.seed(3)
        obs = vec.reset()
        assert obs.shape == (2, 31, 3)
        for _ in range(60):
            obs, rewards, dones, infos = vec.step(np.tile([1.0, 0.0], (2, 1)).astype(np.float32))
        assert obs.shape == (2, 31, 3) and rewards.shape == (2,)
        assert not np.array_equal(obs[0, 1:], obs[1, 1:])  # different seeds, different traffic
    finally:
        vec.close()


# ----------------------------------------------------------------------------- roads
def test_roads_name_a_set_of_keys_and_keys_beside_them_win() -> None:
    from darom.scenario.config import ROADS, heldout_config, merge_config

    assert {k: merge_config()[k] for k in ROADS["paper"]} == ROADS["paper"]
    steady = merge_config({"road": "steady"})
    assert steady["warmup_s"] == 120.0 and steady["settle_max_s"] == 10.0 and steady["warm_start"] == "restore"
    assert merge_config({"road": "steady", "warmup_s": 60.0})["warmup_s"] == 60.0
    assert merge_config({"warmup_s": 30.0})["warm_start"] == "replay"  # the paper's road, a longer replay
    assert heldout_config({"road": "steady"}) == {"road": "steady", "warm_state_split": "heldout"}
    assert heldout_config({"warm_state_split": "train"})["warm_state_split"] == "train"  # said, kept


def test_paper_road_every_episode_has_its_own_traffic(make_env) -> None:
    """The release's road: the ego enters at t = 10 s into traffic from an empty road, the SUMO seed
    comes from the episode seed (not one of a few saved states), and the same seed gives the same road."""
    env = make_env("hard")
    seen = {}
    for seed in range(6):
        obs, info = env.reset(seed=seed)
        assert info["entry_time"] == pytest.approx(10.0) and info["warm_bucket"] is None
        seen[seed] = (info["sumo_seed"], obs)
        assert ls.simulation.getTime() == pytest.approx(10.1)
        # traffic started at t = 0 on an empty road: no mainline vehicle has driven more than 10 s
        xs = [ls.vehicle.getPosition(v)[0] for v in ls.vehicle.getIDList() if v != "ego"]
        assert xs and max(xs) < 10.1 * 60.0
    assert len({s for s, _ in seen.values()}) == 6
    obs, info = env.reset(seed=3)
    assert info["sumo_seed"] == seen[3][0]
    np.testing.assert_array_equal(obs, seen[3][1])


def test_steady_road_heldout_buckets_are_not_trainings(make_env, tmp_path) -> None:
    cfg = {"road": "steady", "warmup_s": 20.0, "settle_max_s": 0.0, "warm_state_buckets": 2,
           "warm_state_dir": str(tmp_path)}
    train = make_env("easy", config=cfg)
    buckets = {train.reset(seed=s)[1]["warm_bucket"] for s in range(8)}
    train.close()
    held = make_env("easy", config={**cfg, "warm_state_split": "heldout"})
    heldout = {held.reset(seed=s)[1]["warm_bucket"] for s in range(8)}
    assert buckets == {0, 1} and heldout == {2, 3}
    assert held.reset(seed=0)[1]["entry_time"] == pytest.approx(20.0)


def test_sumo_killed_during_reset_is_restarted_then_fails_clearly(make_env, monkeypatch) -> None:
    """The TraCI SUMO process killed in the middle of reset()'s warm-up: a fresh SUMO sets up the
    same road; a SUMO that dies at every attempt ends in one RuntimeError naming the fault."""
    ref = make_env("hard", config={"backend": "traci"})
    want, _ = ref.reset(seed=5)
    ref.close()
    env = make_env("hard", config={"backend": "traci"})
    base = env.unwrapped
    env.reset(seed=1)  # a live SUMO to kill
    real_step, calls, kill_at = base._traffic_step, [0], {50}

    def step_then_kill(rng=None):
        calls[0] += 1
        if calls[0] in kill_at:
            base.sumo_process.kill()
            base.sumo_process.wait()
        return real_step(rng)

    monkeypatch.setattr(base, "_traffic_step", step_then_kill)
    first = base.sumo_process.pid
    obs, info = env.reset(seed=5)
    assert base.sumo_process.pid != first
    np.testing.assert_array_equal(obs, want)  # the same episode as without the fault
    calls[0], kill_at = 0, {50, 150, 250, 350}
    with pytest.raises(RuntimeError, match=r"SUMO failed in reset\(\) 3 times in a row .* last error: "):
        env.reset(seed=5)
    kill_at = set()
    obs, _ = env.reset(seed=5)  # and the env recovers once SUMO runs again
    np.testing.assert_array_equal(obs, want)
