"""A delay profile from its specification, in every form a config or a command takes: a name of
:data:`~darom.delay.profiles.PROFILES`, a ``.csv`` of latencies in ms, a trace of delays in steps, a
:class:`~darom.delay.profiles.DelayProfile` or a callable ``rng -> int`` (:func:`make_profile`);
the form a run's config saves (:func:`profile_spec`); one checked draw (:func:`draw_delay`) and an
episode's draws (:func:`sample_delays`).
"""
from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from darom.delay.profiles import (_NAMED, DEFAULT_MAX_DELAY, PROFILES, CallableProfile, DelayProfile, TraceProfile,
                                  _as_step, check_max_delay, delay_streams)


def make_profile(profile: Any = "uniform", max_delay: int = DEFAULT_MAX_DELAY,
                 dt: float = 0.1) -> DelayProfile:
    """Turn a profile specification into a :class:`DelayProfile`.

    :param profile: a name in :data:`PROFILES`; a path to a ``.csv`` of latencies in
        ms (see :meth:`TraceProfile.from_csv`); a sequence of delays in steps (a
        trace); an object with ``reset(rng)`` and ``sample(rng)``; or a callable
        ``rng -> int``
    :param max_delay: Ω_max in steps
    :param dt: Δt in s, used only to convert a CSV of latencies
    """
    max_delay = check_max_delay(max_delay)
    if isinstance(profile, (str, os.PathLike)):
        text = os.fspath(profile)
        if text in _NAMED:
            return _NAMED[text](max_delay)
        if text.lower().endswith(".csv"):
            return TraceProfile.from_csv(text, dt=dt, max_delay=max_delay)
        raise ValueError(f"unknown delay profile {text!r}; allowed: {', '.join(PROFILES)}, "
                         "a trace (list of delays in steps), a .csv of latencies in ms, "
                         "or an object with reset(rng) and sample(rng)")
    if isinstance(profile, DelayProfile):
        return profile
    if isinstance(profile, (Sequence, np.ndarray)):
        return TraceProfile(profile, max_delay=max_delay)
    if callable(profile):
        return CallableProfile(profile)
    raise ValueError(f"unknown delay profile {profile!r}; allowed: {', '.join(PROFILES)}, "
                     "a trace, a .csv path, a DelayProfile or a callable rng -> int")


def draw_delay(profile: DelayProfile, rng: np.random.Generator, max_delay: int) -> int:
    """Draw one d_t and check it is an integer in [0, Ω_max] (custom profiles included).

    :param profile: the profile
    :param rng: the delay stream
    :param max_delay: Ω_max in steps
    """
    return _as_step(profile.sample(rng), max_delay, f"delay from profile {profile!r}")


def sample_delays(name: Any, n: int, max_delay: int = DEFAULT_MAX_DELAY,
                  seed: int | None = 0) -> np.ndarray:
    """Draw n successive delays d_1..d_n (steps) from a profile, as in one episode.

    Sequential, so bursty's Markov chain is respected. Uses the same stream as
    :class:`~darom.delay.wrapper.RandomDelayWrapper` after ``reset(seed=seed)``.

    :param name: a name in :data:`PROFILES` (or anything :func:`make_profile` takes)
    :param n: number of draws, >= 0
    :param max_delay: Ω_max in steps
    :param seed: seed of the delay stream
    :return: int64 array of shape (n,)
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise ValueError(f"n must be a non-negative integer, got {n!r}")
    max_delay = check_max_delay(max_delay)
    profile = make_profile(name, max_delay)
    rng = delay_streams(seed, 1)[0]
    profile.reset(rng)
    return np.array([draw_delay(profile, rng, max_delay) for _ in range(int(n))], dtype=np.int64)


def profile_spec(profile: Any, max_delay: int = DEFAULT_MAX_DELAY, saved: bool = True) -> Any:
    """Check a delay-profile specification and return it in the form a run's config saves.

    Accepts every form :func:`make_profile` takes and builds the profile once (a CSV
    is read, a trace checked against Ω_max), so a bad profile fails before any work.

    :param profile: a name, a ``.csv`` path of latencies in ms, a trace (delays in steps),
        or (``saved=False`` only) a profile object or callable
    :param max_delay: Ω_max in steps
    :param saved: whether the result must be JSON (a training run's config, a cached evaluation)
    :return: the name; the CSV's absolute path; the trace as a list of ints; or the object itself
    :raises ValueError: a bad profile, or an object where ``saved``
    """
    if isinstance(profile, (str, os.PathLike)) and os.fspath(profile).lower().endswith(".csv") \
            and not os.path.isfile(profile):
        raise ValueError(f"delay-profile CSV {os.fspath(profile)!r} not found")
    try:
        make_profile(profile, max_delay)
    except (OSError, TypeError) as exc:
        raise ValueError(f"bad delay profile {profile!r}: {exc}") from None
    if isinstance(profile, (str, os.PathLike)):
        text = os.fspath(profile)
        return text if text in PROFILES else os.path.abspath(text)
    if isinstance(profile, (Sequence, np.ndarray)):
        return [int(d) for d in np.asarray(profile).ravel()]
    if saved:
        raise ValueError(f"delay profile {profile!r} cannot be saved with the run: use a name "
                         f"({', '.join(PROFILES)}), a trace (list of delays in steps) or a .csv of latencies")
    return profile


def parse_profile_arg(text: str) -> Any:
    """A ``--delay-profile`` value: a JSON list (``[0, 3, 5]``) is a trace, anything else a name or CSV path."""
    import json

    if text.strip().startswith("["):
        try:
            return json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"--delay-profile {text!r} is not a JSON list of delays in steps ({exc})") from None
    return text
