"""RandomDelayWrapper: the random-delay MDP semantics (paper Definition 1, REFERENCE),
views, noise/loss, checkers, vectorised use, bad input.

Indexing used throughout: ``reset()`` gives x_0 from s_0 (received at once, no delay
drawn); the (t+1)-th ``step(a_t)`` gives x_(t+1) from s_(t+1), whose delay d_(t+1) is
the (t+1)-th profile draw. FakeMergeEnv's s_t has dx = t in every neighbour row, so
o[1, 0] tells which state was received.
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from darom.delay import VIEWS, AugmentedLayout, RandomDelayWrapper, sample_delays
from fakes import FakeMergeEnv, RecordObs

PAPER_DELAYS = [0, 1, 0, 5, 4, 2, 1, 0]  # d_1..d_8 of the paper's Table "augmented state"


def action(t: int) -> np.ndarray:
    """a_t used by the tests: [0.5 t, -0.5 t] (inside [-5, 5] for t <= 10), wraps mod 10."""
    t = t % 10
    return np.array([0.5 * t, -0.5 * t], dtype=np.float32)


def run(env: RandomDelayWrapper, steps: int, seed: int = 0):
    """Roll out with a_t = action(t); yield (t, o_t, u_t, ω_t, info) for t = 0..steps."""
    x, info = env.reset(seed=seed)
    o, u, w = env.layout.split(x)
    yield 0, o, u, w, info
    for t in range(steps):
        x, _, _, _, info = env.step(action(t))
        assert env.observation_space.contains(x)
        o, u, w = env.layout.split(x)
        yield t + 1, o, u, w, info


def test_paper_example_table() -> None:
    """The paper's 8-step example, t = 1..8 = steps 1..8 after reset (s_0 is extra).

    Expected values follow the definitions (REFERENCE): the paper's table has o_7 = s_4,
    ω_7 = 3, which cannot be, since s_4 (d_4 = 5) arrives only at t = 9.
    """
    env = RandomDelayWrapper(FakeMergeEnv(), profile=PAPER_DELAYS, max_delay=20)
    rows = list(run(env, 8))
    got_o = [int(o[1, 0]) for _, o, _, _, _ in rows[1:]]
    got_w = [int(w) for _, _, _, w, _ in rows[1:]]
    assert got_o == [1, 1, 3, 3, 3, 3, 3, 8]
    assert got_w == [0, 1, 0, 1, 2, 3, 4, 0]
    # u_t, newest first, as the action indices k of a_k (the paper lists them oldest first)
    expected_u = [[], [1], [], [3], [4, 3], [5, 4, 3], [6, 5, 4, 3], []]
    for (t, o, u, w, info), idx in zip(rows[1:], expected_u):
        assert np.array_equal(u[:len(idx)], np.stack([action(k) for k in idx]) if idx else u[:0])
        assert not u[len(idx):].any()
        assert info["state_delay"] == PAPER_DELAYS[t - 1] and info["delay"] == int(w)
        assert info["received_step"] == int(o[1, 0]) == t - int(w)
        assert o[0, 0] == t  # ego row current


def reference_received(delays: list[int], lost: list[bool], t: int) -> int:
    """Definition: index of the most recent state s_k with k + d_k <= t (d_0 = 0), no loss."""
    return max(k for k in range(t + 1) if not lost[k] and k + delays[k] <= t)


@pytest.mark.parametrize("profile", ["uniform", "bimodal", "bursty", "triangular",
                                     "exponential", "trace"])
@pytest.mark.parametrize("max_delay", [0, 3, 20])
def test_received_state_follows_definition(profile: str, max_delay: int) -> None:
    """Property test: o_t, ω_t <= Ω_max, u_t and the ego row against the definitions."""
    rng = np.random.default_rng(max_delay)
    for episode in range(3):
        spec = (rng.integers(0, max_delay + 1, int(rng.integers(1, 40))).tolist()
                if profile == "trace" else profile)
        env = RandomDelayWrapper(FakeMergeEnv(max_steps=10_000), profile=spec, max_delay=max_delay)
        delays, last = [0], 0
        for t, o, u, w, info in run(env, 120, seed=episode):
            if t:
                delays.append(info["state_delay"])
            k = reference_received(delays, [False] * len(delays), t)
            assert int(o[1, 0]) == k and int(w) == t - k <= max_delay
            assert k >= last  # never goes back to an older state
            last = k
            assert o[0, 0] == t
            assert env.last_received[1] == int(w)
            for i in range(max_delay):
                want = action(t - 1 - i) if i < w else np.zeros(2)
                assert np.array_equal(u[i], want), (t, i, int(w))


def test_zero_delay_is_plain_env_plus_zero_buffer() -> None:
    plain = FakeMergeEnv()
    env = RandomDelayWrapper(FakeMergeEnv(), profile=[0], max_delay=20)
    s0, _ = plain.reset(seed=0)
    for t, o, u, w, info in run(env, 20):
        s = s0 if t == 0 else plain.step(action(t - 1))[0]
        assert np.array_equal(o, s) and not u.any() and w == 0 and info["delay"] == 0


@pytest.mark.parametrize("k", [1, 5, 20])
def test_constant_delay(k: int) -> None:
    env = RandomDelayWrapper(FakeMergeEnv(), profile=[k], max_delay=20)
    for t, o, u, w, _ in run(env, 40):
        want = t - k if t >= k else 0
        assert int(o[1, 0]) == want and w == t - want and o[0, 0] == t


def test_views_and_layout() -> None:
    env = FakeMergeEnv()
    sizes = {"full": 93 + 40 + 1, "delayed_only": 93, "delay": 94, "actions": 133,
             "linear_predictor": 93}
    for view in VIEWS:
        w = RandomDelayWrapper(env, profile=[2], view=view)
        assert w.layout == AugmentedLayout((31, 3), 2, 20, view)
        assert w.observation_space.shape == (sizes[view],) and w.observation_space.dtype == np.float32
        x, _ = w.reset(seed=0)
        for t in range(5):
            x, *_ = w.step(action(t))
        o, u, omega = w.layout.split(x)
        assert (u is None) == (view not in ("full", "actions"))
        assert (omega is None) == (view not in ("full", "delay"))
        received, om = w.last_received
        assert om == 2 and received[1, 0] == 3 and received[0, 0] == 5
        if view == "linear_predictor":  # dx of row i moved forward by dv·ω·Δt = i·2·0.1
            assert np.allclose(o[1:5, 0], 3 + np.arange(1, 5) * 0.2)
            assert np.array_equal(o[1:5, 1:], received[1:5, 1:]) and not o[5:].any()
            assert np.array_equal(o[0], received[0])
        else:
            assert np.array_equal(o, received)


def test_observation_bounds() -> None:
    env = RandomDelayWrapper(FakeMergeEnv(), profile="uniform", max_delay=20)
    o_lo, u_lo, w_lo = env.layout.split(env.observation_space.low)
    o_hi, u_hi, w_hi = env.layout.split(env.observation_space.high)
    assert (o_lo == -1e4).all() and (o_hi == 1e4).all()
    assert (u_lo == -5).all() and (u_hi == 5).all() and w_lo == 0 and w_hi == 20


def test_actions_in_buffer_are_clipped_but_env_gets_raw() -> None:
    fake = FakeMergeEnv()
    env = RandomDelayWrapper(fake, profile=[3], max_delay=20)
    env.reset(seed=0)
    x, *_ = env.step(np.array([9.0, -7.0], dtype=np.float32))
    _, u, _ = env.layout.split(x)
    assert np.array_equal(u[0], [5.0, -5.0]) and np.array_equal(fake.actions[0], [9.0, -7.0])


def test_undelayed_parts() -> None:
    fake = FakeMergeEnv()
    rows = RandomDelayWrapper(fake, profile=[5], undelayed=[0, 2])
    mask = np.zeros((31, 3), dtype=bool)
    mask[3, 2] = True
    masked = RandomDelayWrapper(FakeMergeEnv(), profile=[5], undelayed=mask)
    nothing = RandomDelayWrapper(FakeMergeEnv(), profile=[5], undelayed=[])
    for w in (rows, masked, nothing):
        w.reset(seed=0)
        for t in range(8):
            w.step(action(t))
    o = rows.last_received[0]
    assert o[0, 0] == 8 and o[2, 0] == 8 and o[1, 0] == 3
    o = masked.last_received[0]
    assert o[0, 0] == 3 and o[3, 0] == 3 and o[3, 2] == 3.0  # dv of row 3 is 3 at every t
    assert nothing.last_received[0][0, 0] == 3


@pytest.mark.parametrize("bad", [[31], [-32], [0.5], np.ones((3, 3), dtype=bool)])
def test_bad_undelayed(bad) -> None:
    with pytest.raises(ValueError, match="undelayed"):
        RandomDelayWrapper(FakeMergeEnv(), undelayed=bad)


def test_noise_on_delayed_rows_only() -> None:
    std = 0.5
    env = RandomDelayWrapper(FakeMergeEnv(max_steps=5000), profile=[20], noise_std=std)
    errors, first = [], None
    for t, o, u, w, info in run(env, 2000, seed=3):
        k = info["received_step"]
        exact = FakeMergeEnv().state(k)
        assert o[0, 0] == t and np.array_equal(o[0, 1:], [0, 10])  # ego: current, exact
        assert not o[5:].any()  # padding rows stay zero
        if t <= 20:  # s_0 is held for 20 steps: the same noise each time
            first = o[1:5].copy() if first is None else first
            assert np.array_equal(o[1:5], first)
        elif t % 21 == 0:
            errors.append(o[1:5] - exact[1:5])
    err = np.concatenate(errors).ravel()
    assert abs(err.mean()) < 0.05 and err.std() == pytest.approx(std, rel=0.1)
    again = RandomDelayWrapper(FakeMergeEnv(), profile=[20], noise_std=std)
    a = [o for _, o, *_ in run(again, 30, seed=3)]
    b = [o for _, o, *_ in run(env, 30, seed=3)]
    assert all(np.array_equal(x, y) for x, y in zip(a, b))


def test_loss_keeps_omega_bounded_and_delays_unchanged() -> None:
    for seed in range(3):
        lossy = RandomDelayWrapper(FakeMergeEnv(max_steps=5000), "uniform", max_delay=10,
                                   loss_prob=0.4)
        clean = RandomDelayWrapper(FakeMergeEnv(max_steps=5000), "uniform", max_delay=10)
        delays, lost, last = [0], [False], 0
        for (t, o, u, w, info), (_, *_, info_c) in zip(run(lossy, 400, seed), run(clean, 400, seed)):
            assert info["state_delay"] == info_c["state_delay"]  # separate streams
            if t:
                delays.append(info["state_delay"])
                lost.append(info["state_lost"])
            k = int(o[1, 0])
            assert 0 <= w <= 10 and k >= last
            last = k
            if w < 10:  # no deadline delivery: exactly the definition restricted to kept states
                assert k == reference_received(delays, lost, t)
            if lost[k] and k:
                assert w == 10  # a lost state only shows up at its deadline
        assert 0.3 < np.mean(lost) < 0.5


def test_total_loss_is_constant_max_delay() -> None:
    env = RandomDelayWrapper(FakeMergeEnv(), "uniform", max_delay=4, loss_prob=1.0)
    assert [int(w) for _, _, _, w, _ in run(env, 10)] == [0, 1, 2, 3, 4, 4, 4, 4, 4, 4, 4]


def test_same_delays_as_sample_delays_and_seeded() -> None:
    env = RandomDelayWrapper(FakeMergeEnv(), "bursty")
    got = [info["state_delay"] for t, *_, info in run(env, 40, seed=9) if t]
    assert got == sample_delays("bursty", 40, seed=9).tolist()
    other = [info["state_delay"] for t, *_, info in run(env, 40, seed=10) if t]
    assert other != got


def test_merge_env_defaults_read_from_env() -> None:
    env = RandomDelayWrapper(FakeMergeEnv(), profile=[3], view="linear_predictor")
    assert env.predictor == FakeMergeEnv.linear_predictor
    with pytest.raises(RuntimeError, match="reset"):
        env.get_wrapper_attr("last_received")
    env.reset(seed=0)
    o, w = env.get_wrapper_attr("last_received")
    assert o.shape == (31, 3) and w == 0


# ------------------------------------------------------------------ Pendulum, checkers
def pendulum_predictor(o: np.ndarray, omega: int) -> np.ndarray:
    """Rotate θ forward by θdot·ω·Δt (Pendulum Δt = 0.05 s)."""
    theta = np.arctan2(o[1], o[0]) + o[2] * omega * 0.05
    return np.array([np.cos(theta), np.sin(theta), o[2]], dtype=np.float32)


def make_pendulum(view: str = "full", **kw) -> RandomDelayWrapper:
    predictor = pendulum_predictor if view == "linear_predictor" else None
    return RandomDelayWrapper(gym.make("Pendulum-v1"), view=view, predictor=predictor, **kw)


@pytest.mark.filterwarnings("ignore:.*symmetric and normalized", "ignore:.*different from the unwrapped")
@pytest.mark.parametrize("view", VIEWS)
def test_pendulum_passes_checkers(view: str) -> None:
    env = make_pendulum(view, profile="bursty", max_delay=5, noise_std=0.01, loss_prob=0.1)
    gym_check_env(env, skip_render_check=True)
    sb3_check_env(env, warn=True)
    x, _ = env.reset(seed=1)
    assert x.shape == (env.layout.size,) and env.observation_space.contains(x)


def test_pendulum_is_fully_delayed_by_default() -> None:
    env = RandomDelayWrapper(RecordObs(gym.make("Pendulum-v1")), profile=[2], max_delay=5)
    env.reset(seed=0)
    seen = [env.get_wrapper_attr("current")]
    for t in range(6):
        env.step(np.array([0.5], dtype=np.float32))
        seen.append(env.get_wrapper_attr("current"))
    o, w = env.last_received
    assert w == 2 and np.array_equal(o, seen[4])


def test_linear_predictor_needs_a_predictor() -> None:
    with pytest.raises(ValueError, match="predictor"):
        RandomDelayWrapper(gym.make("Pendulum-v1"), view="linear_predictor")


def _pendulum_factory():
    return make_pendulum("full", profile="uniform", max_delay=5)


def test_subproc_vec_env_two_workers() -> None:
    from stable_baselines3.common.vec_env import SubprocVecEnv
    vec = SubprocVecEnv([_pendulum_factory, _pendulum_factory])
    try:
        vec.seed(21)
        xs = [vec.reset()]
        actions = [np.full((2, 1), 0.1 * i, dtype=np.float32) for i in range(12)]
        infos = []
        for a in actions:
            x, _, _, info = vec.step(a)
            xs.append(x)
            infos.append(info)
    finally:
        vec.close()
    assert xs[0].shape == (2, 3 + 5 + 1)
    local = _pendulum_factory()
    x, _ = local.reset(seed=21)  # worker 0 was seeded with 21
    assert np.allclose(x, xs[0][0])
    for i, a in enumerate(actions):
        x, *_, info = local.step(a[0])
        assert np.allclose(x, xs[i + 1][0]) and info["delay"] == infos[i][0]["delay"]
    assert [i[1]["state_delay"] for i in infos] != [i[0]["state_delay"] for i in infos]


# ----------------------------------------------------------------------- bad input
@pytest.mark.parametrize("kw, match", [
    ({"max_delay": -1}, "-1"), ({"max_delay": 2.5}, "2.5"), ({"view": "raw"}, "raw"),
    ({"profile": "gaussian"}, "gaussian"), ({"profile": [0, -2]}, "-2"),
    ({"profile": [25], "max_delay": 20}, "25"), ({"loss_prob": 1.5}, "1.5"),
    ({"loss_prob": -0.1}, "-0.1"), ({"noise_std": -1.0}, "-1.0"),
    ({"noise_std": np.ones(4)}, "broadcast")])
def test_bad_input(kw: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        RandomDelayWrapper(FakeMergeEnv(), **kw)


def test_bad_spaces_and_order() -> None:
    with pytest.raises(ValueError, match="Box action"):
        RandomDelayWrapper(gym.make("CartPole-v1"))
    with pytest.raises(ValueError, match="Box observation"):
        RandomDelayWrapper(gym.make("FrozenLake-v1"))
    env = RandomDelayWrapper(FakeMergeEnv())
    with pytest.raises(RuntimeError, match="reset"):
        env.step(action(0))


# ------------------------------------------------------------------- the merge env
@pytest.mark.sumo
def test_merge_env_full_view_episode() -> None:
    menv = pytest.importorskip("darom.scenario.env", reason="darom/scenario/env.py (merge env) not written yet")
    inner = RecordObs(menv.OnRampMergeEnv())
    env = RandomDelayWrapper(inner, profile="uniform", max_delay=20, view="full")
    x, _ = env.reset(seed=0)
    steps, done = 0, False
    while not done:
        x, _, terminated, truncated, info = env.step(np.array([1.0, 0.0], dtype=np.float32))
        done = terminated or truncated
        steps += 1
        o, u, w = env.layout.split(x)
        assert env.observation_space.contains(x) and 0 <= w <= 20 and info["delay"] == w
        assert np.array_equal(o[0], inner.current[0])  # ego row never delayed
        assert not u[int(w):].any()
    assert steps > 10
    env.close()
