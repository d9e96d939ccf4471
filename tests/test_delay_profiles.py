"""Delay profiles: each distribution against its definition (REFERENCE), seeding, traces,
custom profiles and bad input."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from darom.delay import (PROFILES, DelayProfile, TraceProfile, make_profile, sample_delays)
from darom.delay.profiles import CallableProfile, delay_streams
from darom.delay.specs import draw_delay

N = 30_000
P_MIN = 1e-3  # fixed seeds: these tests are deterministic, the threshold only guards the design


def _uniform_pmf(lo: int, hi: int, omega: int) -> np.ndarray:
    pmf = np.zeros(omega + 1)
    pmf[lo:hi + 1] = 1.0 / (hi - lo + 1)
    return pmf


def _rounded_pmf(cdf, omega: int) -> np.ndarray:
    """P(clip(round(X), 0, Ω) = k) from the CDF of X."""
    edges = np.concatenate([[-np.inf], np.arange(omega) + 0.5, [np.inf]])
    return np.diff([cdf(e) for e in edges])


def expected_pmf(name: str, omega: int) -> np.ndarray:
    """The pmf of d_t on {0..Ω} as REFERENCE defines each profile."""
    if name == "uniform":
        return _uniform_pmf(0, omega, omega)
    if name == "bimodal":
        return 0.6 * _uniform_pmf(0, max(omega // 5, 1), omega) + \
            0.4 * _uniform_pmf(3 * omega // 5, omega, omega)
    if name == "triangular":
        c = omega / 2

        def tri_cdf(x: float) -> float:
            if x <= 0:
                return 0.0
            if x >= omega:
                return 1.0
            return x * x / (omega * c) if x <= c else 1 - (omega - x) ** 2 / (omega * (omega - c))
        return _rounded_pmf(tri_cdf, omega)
    if name == "exponential":
        scale = omega / 3  # the release's reading: scale = mean = Ω/3
        return _rounded_pmf(lambda x: 0.0 if x <= 0 else 1 - math.exp(-x / scale), omega)
    raise KeyError(name)


def chi2_pvalue(draws: np.ndarray, pmf: np.ndarray) -> float:
    counts = np.bincount(draws, minlength=len(pmf))
    support = pmf > 0
    assert counts[~support].sum() == 0, f"draws outside the support: {np.flatnonzero(counts * ~support)}"
    return float(stats.chisquare(counts[support], pmf[support] * len(draws)).pvalue)


@pytest.mark.parametrize("omega", [20, 7])
@pytest.mark.parametrize("name", ["uniform", "bimodal", "triangular", "exponential"])
def test_distribution_matches_definition(name: str, omega: int) -> None:
    draws = sample_delays(name, N, max_delay=omega, seed=11)
    assert draws.min() >= 0 and draws.max() <= omega
    assert chi2_pvalue(draws, expected_pmf(name, omega)) > P_MIN


def test_chi_square_has_power() -> None:
    """The check above would catch a wrong profile: uniform draws fail triangular's pmf."""
    draws = sample_delays("uniform", N, max_delay=20, seed=11)
    assert chi2_pvalue(draws, expected_pmf("triangular", 20)) < 1e-12


def test_exponential_mean_is_release_reading() -> None:
    """Scale (mean) Ω/3 ≈ 6.7 steps before rounding/clipping, not rate floor(Ω/3) (mean 1/6)."""
    draws = sample_delays("exponential", N, max_delay=20, seed=3)
    assert 6.0 < draws.mean() < 7.0
    assert (draws == 20).mean() == pytest.approx(math.exp(-19.5 / (20 / 3)), abs=0.01)


def test_bursty_regimes_stationary_fraction_and_persistence() -> None:
    omega = 20  # normal U{0..5}, congested U{10..20}: the regime is visible in d_t
    draws = sample_delays("bursty", 100_000, max_delay=omega, seed=5)
    congested = draws >= omega // 2
    assert set(np.unique(draws)) <= set(range(0, 6)) | set(range(10, 21))
    assert congested.mean() == pytest.approx(1 / 3, abs=0.03)
    prev, nxt = congested[:-1], congested[1:]
    assert nxt[prev].mean() == pytest.approx(0.9, abs=0.01)  # P(c=1 -> 1)
    assert nxt[~prev].mean() == pytest.approx(0.05, abs=0.005)  # P(c=0 -> 1)
    assert chi2_pvalue(draws[~congested], _uniform_pmf(0, 5, 5)) > P_MIN
    assert chi2_pvalue(draws[congested] - 10, _uniform_pmf(0, 10, 10)) > P_MIN


def test_bursty_starts_uncongested_at_each_reset() -> None:
    firsts = [sample_delays("bursty", 1, seed=s)[0] for s in range(200)]
    assert max(firsts) <= 5
    profile, rng = make_profile("bursty", 20), np.random.default_rng(0)
    profile.congested = True
    profile.reset(rng)
    assert profile.congested is False


@pytest.mark.parametrize("name", PROFILES)
def test_tiny_max_delay_stays_in_range(name: str) -> None:
    assert (sample_delays(name, 200, max_delay=0, seed=1) == 0).all()
    one = sample_delays(name, 2000, max_delay=1, seed=1)
    assert set(np.unique(one)) <= {0, 1}


@pytest.mark.parametrize("name", PROFILES)
def test_seeding(name: str) -> None:
    a = sample_delays(name, 300, seed=4)
    assert np.array_equal(a, sample_delays(name, 300, seed=4))
    assert not np.array_equal(a, sample_delays(name, 300, seed=5))
    assert a.dtype == np.int64 and a.shape == (300,)


def test_streams_are_independent_of_the_env_seed_stream() -> None:
    """The delay stream is not the generator gymnasium derives from the same seed."""
    ours = delay_streams(7, 3)
    env_rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(7)))
    draws = [g.integers(0, 2**31, 4).tolist() for g in ours]
    assert env_rng.integers(0, 2**31, 4).tolist() not in draws
    assert len({tuple(d) for d in draws}) == 3


def test_trace_replays_in_order_and_cycles() -> None:
    assert sample_delays([3, 0, 2], 7, max_delay=5).tolist() == [3, 0, 2, 3, 0, 2, 3]
    profile = TraceProfile([1, 2, 3], max_delay=3)
    rng = np.random.default_rng(0)
    assert [profile.sample(rng) for _ in range(2)] == [1, 2]
    profile.reset(rng)
    assert profile.sample(rng) == 1
    carry_on = TraceProfile([1, 2, 3], max_delay=3, restart_on_reset=False)
    carry_on.sample(rng)
    carry_on.reset(rng)
    assert carry_on.sample(rng) == 2


def test_latencies_in_ms_round_up_to_steps(tmp_path) -> None:
    ms = [0, 1, 99.9, 100, 100.5, 250, 300, 2000]
    expected = [0, 1, 1, 1, 2, 3, 3, 20]
    assert TraceProfile.from_latencies_ms(ms, dt=0.1).delays.tolist() == expected
    assert TraceProfile.from_latencies_ms([35], dt=0.05, max_delay=5).delays.tolist() == [1]
    path = tmp_path / "lat.csv"
    path.write_text("time_s,latency_ms\n0.0,0\n0.1,250\n0.2,\n0.3,2500\n")
    with pytest.raises(ValueError, match="25"):
        TraceProfile.from_csv(path, column="latency_ms")
    assert TraceProfile.from_csv(path, column="latency_ms", clip=True).delays.tolist() == [0, 3, 20]
    assert TraceProfile.from_csv(path, column=1, clip=True).delays.tolist() == [0, 3, 20]
    plain = tmp_path / "plain.csv"
    plain.write_text("120\n80\n")
    assert make_profile(str(plain), max_delay=20, dt=0.1).delays.tolist() == [2, 1]
    assert make_profile(plain, max_delay=20, dt=0.05).delays.tolist() == [3, 2]


class _EveryOther:
    """A custom profile with episode state: 0, k, 0, k, ... restarting at reset."""

    def __init__(self, k: int) -> None:
        self.k, self.n = k, 0

    def reset(self, rng: np.random.Generator) -> None:
        self.n = 0

    def sample(self, rng: np.random.Generator) -> int:
        self.n += 1
        return 0 if self.n % 2 else self.k


def test_custom_profiles() -> None:
    custom = _EveryOther(4)
    assert isinstance(custom, DelayProfile)
    assert make_profile(custom) is custom
    assert sample_delays(custom, 5).tolist() == [0, 4, 0, 4, 0]
    fn = make_profile(lambda rng: int(rng.integers(2, 4)), max_delay=5)
    assert isinstance(fn, CallableProfile)
    assert set(sample_delays(lambda rng: int(rng.integers(2, 4)), 200).tolist()) == {2, 3}
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="21"):
        draw_delay(make_profile(lambda rng: 21), rng, 20)
    with pytest.raises(ValueError, match="1.5"):
        draw_delay(make_profile(lambda rng: 1.5), rng, 20)
    assert draw_delay(make_profile(lambda rng: np.int64(3)), rng, 20) == 3


@pytest.mark.parametrize("bad, match", [
    ("gaussian", "uniform, bimodal, bursty, triangular, exponential"),
    (42, "42"), (None, "None")])
def test_unknown_profile(bad, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        make_profile(bad)


@pytest.mark.parametrize("max_delay", [-1, 2.5, "20", True, None])
def test_bad_max_delay(max_delay) -> None:
    with pytest.raises(ValueError, match="max_delay"):
        sample_delays("uniform", 3, max_delay=max_delay)


@pytest.mark.parametrize("trace, match", [([0, -1], "-1"), ([3, 21], "21"), ([1.5], "1.5"),
                                          ([], "empty"), (["x"], "x")])
def test_bad_trace(trace, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        TraceProfile(trace, max_delay=20)


def test_bad_latencies_and_n() -> None:
    with pytest.raises(ValueError, match="-5"):
        TraceProfile.from_latencies_ms([10, -5])
    with pytest.raises(ValueError, match="dt"):
        TraceProfile.from_latencies_ms([10], dt=0)
    with pytest.raises(ValueError, match="-2"):
        sample_delays("uniform", -2)


# ------------------------------------------------------------ the effective delay ω_t
from fractions import Fraction  # noqa: E402

from darom.delay.effective import (IID_PROFILES, delay_pmf, effective_delay_table, omega_pmf,  # noqa: E402
                                   simulate_omega)


@pytest.mark.parametrize("omega", [20, 7])
@pytest.mark.parametrize("name", IID_PROFILES)
def test_exact_delay_pmf_is_the_profiles_definition(name: str, omega: int) -> None:
    np.testing.assert_allclose(delay_pmf(name, omega), expected_pmf(name, omega), atol=1e-12)


def test_omega_pmf_by_hand_for_uniform_up_to_2() -> None:
    # d ~ U{0..2}: P(d > 0) = 2/3, P(d > 1) = 1/3 -> P(ω >= 1) = 2/3, P(ω >= 2) = 2/9
    np.testing.assert_allclose(omega_pmf(delay_pmf("uniform", 2)), [1 / 3, 4 / 9, 2 / 9])


def test_mean_omega_of_uniform_20_is_4_43_not_10() -> None:
    exact = sum(math.prod(Fraction(20 - j, 21) for j in range(k)) for k in range(1, 21))  # Σ_k P(ω >= k)
    pmf = omega_pmf(delay_pmf("uniform", 20))
    assert float(np.arange(21) @ pmf) == pytest.approx(float(exact), rel=1e-12)
    assert float(exact) == pytest.approx(4.4315, abs=1e-4)
    assert float(pmf[10:].sum()) == pytest.approx(0.04, abs=0.005)  # P(ω >= 10) about 4 %


@pytest.mark.parametrize("name", ["uniform", "triangular"])
def test_simulated_omega_matches_the_exact_law(name: str) -> None:
    d, omega = simulate_omega(name, 40_000, 20, seed=3)
    assert omega.max() <= 20 and d.mean() == pytest.approx(10.0, abs=0.15)
    assert chi2_pvalue(omega, omega_pmf(delay_pmf(name, 20))) > P_MIN


def test_simulated_omega_is_what_the_wrapper_reports() -> None:
    import gymnasium as gym

    from darom.delay import RandomDelayWrapper

    env = RandomDelayWrapper(gym.make("Pendulum-v1"), "bursty", max_delay=20, dt=0.05)
    env.reset(seed=9)
    reported = [env.step(env.action_space.sample())[4]["delay"] for _ in range(150)]
    _, omega = simulate_omega("bursty", 150, 20, seed=9, burn_in=0)
    assert reported == omega.tolist()


def test_effective_delay_table_covers_every_profile() -> None:
    rows = {r["profile"]: r for r in effective_delay_table(20, n=20_000)}
    assert list(rows) == list(PROFILES)
    assert rows["bursty"]["mean_omega_exact"] is None
    for name in IID_PROFILES:
        assert rows[name]["mean_omega"] == pytest.approx(rows[name]["mean_omega_exact"], abs=0.2)
    assert all(r["mean_omega"] < r["mean_d"] for r in rows.values())


def test_effective_delay_bad_input() -> None:
    with pytest.raises(ValueError, match="bursty is not i.i.d."):
        delay_pmf("bursty", 20)
    with pytest.raises(ValueError, match="sum to 1"):
        omega_pmf([0.5, 0.2])
