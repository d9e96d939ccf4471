"""The group-sequential test behind the claims' verdicts (``docs/preregistration.md``).

A claim is a set of :class:`Comparison` s over per-training-seed values, each oriented so that the
claim says ``mean(x) - mean(y) > shift`` (two samples) or ``mean(x) > shift`` (one sample: a threshold,
or paired differences). At each interim n_k (the first n_k seeds of every row) an undecided comparison
is tested; a decided one stays decided.

- **claimed**: H0 ``mean(x) - mean(y) <= shift`` rejected at α/K (K looks, :func:`look_level`);
- **against**: the opposite (H0 ``>= shift``) rejected, or, with an ``equivalence`` margin e, both
  ``d >= e`` and ``d <= -e`` rejected (TOST), at α/(K·m) for m comparisons (:func:`against_level`).

The claim is **reproduced** when every comparison is claimed (an intersection-union test), **not
reproduced** when one is against; else it waits for the next interim, and at the last one it is
**inconclusive**, with the seeds per row a decision would need (:func:`seeds_needed`).

Two samples: a permutation test of the difference of the means (exact over every split when there
are at most ``exact_limit`` splits, else ``permutations`` random ones from a seeded generator, with
p = (1 + #{≥}) / (1 + B)). One sample: a one-sided Student-t test (scipy). Non-inferiority and
equivalence shift x by the margin first (exact under a location shift).
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Sequence

import numpy as np

CLAIMED, AGAINST, EQUIVALENT, OPEN = "claimed", "against", "equivalent", "open"


def look_level(alpha: float, looks: int) -> float:
    """The level of one look of a "claimed" test: α split evenly (Bonferroni) across the K looks."""
    return alpha / looks


def against_level(alpha: float, looks: int, comparisons: int) -> float:
    """The level of one look of an "against" test: α split across K looks and m comparisons."""
    return alpha / (looks * comparisons)


@lru_cache(maxsize=32)
def _splits(nx: int, ny: int) -> np.ndarray:
    """Every way to choose which nx of the nx + ny pooled values are "x" (a boolean matrix)."""
    n = nx + ny
    out = np.zeros((math.comb(n, nx), n), dtype=bool)
    for i, idx in enumerate(itertools.combinations(range(n), nx)):
        out[i, list(idx)] = True
    return out


def p_greater(x: Sequence[float], y: Sequence[float] | None = None, shift: float = 0.0, exact_limit: int = 20000,
              permutations: int = 9999, seed: int = 0) -> float:
    """One-sided p-value of H0 ``mean(x) - mean(y) <= shift`` (or ``mean(x) <= shift`` without ``y``).

    :param x: per-seed values of the side claimed higher
    :param y: per-seed values of the other side (``None``: one-sample Student-t against ``shift``)
    :param shift: the bound of the difference (a margin)
    :param exact_limit: enumerate every split when there are at most this many
    :param permutations: random splits otherwise (B), drawn with ``seed``
    """
    x = np.asarray(x, dtype=float)
    if y is None:
        return _t_greater(x, shift)
    y = np.asarray(y, dtype=float)
    pooled = np.concatenate([x - shift, y])
    nx, n = len(x), len(x) + len(y)
    observed = (x - shift).mean() - y.mean()
    total, tol = pooled.sum(), 1e-9 * (1.0 + np.abs(pooled).max())
    if math.comb(n, nx) <= exact_limit:
        sx = _splits(nx, n - nx) @ pooled
        stats = sx / nx - (total - sx) / (n - nx)
        return float(np.mean(stats >= observed - tol))
    rng = np.random.default_rng(seed)
    order = np.argsort(rng.random((permutations, n)), axis=1)
    sx = pooled[order[:, :nx]].sum(axis=1)
    stats = sx / nx - (total - sx) / (n - nx)
    return float((1 + np.sum(stats >= observed - tol)) / (1 + permutations))


def p_less(x: Sequence[float], y: Sequence[float] | None = None, shift: float = 0.0, **kwargs: int) -> float:
    """One-sided p-value of H0 ``mean(x) - mean(y) >= shift`` (or ``mean(x) >= shift``)."""
    if y is None:
        return p_greater(-np.asarray(x, dtype=float), None, -shift)
    return p_greater(y, x, -shift, **kwargs)


def _t_greater(x: np.ndarray, shift: float) -> float:
    from scipy.stats import t

    sd = float(x.std(ddof=1)) if len(x) > 1 else 0.0
    if sd == 0.0:  # no spread: decided by the mean
        return 0.0 if x.mean() > shift else 1.0
    return float(t.sf((x.mean() - shift) / (sd / math.sqrt(len(x))), len(x) - 1))


@dataclass(frozen=True)
class Comparison:
    """One comparison of a claim, oriented so that the claim says ``mean(x) - mean(y) > shift``.

    :param label: how the claims table names it, e.g. ``"S(DAROM-GRU) > S(No Encoder)"``
    :param x: per-seed values (seed order) of the side claimed higher (oriented: negate a "lower is better")
    :param y: the other side's (``None``: one sample, a threshold or paired differences)
    :param shift: the bound (0 for superiority, −margin for non-inferiority, the threshold for one sample)
    :param equivalence: e > 0: ``|mean(x) - mean(y)| < e`` shown also counts against the claim
    """

    label: str
    x: tuple[float, ...]
    y: tuple[float, ...] | None = None
    shift: float = 0.0
    equivalence: float = 0.0

    @property
    def n(self) -> int:
        """The seeds both sides have."""
        return min(len(self.x), len(self.y)) if self.y is not None else len(self.x)


@dataclass
class Outcome:
    """What the procedure decided about one comparison: the decision, at which look (1-based) and n."""

    label: str
    decision: str = OPEN
    look: int | None = None
    n: int = 0
    p_claimed: float = float("nan")
    p_against: float = float("nan")
    effect: float = float("nan")  # mean(x) - mean(y) - shift at the last look tested
    seeds: int | None = None  # the seeds per row a decision would need (undecided at the last look)


@dataclass
class Decision:
    """A claim's decision: ``reproduced``, ``not reproduced``, ``pending``, ``open`` or ``inconclusive``."""

    verdict: str
    look: int | None
    n: int
    outcomes: list[Outcome] = field(default_factory=list)
    seeds: int | None = None


def _test(c: Comparison, n: int, claimed_level: float, against: float, exact_limit: int, permutations: int,
          seed: int) -> Outcome:
    x = np.asarray(c.x[:n], dtype=float)
    y = None if c.y is None else np.asarray(c.y[:n], dtype=float)
    kw = {"exact_limit": exact_limit, "permutations": permutations, "seed": seed}
    p_claim = p_greater(x, y, c.shift, **kw)
    p_opp = p_less(x, y, c.shift, **kw)
    p_eq = float("nan")
    if c.equivalence > 0 and y is not None:
        p_eq = max(p_less(x, y, c.shift + c.equivalence, **kw), p_greater(x, y, c.shift - c.equivalence, **kw))
    effect = float(x.mean() - (y.mean() if y is not None else 0.0) - c.shift)
    out = Outcome(c.label, n=n, p_claimed=p_claim, p_against=min(p_opp, p_eq) if not np.isnan(p_eq) else p_opp,
                  effect=effect)
    if p_claim <= claimed_level:
        out.decision = CLAIMED
    elif p_opp <= against:
        out.decision = AGAINST
    elif not np.isnan(p_eq) and p_eq <= against:
        out.decision = EQUIVALENT
    return out


def seeds_needed(c: Comparison, n: int, alpha: float, looks: int, comparisons: int, power: float = 0.8) -> int | None:
    """The seeds per row at which the comparison would be decided with ``power`` at the effect observed on
    its first ``n`` seeds: n = k·(z(1−a) + z(power))²·σ²/δ² (normal approximation; k = 2 for two samples, 1
    for one; σ the pooled per-seed sd; δ the observed distance from the nearest bound, a its test's level).
    ``None`` when no bound is in reach (no spread and no distance)."""
    from scipy.stats import norm

    x = np.asarray(c.x[:n], dtype=float)
    y = None if c.y is None else np.asarray(c.y[:n], dtype=float)
    k = 1 if y is None else 2
    sd = float(np.sqrt((x.var(ddof=1) + (y.var(ddof=1) if y is not None else x.var(ddof=1))) / 2)) if n > 1 else 0.0
    d = float(x.mean() - (y.mean() if y is not None else 0.0) - c.shift)
    candidates = []  # (distance to the bound, level of that test)
    if d > 0:
        candidates.append((d, look_level(alpha, looks)))
    elif d < 0:
        candidates.append((-d, against_level(alpha, looks, comparisons)))
    if c.equivalence > 0 and abs(d) < c.equivalence:
        candidates.append((c.equivalence - abs(d), against_level(alpha, looks, comparisons)))
    needs = [math.ceil(k * (norm.ppf(1 - a) + norm.ppf(power)) ** 2 * sd ** 2 / dist ** 2)
             for dist, a in candidates if dist > 0 and sd > 0]
    return max(min(needs), n + 1) if needs else None


def decide(comparisons: Sequence[Comparison], interims: Sequence[int] = (5, 10), alpha: float = 0.05,
           power: float = 0.8, exact_limit: int = 20000, permutations: int = 9999, seed: int = 0) -> Decision:
    """Run the group-sequential procedure (module docstring) over the looks the data reach.

    :param comparisons: the claim's comparisons (the seeds of every side in seed order)
    :param interims: the seeds per row at each look (n_1 < n_2 < ...)
    :param alpha: the family-wise error of the claim
    :return: the verdict with the look and n that decided it (or the last look reached), per comparison
    """
    n_have = min(c.n for c in comparisons)
    looks, m = len(interims), len(comparisons)
    outcomes = [Outcome(c.label) for c in comparisons]
    if n_have < interims[0]:
        return Decision(f"pending (first interim at n = {interims[0]})", None, n_have, outcomes)
    reached = [k for k, n_k in enumerate(interims, 1) if n_k <= n_have]
    for k in reached:
        n_k = interims[k - 1]
        for i, c in enumerate(comparisons):
            if outcomes[i].decision == OPEN:
                outcomes[i] = _test(c, n_k, look_level(alpha, looks), against_level(alpha, looks, m),
                                    exact_limit, permutations, seed + 1000 * k + i)
                if outcomes[i].decision != OPEN:
                    outcomes[i].look = k
        if any(o.decision in (AGAINST, EQUIVALENT) for o in outcomes):
            return Decision("not reproduced", k, n_k, outcomes)
        if all(o.decision == CLAIMED for o in outcomes):
            return Decision("reproduced", k, n_k, outcomes)
    k = reached[-1]
    if k < looks:
        return Decision(f"open (next interim at n = {interims[k]})", k, interims[k - 1], outcomes)
    for c, o in zip(comparisons, outcomes):
        if o.decision == OPEN:
            o.seeds = seeds_needed(c, interims[-1], alpha, looks, m, power)
    need = [o.seeds for o in outcomes if o.decision == OPEN]
    seeds = None if any(s is None for s in need) else max(need)
    return Decision("inconclusive", k, interims[-1], outcomes, seeds)
