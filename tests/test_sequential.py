"""The group-sequential procedure of darom.results.sequential, by simulation: under the null its
family-wise error stays at or below α across both interims; a large effect stops at the first interim;
an effect at the equivalence margin is not called "not reproduced" more often than α."""
import numpy as np
import pytest

from darom.results import claims, sequential
from darom.results.sequential import Comparison, decide, p_greater

EXPERIMENTS = 2000


def _at_most_alpha(rate, experiments=EXPERIMENTS):
    """The simulated error rate is at or below α, within two binomial standard errors of α (the
    simulation's own noise: ±0.005 at 2000 experiments; a procedure without the split makes ~0.09)."""
    return rate <= claims.ALPHA + 2 * np.sqrt(claims.ALPHA * (1 - claims.ALPHA) / experiments)
FAST = {"permutations": 199, "alpha": claims.ALPHA, "interims": claims.INTERIMS}


def _rates(rng, p, n, episodes=34):
    """Per-seed success rates (%): each seed's true rate drawn around p (between-seed spread), then episodes."""
    q = np.clip(rng.beta(8 * p, 8 * (1 - p), size=n), 0, 1)
    return 100.0 * rng.binomial(episodes, q) / episodes


def _verdicts(make, experiments=EXPERIMENTS):
    rng = np.random.default_rng(12345)
    return [decide(make(rng), seed=i, **FAST) for i in range(experiments)]


def test_permutation_p_is_exact_at_five_seeds():
    # 5 vs 5 completely separated: the smallest one-sided p of the exact test is 1/252
    assert p_greater([9, 8, 7, 6, 5], [4, 3, 2, 1, 0]) == pytest.approx(1 / 252)
    assert p_greater([0, 1, 2, 3, 4], [5, 6, 7, 8, 9]) == 1.0


def test_fwer_under_the_null_pairwise_at_most_alpha():
    """Two rows with the same distribution of per-seed success rates: "reproduced" (or the opposite) is a
    false decision; its rate over 2000 simulated 10-seed experiments stays at or below α."""
    def make(rng):
        return [Comparison("S(A) > S(B)", tuple(_rates(rng, 0.6, 10)), tuple(_rates(rng, 0.6, 10)),
                           equivalence=claims.EQUIVALENCE["success_rate"])]
    verdicts = _verdicts(make)
    false = np.mean([v.verdict == "reproduced" for v in verdicts])
    assert _at_most_alpha(false), false
    assert 0.005 < false  # the test is not vacuous: it does reject sometimes


def test_fwer_under_the_null_threshold_at_most_alpha():
    """Claim 1's test (one sample, Student-t) with the true mean exactly at the bar."""
    def make(rng):
        return [Comparison("S > 95", tuple(rng.normal(95.0, 3.0, 10)), shift=claims.NEARLY_ALL)]
    false = np.mean([v.verdict == "reproduced" for v in _verdicts(make, 10000)])
    assert 0.005 < false and _at_most_alpha(false, 10000), false


def test_true_claim_at_the_margin_is_rarely_refuted():
    """A difference of exactly the equivalence margin (normal per-seed values, four comparisons): "not
    reproduced" (opposite or inside the margin) is a false decision; at most α."""
    e = claims.EQUIVALENCE["success_rate"]

    def make(rng):
        return [Comparison(f"c{j}", tuple(rng.normal(50 + e, 4.0, 10)), tuple(rng.normal(50, 4.0, 10)),
                           equivalence=e) for j in range(4)]
    false = np.mean([v.verdict == "not reproduced" for v in _verdicts(make, 500)])
    assert _at_most_alpha(false, 500), false


def test_large_effect_is_decided_at_the_first_interim():
    rng = np.random.default_rng(0)
    comps = [Comparison("S(A) > S(B)", tuple(_rates(rng, 0.97, 10)), tuple(_rates(rng, 0.2, 10)),
                     equivalence=5.0),
             Comparison("S > 90", tuple(rng.normal(99.0, 0.5, 10)), shift=90.0)]
    d = decide(comps)
    assert d.verdict == "reproduced" and d.look == 1 and d.n == claims.INTERIMS[0]
    rng = np.random.default_rng(1)  # the same the other way round: the opposite shown at the first look
    d = decide([Comparison("S(A) > S(B)", tuple(_rates(rng, 0.2, 10)), tuple(_rates(rng, 0.97, 10)))])
    assert d.verdict == "not reproduced" and d.look == 1


def test_pending_open_and_inconclusive_with_the_seeds_needed():
    rng = np.random.default_rng(2)
    a, b = _rates(rng, 0.7, 10), _rates(rng, 0.65, 10)
    assert decide([Comparison("c", tuple(a[:3]), tuple(b[:3]))]).verdict == "pending (first interim at n = 5)"
    assert decide([Comparison("c", tuple(a[:7]), tuple(b[:7]))]).verdict == "open (next interim at n = 10)"
    a, b = np.array([70.0, 80, 60, 90, 75, 65, 85, 70, 80, 72]), np.array([66.0, 75, 62, 84, 70, 68, 80, 64, 78, 70])
    d = decide([Comparison("c", tuple(a), tuple(b))])
    assert d.verdict == "inconclusive" and d.look == 2
    # the seeds the normal approximation gives: 2·(z(0.975) + z(0.8))²·σ²/δ²
    from scipy.stats import norm
    sd2, delta = (a.var(ddof=1) + b.var(ddof=1)) / 2, a.mean() - b.mean()
    expected = int(np.ceil(2 * (norm.ppf(1 - claims.ALPHA / 2) + norm.ppf(0.8)) ** 2 * sd2 / delta ** 2))
    assert d.seeds == expected > 10


def test_levels_split_alpha():
    assert sequential.look_level(0.05, 2) == 0.025 and sequential.against_level(0.05, 2, 4) == 0.00625
