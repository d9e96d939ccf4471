"""Delay profiles: where the per-state delay d_t (in steps) comes from.

State s_t becomes available to the agent at step t + d_t, with d_t drawn from a
delay profile and 0 <= d_t <= Ω_max (``max_delay``, paper default 20 steps =
2.0 s at Δt = 0.1 s). The named profiles follow the paper and its code release
(REFERENCE "Random-delay MDP"); Ω stands for Ω_max and U{a..b} is the integer
uniform distribution with both ends included:

=============== ==============================================================
``uniform``     U{0..Ω}
``bimodal``     with p = 0.6 U{0..max(floor(Ω/5), 1)}, else U{floor(3Ω/5)..Ω}
``bursty``      hidden congestion c: P(1 -> 1) = 0.9, P(0 -> 1) = 0.05;
                normal U{0..floor(Ω/4)}, congested U{floor(Ω/2)..Ω}
``triangular``  round(Triangular(0, Ω/2, Ω))
``exponential`` round(Exponential(scale = mean = Ω/3)), clipped to [0, Ω]
=============== ==============================================================

Every draw is clipped to [0, Ω] (this only matters for tiny Ω, e.g. bimodal's
U{0..1} when Ω = 0). Beyond the named profiles: :class:`TraceProfile` replays
a recorded trace (in steps, or measured latencies in ms from a CSV), and any
object implementing :class:`DelayProfile` (or a plain callable ``rng -> int``)
is a custom profile. Randomness comes only from the ``numpy.random.Generator``
passed in, so a profile is reproducible from the seed that made the generator.
"""
from __future__ import annotations

import csv
import math
import os
from collections.abc import Callable, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np

PROFILES: tuple[str, ...] = ("uniform", "bimodal", "bursty", "triangular", "exponential")
DEFAULT_MAX_DELAY: int = 20  # steps, Ω_max (2.0 s at Δt = 0.1 s)
_STREAM_KEY = 0xDE1A  # spawn key separating the delay streams from the env's own seed use


def check_max_delay(max_delay: Any) -> int:
    """Return Ω_max as an int, or raise ``ValueError`` for a negative or non-integer value.

    :param max_delay: Ω_max in steps; an ``int`` (or numpy integer) >= 0
    """
    if isinstance(max_delay, bool) or not isinstance(max_delay, (int, np.integer)):
        raise ValueError(f"max_delay (Ω_max) must be a non-negative integer number of steps, "
                         f"got {max_delay!r}")
    if max_delay < 0:
        raise ValueError(f"max_delay (Ω_max) must be >= 0 steps, got {max_delay!r}")
    return int(max_delay)


def delay_streams(seed: int | None, n: int = 3) -> list[np.random.Generator]:
    """Independent generators for (delays d_t, packet loss, noise) from one seed.

    The wrapper and :func:`sample_delays` both use stream 0 for d_t, so
    ``sample_delays(p, n, seed=s)`` equals the d_t the wrapper draws after
    ``reset(seed=s)``. The spawn key keeps these streams apart from the
    environment's own ``np_random``, which is seeded with the same number.

    :param seed: integer seed, or None for fresh OS entropy
    :param n: number of streams
    """
    entropy = np.random.SeedSequence().entropy if seed is None else int(seed)
    return [np.random.default_rng(np.random.SeedSequence(entropy, spawn_key=(_STREAM_KEY, i)))
            for i in range(n)]


@runtime_checkable
class DelayProfile(Protocol):
    """What a delay profile implements (the wrapper accepts any such object).

    ``reset(rng)`` is called at every environment reset (restart a trace, reset a
    hidden regime); ``sample(rng)`` returns d_t in steps, an integer in [0, Ω_max],
    for each new state, in order.
    """

    def reset(self, rng: np.random.Generator) -> None:
        """Start a new episode. :param rng: the delay stream"""

    def sample(self, rng: np.random.Generator) -> int:
        """Draw the next d_t in steps. :param rng: the delay stream"""


class _NamedProfile:
    """Base of the named profiles: holds Ω_max, has no episode state."""

    name = ""

    def __init__(self, max_delay: int = DEFAULT_MAX_DELAY) -> None:
        """:param max_delay: Ω_max in steps"""
        self.max_delay = check_max_delay(max_delay)

    def reset(self, rng: np.random.Generator) -> None:
        """Named profiles other than bursty have no per-episode state."""

    def _clip(self, d: float) -> int:
        return int(min(max(d, 0), self.max_delay))

    def __repr__(self) -> str:
        return f"{type(self).__name__}(max_delay={self.max_delay})"


class UniformProfile(_NamedProfile):
    """d_t ~ U{0..Ω_max}."""

    name = "uniform"

    def sample(self, rng: np.random.Generator) -> int:
        return int(rng.integers(0, self.max_delay + 1))


class BimodalProfile(_NamedProfile):
    """Good link with p = 0.6: U{0..max(floor(Ω/5), 1)}; bad link: U{floor(3Ω/5)..Ω}."""

    name = "bimodal"
    p_good = 0.6

    def sample(self, rng: np.random.Generator) -> int:
        omega = self.max_delay
        if rng.random() < self.p_good:
            return self._clip(rng.integers(0, max(omega // 5, 1) + 1))
        return self._clip(rng.integers((3 * omega) // 5, omega + 1))


class BurstyProfile(_NamedProfile):
    """Two-regime Markov chain (release): normal U{0..floor(Ω/4)}, congested U{floor(Ω/2)..Ω}.

    The hidden congestion flag c (attribute ``congested``) starts False at each
    reset, as in the release. Each sample draws d_t from the current regime, then
    moves c on: P(c=1 -> 1) = 0.9, P(c=0 -> 1) = 0.05. The stationary congested
    fraction is 0.05 / (0.05 + 0.1) = 1/3; a congestion burst lasts 10 steps on
    average.
    """

    name = "bursty"
    p_stay_congested = 0.9
    p_become_congested = 0.05

    def __init__(self, max_delay: int = DEFAULT_MAX_DELAY) -> None:
        super().__init__(max_delay)
        self.congested = False

    def reset(self, rng: np.random.Generator) -> None:
        self.congested = False

    def sample(self, rng: np.random.Generator) -> int:
        omega = self.max_delay
        if self.congested:
            d = rng.integers(omega // 2, omega + 1)
            self.congested = bool(rng.random() < self.p_stay_congested)
        else:
            d = rng.integers(0, omega // 4 + 1)
            self.congested = bool(rng.random() < self.p_become_congested)
        return self._clip(d)


class TriangularProfile(_NamedProfile):
    """d_t = round(Triangular(0, Ω/2, Ω)) (round half to even; ties have probability 0)."""

    name = "triangular"

    def sample(self, rng: np.random.Generator) -> int:
        if self.max_delay == 0:
            return 0
        return self._clip(np.rint(rng.triangular(0.0, self.max_delay / 2.0, self.max_delay)))


class ExponentialProfile(_NamedProfile):
    """d_t = clip(round(Exponential(scale Ω/3)), 0, Ω): the release's reading.

    The paper says "rate floor(Ω/3)"; the code release draws with *scale* (mean)
    Ω/3, which is what is used here (REFERENCE). The mass beyond Ω piles up at Ω.
    """

    name = "exponential"

    def sample(self, rng: np.random.Generator) -> int:
        return self._clip(np.rint(rng.exponential(self.max_delay / 3.0)))


_NAMED: dict[str, type[_NamedProfile]] = {
    cls.name: cls for cls in (UniformProfile, BimodalProfile, BurstyProfile,
                              TriangularProfile, ExponentialProfile)}


def _as_step(value: Any, max_delay: int, what: str) -> int:
    """Check one delay in steps: an integral number in [0, Ω_max]."""
    try:
        f = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be an integer number of steps, got {value!r}") from None
    if isinstance(value, bool) or not math.isfinite(f) or f != int(f):
        raise ValueError(f"{what} must be an integer number of steps, got {value!r}")
    d = int(f)
    if d < 0 or d > max_delay:
        raise ValueError(f"{what} {value!r} is outside [0, Ω_max={max_delay}] steps")
    return d


class TraceProfile:
    """Replay a recorded delay trace d_1, d_2, ... in steps, in order, cycling at its end.

    The first value is the delay of the first state after reset (the reset state
    itself is received at once). With ``restart_on_reset`` (default) every episode
    replays the trace from its start; otherwise the replay carries on across episodes.

    :param delays: per-state delays in steps, integers in [0, Ω_max]
    :param max_delay: Ω_max in steps
    :param restart_on_reset: restart from the first value at each reset
    """

    def __init__(self, delays: Sequence[int] | np.ndarray, max_delay: int = DEFAULT_MAX_DELAY,
                 restart_on_reset: bool = True) -> None:
        self.max_delay = check_max_delay(max_delay)
        values = list(np.asarray(delays, dtype=object).reshape(-1))
        if not values:
            raise ValueError("a delay trace needs at least one value, got an empty trace")
        self.delays = np.array([_as_step(v, self.max_delay, f"trace delay #{i}")
                                for i, v in enumerate(values)], dtype=np.int64)
        self.restart_on_reset = bool(restart_on_reset)
        self._pos = 0

    @classmethod
    def from_latencies_ms(cls, latencies_ms: Sequence[float] | np.ndarray, dt: float = 0.1,
                          max_delay: int = DEFAULT_MAX_DELAY, clip: bool = False,
                          restart_on_reset: bool = True) -> TraceProfile:
        """Build a trace from measured latencies in milliseconds.

        Conversion rounds **up**: d = ceil(L / (1000 Δt)). A state measured at step t
        with latency L ms reaches the agent at time tΔt + L, and the agent only reads
        its inbox at step boundaries, so it first sees the state at step
        t + ceil(L / Δt). (A 1e-9 tolerance keeps exact multiples, e.g. 300 ms at
        Δt = 0.1 s -> 3 steps, from being pushed up by float error.)

        :param latencies_ms: latencies in ms, >= 0
        :param dt: Δt in s, > 0
        :param max_delay: Ω_max in steps
        :param clip: clip delays above Ω_max to Ω_max instead of raising
        :param restart_on_reset: see :class:`TraceProfile`
        """
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt (Δt) must be a positive number of seconds, got {dt!r}")
        lat = np.asarray(latencies_ms, dtype=np.float64).reshape(-1)
        bad = lat[~np.isfinite(lat) | (lat < 0)]
        if bad.size:
            raise ValueError(f"latencies must be finite and >= 0 ms, got {bad[0]!r}")
        steps = np.ceil(lat / (1000.0 * dt) - 1e-9).astype(np.int64)
        if clip:
            steps = np.minimum(steps, check_max_delay(max_delay))
        return cls(steps, max_delay=max_delay, restart_on_reset=restart_on_reset)

    @classmethod
    def from_csv(cls, path: str | os.PathLike, dt: float = 0.1,
                 max_delay: int = DEFAULT_MAX_DELAY, column: int | str = 0,
                 clip: bool = False, restart_on_reset: bool = True) -> TraceProfile:
        """Read measured latencies in **milliseconds** from a CSV file (one per row).

        A first row whose cell in ``column`` is not a number is taken as a header;
        blank cells are skipped. Conversion as in :meth:`from_latencies_ms` (ceil).

        :param path: CSV file
        :param dt: Δt in s
        :param max_delay: Ω_max in steps
        :param column: column index, or header name
        :param clip: clip delays above Ω_max instead of raising
        :param restart_on_reset: see :class:`TraceProfile`
        """
        with open(path, newline="", encoding="utf-8") as fh:
            rows = [row for row in csv.reader(fh) if row]
        if not rows:
            raise ValueError(f"latency CSV {os.fspath(path)!r} is empty")
        idx: int
        if isinstance(column, str):
            header = [c.strip() for c in rows[0]]
            if column not in header:
                raise ValueError(f"column {column!r} not in CSV header {header}")
            idx, rows = header.index(column), rows[1:]
        else:
            idx = int(column)
            try:
                float(rows[0][idx])
            except (ValueError, IndexError):
                rows = rows[1:]
        values: list[float] = []
        for n, row in enumerate(rows):
            cell = row[idx].strip() if idx < len(row) else ""
            if cell == "":
                continue
            try:
                values.append(float(cell))
            except ValueError:
                raise ValueError(f"latency CSV {os.fspath(path)!r}: row {n + 1} has "
                                 f"non-numeric latency {cell!r}") from None
        return cls.from_latencies_ms(values, dt=dt, max_delay=max_delay, clip=clip,
                                     restart_on_reset=restart_on_reset)

    def reset(self, rng: np.random.Generator) -> None:
        if self.restart_on_reset:
            self._pos = 0

    def sample(self, rng: np.random.Generator) -> int:
        d = int(self.delays[self._pos % len(self.delays)])
        self._pos += 1
        return d

    def __repr__(self) -> str:
        return f"TraceProfile(len={len(self.delays)}, max_delay={self.max_delay})"


class CallableProfile:
    """Adapt a plain callable ``rng -> int`` (no episode state) to :class:`DelayProfile`.

    :param fn: returns d_t in steps from the delay stream
    """

    def __init__(self, fn: Callable[[np.random.Generator], int]) -> None:
        self.fn = fn

    def reset(self, rng: np.random.Generator) -> None:
        """A plain callable has no episode state."""

    def sample(self, rng: np.random.Generator) -> int:
        return self.fn(rng)
