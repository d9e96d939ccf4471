"""The effective delay ω_t: how old the agent's observation really is.

d_t is the delay of *state* s_t; ω_t is the age of the freshest state that has
arrived by step t (:mod:`darom.delay.channel`). Any of the last ω_t states
arriving early enough cuts ω_t short, so ω_t is much smaller than d_t on
average: under d ~ U{0..20}, E[d] = 10 steps but E[ω] is about 4.4 steps.

Exact law for i.i.d. delays in steady state (t >= Ω_max). ω_t >= k exactly
when none of s_t, s_(t-1), ..., s_(t-k+1) has arrived, and s_(t-j) has arrived
iff d_(t-j) <= j, so

    P(ω_t >= k) = prod_{j=0}^{k-1} P(d > j),   k = 1..Ω_max,   P(ω_t > Ω_max) = 0.

:func:`omega_pmf` evaluates it from the pmf of d (:func:`delay_pmf` gives the
exact pmf of the four i.i.d. named profiles); :func:`simulate_omega` runs the
wrapper's own :class:`~darom.delay.channel.DelayChannel` for any profile
(bursty's Markov chain included, whose ω has no such product form).
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from darom.delay.channel import DelayChannel
from darom.delay.profiles import PROFILES, check_max_delay
from darom.delay.specs import sample_delays

IID_PROFILES: tuple[str, ...] = ("uniform", "bimodal", "triangular", "exponential")


def delay_pmf(name: str, max_delay: int) -> np.ndarray:
    """Exact pmf of d_t (steps 0..Ω_max) of an i.i.d. named profile.

    :param name: one of :data:`IID_PROFILES` (bursty is Markov: use :func:`simulate_omega`)
    :param max_delay: Ω_max in steps
    :return: (Ω_max + 1,) probabilities summing to 1
    """
    omega = check_max_delay(max_delay)
    k = np.arange(omega + 1)
    if name == "uniform":
        p = np.full(omega + 1, 1.0 / (omega + 1))
    elif name == "bimodal":  # p = 0.6: U{0..g}, g = max(floor(Ω/5), 1) (clipped to Ω); else U{floor(3Ω/5)..Ω}
        g = max(omega // 5, 1)
        good = np.bincount(np.minimum(np.arange(g + 1), omega), minlength=omega + 1) / (g + 1.0)
        lo_bad = (3 * omega) // 5
        bad = np.where(k >= lo_bad, 1.0 / (omega - lo_bad + 1), 0.0)
        p = 0.6 * good + 0.4 * bad
    elif name == "triangular":
        if omega == 0:
            return np.ones(1)
        p = np.diff(_triangular_cdf(np.concatenate(([-np.inf], k[:-1] + 0.5, [np.inf])), omega))
    elif name == "exponential":
        if omega == 0:
            return np.ones(1)
        scale = omega / 3.0
        edges = np.concatenate(([0.0], k[:-1] + 0.5))  # rint: [k - 0.5, k + 0.5); the tail piles up at Ω
        p = np.exp(-edges / scale) - np.concatenate((np.exp(-edges[1:] / scale), [0.0]))
    else:
        raise ValueError(f"no exact pmf for delay profile {name!r}; allowed: {', '.join(IID_PROFILES)} "
                         f"(bursty is not i.i.d.: use simulate_omega)")
    return p / p.sum()


def _triangular_cdf(x: np.ndarray, omega: int) -> np.ndarray:
    """CDF of Triangular(0, Ω/2, Ω) at x."""
    c = omega / 2.0
    x = np.clip(x, 0.0, float(omega))
    return np.where(x <= c, x * x / (omega * c), 1.0 - (omega - x) ** 2 / (omega * (omega - c)))


def omega_pmf(d_pmf: np.ndarray) -> np.ndarray:
    """Exact steady-state pmf of ω_t for i.i.d. delays with pmf ``d_pmf``.

    :param d_pmf: (Ω_max + 1,) pmf of d_t over 0..Ω_max
    :return: (Ω_max + 1,) pmf of ω_t: P(ω >= k) = prod_{j<k} P(d > j)
    """
    p = np.asarray(d_pmf, dtype=np.float64).reshape(-1)
    if p.size == 0 or np.any(p < 0) or not math.isclose(float(p.sum()), 1.0, abs_tol=1e-9):
        raise ValueError(f"d_pmf must be non-negative and sum to 1, got {d_pmf!r}")
    survival = np.clip(1.0 - np.cumsum(p), 0.0, 1.0)  # P(d > j), j = 0..Ω
    at_least = np.concatenate(([1.0], np.cumprod(survival[:-1])))  # P(ω >= k), k = 0..Ω
    return at_least - np.concatenate((at_least[1:], [0.0]))


def mean_omega_exact(name: str, max_delay: int) -> float | None:
    """E[ω_t] in steady state from the exact law, or None for a profile without one (bursty).

    :param name: a named profile
    :param max_delay: Ω_max in steps
    """
    if name not in IID_PROFILES:
        return None
    return float(np.arange(max_delay + 1) @ omega_pmf(delay_pmf(name, max_delay)))


def simulate_omega(profile: Any, n: int, max_delay: int, seed: int = 0, burn_in: int | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Draw d_t and run the wrapper's delay channel: samples of (d_t, ω_t).

    :param profile: anything :func:`darom.delay.make_profile` takes
    :param n: steps kept
    :param max_delay: Ω_max in steps
    :param seed: seed of the delay stream
    :param burn_in: steps dropped first (default Ω_max: the start of an episode has ω_t <= t)
    :return: (d, omega), int arrays of shape (n,)
    """
    omega_max = check_max_delay(max_delay)
    skip = omega_max if burn_in is None else int(burn_in)
    d = sample_delays(profile, int(n) + skip, omega_max, seed=seed)
    channel = DelayChannel(omega_max)
    channel.reset(np.zeros(1))
    omega = np.empty(d.size, dtype=np.int64)
    for t, dt in enumerate(d.tolist(), start=1):
        omega[t - 1] = t - channel.step(np.zeros(1), dt).index
    return d[skip:], omega[skip:]


def effective_delay_table(max_delay: int, n: int = 200_000, seed: int = 0) -> list[dict[str, Any]]:
    """Means of d_t and ω_t for every named profile: exact where i.i.d., simulated always.

    :param max_delay: Ω_max in steps
    :param n: simulated steps per profile
    :param seed: seed of the delay streams
    :return: one dict per profile: profile, mean_d, mean_omega (simulated), mean_omega_exact
        (None for bursty), p_omega_ge_half (P(ω >= Ω_max/2), simulated)
    """
    rows = []
    for name in PROFILES:
        d, omega = simulate_omega(name, n, max_delay, seed=seed)
        rows.append({"profile": name, "mean_d": float(d.mean()), "mean_omega": float(omega.mean()),
                     "mean_omega_exact": mean_omega_exact(name, max_delay), "p_omega_ge_half": float(np.mean(omega >= max_delay / 2))})
    return rows
