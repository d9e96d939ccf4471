"""How the road fills from empty: the measurement behind the default warm-up ``warmup_s``.

:func:`fill_series` runs one scenario's traffic (no ego) from an empty road and
samples, every ``every_s`` seconds, per mainline lane of the merge section
(merge-section lanes 1..5 = paper lanes 1..5): the number of vehicles n, their
mean speed v (m/s) and the flow q = k·v (veh/h, k = n / lane length). The
acceleration lane (merge lane 0) carries no mainline traffic and is left out.
:func:`converged_time` returns the first time after which the total count of
vehicles in the merge section stays within a tolerance of its steady level.
``scripts/warmup_convergence.py`` writes ``figures/warmup_convergence.csv`` and its figure.
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np
import pandas as pd

from darom.spec import DT

MAINLINE_MERGE_LANES: tuple[int, ...] = (1, 2, 3, 4, 5)  # merge-section lanes fed by the mainline


def fill_series(difficulty: str, seed: int, duration_s: float, every_s: float = 1.0,
                config: dict[str, Any] | None = None) -> pd.DataFrame:
    """Traffic in the merge section against time from an empty road (one SUMO run, no ego).

    :param difficulty: "easy", "medium" or "hard"
    :param seed: the episode seed (SUMO's seed and the driver profiles)
    :param duration_s: simulated seconds to run
    :param every_s: sampling interval (s), a multiple of Δt
    :param config: env config overrides (speed limit, profiles, demand ...)
    :returns: one row per (time, lane): ``t_s, lane, vehicles, speed_mps, flow_vph``
    """
    from darom.scenario.env import OnRampMergeEnv
    from darom.scenario.network import MERGE_EDGE

    if not duration_s > 0 or not every_s > 0:
        raise ValueError(f"duration_s and every_s must be > 0, got {duration_s}, {every_s}")
    env = OnRampMergeEnv(difficulty, config=config)
    try:
        ls = env._ls
        env._start_traffic(seed)
        rng = np.random.default_rng(seed)
        length = ls.lane.getLength(f"{MERGE_EDGE}_1")
        every = max(1, int(round(every_s / DT)))
        rows = []
        for k in range(1, int(round(duration_s / DT)) + 1):
            env._traffic_step(rng)
            if k % every:
                continue
            t = ls.simulation.getTime()
            for lane in MAINLINE_MERGE_LANES:
                ids = ls.lane.getLastStepVehicleIDs(f"{MERGE_EDGE}_{lane}")
                v = float(np.mean([ls.vehicle.getSpeed(i) for i in ids])) if ids else float("nan")
                n = len(ids)
                rows.append({"t_s": t, "lane": lane, "vehicles": n, "speed_mps": v,
                             "flow_vph": (n / length * v * 3600.0) if n else 0.0})
    finally:
        env.close()
    return pd.DataFrame(rows)


def convergence_table(difficulties: Sequence[str], seeds: Sequence[int], duration_s: float,
                      every_s: float = 1.0, config: dict[str, Any] | None = None) -> pd.DataFrame:
    """:func:`fill_series` for every (difficulty, seed), with columns ``difficulty`` and ``seed`` added."""
    frames = []
    for difficulty in difficulties:
        for seed in seeds:
            df = fill_series(difficulty, int(seed), duration_s, every_s, config)
            frames.append(df.assign(difficulty=difficulty, seed=int(seed)))
    return pd.concat(frames, ignore_index=True)


def converged_time(series: pd.DataFrame, tol: float = 0.05, window_s: float = 10.0,
                   steady_from: float | None = None) -> float:
    """The time the road has filled: the end of the first ``window_s`` window whose mean total count of
    vehicles in the merge section (mean over seeds) reaches (1 - ``tol``) of the steady level.

    A road filling from empty rises to its level; noise around the level (a few vehicles at Easy)
    makes "stays within tol" ill-posed, so this is the first reach of the band.

    :param series: rows of :func:`fill_series` (several seeds may be concatenated, column ``seed``)
    :param tol: relative shortfall allowed
    :param window_s: averaging window (s)
    :param steady_from: the steady level is the mean from this time on (default: the second half)
    """
    keys = ["seed", "t_s"] if "seed" in series else ["t_s"]
    total = series.groupby(keys)["vehicles"].sum()
    curve = total.groupby("t_s").mean() if "seed" in series else total
    t_end = float(curve.index.max())
    steady_from = t_end / 2 if steady_from is None else steady_from
    level = float(curve[curve.index >= steady_from].mean())
    windows = curve.groupby(np.ceil(curve.index / window_s - 1e-9) * window_s).mean()
    reached = windows.index[windows.values >= (1.0 - tol) * level]
    return float(reached.min()) if len(reached) else float("nan")


def lane_means(table: pd.DataFrame) -> pd.DataFrame:
    """Mean over seeds per (difficulty, time, lane) of :func:`convergence_table` rows (the committed CSV)."""
    return (table.groupby(["difficulty", "t_s", "lane"], sort=False)[["vehicles", "speed_mps", "flow_vph"]]
            .mean().reset_index())


def entry_table(table: pd.DataFrame, entry_s: float, demand_vph: dict[str, Sequence[float]],
                window_s: float = 20.0) -> pd.DataFrame:
    """Traffic per mainline lane around the ego's entry against the demand table.

    :param table: rows of :func:`convergence_table` (or :func:`lane_means`)
    :param entry_s: the ego's entry time (s), e.g. ``warmup_s``
    :param demand_vph: difficulty -> demand of paper lanes 1..5 (vph)
    :param window_s: averaging window centred on ``entry_s`` (s)
    :returns: one row per (difficulty, paper lane): demand, flow and density (veh/km) at entry, speed
    """
    from darom.spec import MERGE_END_X, MERGE_START_X

    length_km = (MERGE_END_X - MERGE_START_X) / 1000.0
    near = table[(table["t_s"] - entry_s).abs() <= window_s / 2]
    rows = []
    for (difficulty, lane), g in near.groupby(["difficulty", "lane"], sort=False):
        rows.append({"difficulty": difficulty, "paper_lane": int(lane), "demand_vph": float(demand_vph[difficulty][lane - 1]),
                     "flow_vph": float(g["flow_vph"].mean()), "density_veh_per_km": float(g["vehicles"].mean()) / length_km,
                     "speed_mps": float(g["speed_mps"].mean())})
    return pd.DataFrame(rows)
