"""The paper's metrics of an evaluation, in one place: per evaluation seed (:func:`per_seed_metrics`),
then the mean and 95 % interval half-width across seeds (:func:`summarize`, :func:`half_width`), the
percentile-bootstrap interval that the tables print (:func:`seed_interval`, inside [0, 100] for a rate)
and the safety controller's override share (:func:`override_share`).
The tables, the held-out evaluations during training (:mod:`darom.experiments.sac_run`) and
rliable (:mod:`darom.results.stats`) all read these.

An episode that SUMO failed (outcome ``sim_error``) counts in the rates (the four add up to 100 %)
and is left out of the means of return, speed and jerk (cut short by a fault, not by the policy).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import pandas as pd
from darom.validation import check_choice

METRICS = ("success_rate", "collision_rate", "no_merge_rate", "avg_return", "avg_velocity", "avg_jerk")
EXTRA_METRICS = ("avg_abs_jerk", "merge_time", "safety_overrides", "override_share", "sim_error_rate")
RATES = ("success_rate", "collision_rate", "no_merge_rate", "override_share", "sim_error_rate")  # in %, [0, 100]
BOOTSTRAP = 2000  # resamples of the percentile interval over seeds (:func:`seed_interval`)
# "sim_error": SUMO failed mid-episode (info["outcome"], see darom.scenario.env); counted, never dropped
OUTCOMES = ("success", "collision", "no_merge", "sim_error")
# the 95 % interval of a mean over n seeds: "t" (Student-t, t_{0.975, n-1}·sd/√n: n = 3 training
# seeds give t = 4.30) or "normal" (1.96·sd/√n, the paper's, kept where a table follows its protocol)
INTERVALS: dict[str, str] = {"t": "t(0.975, n−1)·sd/√n", "normal": "1.96·sd/√n (the paper's)"}


def per_seed_metrics(episodes: pd.DataFrame) -> pd.DataFrame:
    """The paper's metrics of each evaluation seed (one row per ``eval_seed`` of ``episodes.csv``)."""
    per_seed = []
    for seed, g in episodes.groupby("eval_seed"):
        row = {"eval_seed": int(seed), **{f"{o}_rate": 100.0 * float((g["outcome"] == o).mean()) for o in OUTCOMES}}
        g = g[g["outcome"] != "sim_error"]
        row.update(avg_return=g["return"].mean(), avg_velocity=g["velocity"].mean(), avg_jerk=g["jerk"].mean(),
                   avg_abs_jerk=g["abs_jerk"].mean(), merge_time=g["merge_time"].mean(),
                   safety_overrides=g["safety_overrides"].mean(), override_share=override_share(g))
        if "model_env_steps" in g:  # the env step of the model this seed played (learned methods)
            row["model_env_steps"] = g["model_env_steps"].max()
        per_seed.append(row)
    return pd.DataFrame(per_seed)


def override_share(episodes: pd.DataFrame) -> float:
    """The safety controller's override share (%): 100 · Σ overrides / Σ steps over ``episodes``
    (0 for a method without the controller; NaN where episodes predate the ``steps`` column)."""
    if "steps" not in episodes or "safety_overrides" not in episodes or episodes["steps"].sum() <= 0:
        return float("nan")
    return 100.0 * float(episodes["safety_overrides"].sum()) / float(episodes["steps"].sum())


def seed_interval(values: Sequence[float], seed: int = 0, reps: int = BOOTSTRAP) -> tuple[float, float]:
    """The 95 % percentile-bootstrap interval of the mean of per-seed ``values`` (scipy's bootstrap,
    ``reps`` resamples, ``seed``). It lies inside the seeds' range, so a rate's stays inside [0, 100];
    descriptive (it covers less than 95 % at n = 3). NaN for fewer than 2 values; a point without spread."""
    from scipy.stats import bootstrap

    x = np.asarray([v for v in values if not np.isnan(v)], dtype=float)
    if len(x) < 2:
        return float("nan"), float("nan")
    if np.ptp(x) == 0:
        return float(x[0]), float(x[0])
    res = bootstrap((x,), np.mean, n_resamples=reps, method="percentile", random_state=np.random.default_rng(seed))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def half_width(values: Sequence[float], interval: str = "t") -> float:
    """The half-width of the 95 % interval of the mean of ``values`` (NaN for fewer than 2).

    :param values: one value per seed
    :param interval: a key of :data:`INTERVALS`
    """
    from scipy.stats import t

    check_choice("interval", interval, tuple(INTERVALS))
    x = np.asarray(values, dtype=float)
    n = len(x)
    if n < 2:
        return float("nan")
    q = float(t.ppf(0.975, n - 1)) if interval == "t" else 1.96
    return q * float(x.std(ddof=1)) / float(np.sqrt(n))


def summarize(episodes: pd.DataFrame, interval: str = "t") -> dict[str, dict[str, float]]:
    """Paper metrics per evaluation seed, then mean and 95 % half-width across seeds (:func:`half_width`)."""
    df = per_seed_metrics(episodes)
    out = {}
    for key in METRICS + EXTRA_METRICS:
        low, high = seed_interval(df[key].astype(float))
        out[key] = {"mean": float(df[key].astype(float).mean()), "ci95": half_width(df[key], interval),
                    "low": low, "high": high}
    return out
