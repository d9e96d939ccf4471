"""The steady road, this package's extension beyond the paper: ``python -m darom steady-table``.

On ``road = "steady"`` (:mod:`darom.scenario.config`) the ego enters after 120-130 s, when the
merge section holds its steady-state traffic: a harder problem than the paper's, on which the
delay does cost a compensating MPC. Its learned rows are not retrained here: the laptop grid
that was played on that road before the paper's road became the default (3 training seeds,
50,000 Hard steps, 5,000 on Easy and Medium; per-run scores in ``figures/laptop-interim/``) is
carried. This module relabels those rows as the steady road's, recomputes their intervals from
the per-run scores (Student-t, :func:`darom.evaluation.half_width`) and says which model each
row played: those runs kept the *first* of equally good in-training evaluations, so a Hard run
that never merged in a held-out evaluation played its 5,000-step model (``first_checkpoint``),
which the selection rule of today (:func:`darom._sac.selection_key`) no longer does. Their
evaluation episodes came from the warm-state buckets of training (the held-out split came
later). The MPC rows, with and without delay, are measured on held-out buckets by
``scripts/scenario_choices.py`` (variant ``steady``).
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from darom.evaluation import half_width
from darom.stats import SCORE_COLUMNS
from darom.tables import write_table
from darom.utils import atomic_write_text

PROTOCOL = "independent training seeds (steady road, carried; evaluated on the training buckets)"


def carried_model_steps(evals: pd.DataFrame) -> pd.DataFrame:
    """The model each carried Hard run played, from its held-out evaluations (``learnability_evals.csv``).

    The old rule kept the first evaluation with the highest success rate.

    :param evals: ``env_steps``, ``success_rate``, ``method``, ``seed`` per evaluation
    :return: ``method``, ``seed``, ``model_env_steps``, ``trained_steps``, ``first_checkpoint``
    """
    rows = []
    for (method, seed), g in evals.sort_values("env_steps").groupby(["method", "seed"]):
        best = g.loc[g["success_rate"].idxmax()]  # idxmax: the first of equals, as the old rule
        rows.append({"method": method, "seed": int(seed), "model_env_steps": int(best["env_steps"]),
                     "trained_steps": int(g["env_steps"].max()),
                     "first_checkpoint": bool(best["env_steps"] == g["env_steps"].min() < g["env_steps"].max())})
    return pd.DataFrame(rows, columns=["method", "seed", "model_env_steps", "trained_steps", "first_checkpoint"])


def steady_rows(scores: pd.DataFrame, evals: pd.DataFrame) -> pd.DataFrame:
    """Table rows (``<metric>_mean``/``_ci95``, :mod:`darom.tables`) of carried per-run scores.

    :param scores: per-run scores (``run_scores_*.csv`` of :func:`darom.stats.run_scores`)
    :param evals: the Hard runs' held-out evaluations (:func:`carried_model_steps`)
    """
    steps = carried_model_steps(evals).set_index(["method", "seed"])
    rows = []
    for (difficulty, method, label), g in scores.groupby(["difficulty", "method", "label"], sort=False):
        row = {"difficulty": difficulty, "method": method, "label": label, "n_seeds": len(g),
               "n_episodes": None, "protocol": PROTOCOL, "interval": "t(0.975, n−1)·sd/√n"}
        for metric in SCORE_COLUMNS:
            row[f"{metric}_mean"] = float(g[metric].mean())
            row[f"{metric}_ci95"] = half_width(g[metric], "t")
        row["avg_jerk_mean"] = row["avg_jerk_ci95"] = np.nan  # not in the per-run scores
        keys = [(method, int(s)) for s in g["run"]] if difficulty == "hard" else []
        known = [k for k in keys if k in steps.index]
        row["model_env_steps"] = "/".join(str(steps.loc[k, "model_env_steps"]) for k in known) or None
        row["first_checkpoint"] = bool(known) and bool(any(steps.loc[k, "first_checkpoint"] for k in known))
        rows.append(row)
    return pd.DataFrame(rows)


def mpc_rows(choices: pd.DataFrame) -> pd.DataFrame:
    """The MPC with and without delay on the steady road, per difficulty (``scenario_choices.csv``:
    variant ``steady``, held-out buckets; one evaluation seed, so no interval)."""
    steady = choices[(choices["variant"] == "steady") & choices["policy"].isin(["mpc_delay", "mpc_no_delay"])]
    rows = []
    for _, r in steady.iterrows():
        label = "MPC" if r["policy"] == "mpc_delay" else "MPC (no delay, Ω_max = 0)"
        row = {"difficulty": r["difficulty"], "method": "mpc", "label": label, "n_seeds": 1,
               "n_episodes": int(r["episodes"]), "protocol": "deterministic controller, held-out buckets",
               "interval": "none (one evaluation seed)", "model_env_steps": None, "first_checkpoint": False}
        for metric in [*SCORE_COLUMNS, "avg_jerk"]:
            row[f"{metric}_mean"] = float(r[metric]) if metric in r else np.nan
            row[f"{metric}_ci95"] = np.nan
        rows.append(row)
    return pd.DataFrame(rows)


def roads_at_entry(difficulties: tuple[str, ...] = ("easy", "medium", "hard"), seeds: range = range(5),
                   roads: tuple[str, ...] = ("paper", "steady")) -> pd.DataFrame:
    """The merge section as the ego enters, on each road: vehicles and mean speed per mainline lane.

    One reset per (road, difficulty, seed), on held-out episodes (as evaluations play them).

    :return: one row per (road, difficulty, seed, lane 1..5): ``entry_time``, ``vehicles``, ``speed_mps``
    """
    import gymnasium as gym

    from darom.scenario.config import heldout_config
    from darom.scenario.network import MERGE_EDGE
    from darom.scenario.warmup import MAINLINE_MERGE_LANES

    rows = []
    for road in roads:
        for difficulty in difficulties:
            env = gym.make("darom/OnRampMerge-v0", difficulty=difficulty, config=heldout_config({"road": road}))
            try:
                ls = env.unwrapped._ls
                for seed in seeds:
                    _, info = env.reset(seed=int(seed))
                    for lane in MAINLINE_MERGE_LANES:
                        ids = [v for v in ls.lane.getLastStepVehicleIDs(f"{MERGE_EDGE}_{lane}") if v != "ego"]
                        speed = float(np.mean([ls.vehicle.getSpeed(v) for v in ids])) if ids else np.nan
                        rows.append({"road": road, "difficulty": difficulty, "seed": int(seed),
                                     "entry_time": info["entry_time"], "lane": lane, "vehicles": len(ids),
                                     "speed_mps": speed})
            finally:
                env.close()
    return pd.DataFrame(rows)


def write_steady_table(carried: str | os.PathLike = "figures/laptop-interim",
                       evals: str | os.PathLike = "figures/steady/learnability_evals.csv",
                       choices: str | os.PathLike = "figures/scenario_choices.csv",
                       out: str | os.PathLike = "figures/steady") -> pd.DataFrame:
    """Write ``table_steady_road.{csv,md,tex}`` into ``out``: the MPC rows, then the carried main
    and ablation rows, every difficulty; returns the rows.

    :param carried: folder of the carried ``run_scores_main.csv`` and ``run_scores_ablation.csv``
    :param evals: held-out evaluations of the carried Hard runs
    :param choices: ``scenario_choices.csv`` with the ``steady`` variant's MPC rows
    """
    carried = Path(carried)
    for path in (carried / "run_scores_main.csv", carried / "run_scores_ablation.csv", Path(evals), Path(choices)):
        if not path.is_file():
            raise FileNotFoundError(f"{path} is missing: the steady-road table is made from it")
    scores = pd.concat([pd.read_csv(carried / "run_scores_main.csv"),
                        pd.read_csv(carried / "run_scores_ablation.csv")]).drop_duplicates(["method", "difficulty", "run"])
    learned = steady_rows(scores, pd.read_csv(evals))
    df = pd.concat([mpc_rows(pd.read_csv(choices, keep_default_na=False)), learned], ignore_index=True)
    order = {"easy": 0, "medium": 1, "hard": 2}
    df = df.sort_values("difficulty", key=lambda c: c.map(order), kind="stable").reset_index(drop=True)
    pretty = df.assign(label=[f"{lab} ¹" if first else lab for lab, first in zip(df["label"], df["first_checkpoint"])])
    write_table(pretty, "table_steady_road", "main", out,
                caption="The steady road (beyond the paper): ego after 120-130 s")
    md = Path(out) / "table_steady_road.md"
    atomic_write_text(md, md.read_text() + (
        "\nBeyond the paper: road = \"steady\" (the ego enters after 120-130 s of traffic). Learned rows carried "
        "from the laptop grid played on this road (3 training seeds; evaluated on the training warm-state buckets); "
        "MPC rows on held-out buckets. ¹ the row's model was a run's first checkpoint (5,000 steps) for at least "
        "one seed: the old selection kept the first of equally good evaluations. Made by "
        "`python -m darom steady-table`.\n"))
    return df
