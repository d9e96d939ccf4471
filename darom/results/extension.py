"""The steady road, this package's extension beyond the paper: ``python -m darom steady-table``.

On ``road = "steady"`` (:mod:`darom.scenario.config`) the ego enters after 120-130 s, when the
merge section holds its steady-state traffic: a harder problem than the paper's, on which the
delay does cost a compensating MPC. Its learned rows are not retrained here: the laptop grid
that was played on that road before the paper's road became the default (3 training seeds,
50,000 Hard steps, 5,000 on Easy and Medium; per-run scores in ``figures/steady/laptop/``) is
carried. This module relabels those rows as the steady road's, recomputes their intervals from
the per-run scores (Student-t, :func:`darom.experiments.metrics.half_width`, and the printed
percentile-bootstrap interval, :func:`darom.experiments.metrics.seed_interval`) and says which model each
row played: those runs kept the *first* of equally good in-training evaluations, so a Hard run
that never merged in a held-out evaluation played its 5,000-step model (``first_checkpoint``),
which the selection rule of today (:func:`darom.experiments.sac_run.selection_key`) no longer does. Their
evaluation episodes came from the warm-state buckets of training (the held-out split came
later). The MPC rows, with and without delay, are measured on held-out buckets by
``scripts/scenario_choices.py`` (variant ``steady``).
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from darom.experiments.metrics import half_width, seed_interval
from darom.results.stats import SCORE_COLUMNS
from darom.results.tables import write_table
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
    """Table rows (``<metric>_mean``/``_ci95``, :mod:`darom.results.tables`) of carried per-run scores.

    :param scores: per-run scores (``run_scores_*.csv`` of :func:`darom.results.stats.run_scores`)
    :param evals: the Hard runs' held-out evaluations (:func:`carried_model_steps`)
    """
    steps = carried_model_steps(evals).set_index(["method", "seed"])
    rows = []
    for (difficulty, method, label), g in scores.groupby(["difficulty", "method", "label"], sort=False):
        row = {"difficulty": difficulty, "method": method, "label": label, "n_seeds": len(g),
               "n_episodes": None, "protocol": PROTOCOL, "interval": "t(0.975, n−1)·sd/√n"}
        for metric in SCORE_COLUMNS:  # the carried scores predate the override share: NaN
            values = g[metric] if metric in g else pd.Series(np.nan, index=g.index)
            row[f"{metric}_mean"] = float(values.mean())
            row[f"{metric}_ci95"] = half_width(values, "t")
            row[f"{metric}_low"], row[f"{metric}_high"] = seed_interval(values)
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
            row[f"{metric}_ci95"] = row[f"{metric}_low"] = row[f"{metric}_high"] = np.nan
        rows.append(row)
    return pd.DataFrame(rows)


def roads_at_entry(difficulties: tuple[str, ...] = ("easy", "medium", "hard"), seeds: range = range(5),
                   roads: tuple[str, ...] = ("paper", "steady"), config: dict | None = None) -> pd.DataFrame:
    """The merge section as the ego enters, on each road: vehicles and mean speed per mainline lane.

    One reset per (road, difficulty, seed), on held-out episodes (as evaluations play them).

    :param config: more env config keys (e.g. ``warm_state_buckets``)
    :return: one row per (road, difficulty, seed, lane 1..5): ``entry_time``, ``warm_bucket``, ``vehicles``,
        ``speed_mps``
    """
    import gymnasium as gym

    from darom.scenario.config import heldout_config
    from darom.scenario.network import MERGE_EDGE
    from darom.scenario.warmup import MAINLINE_MERGE_LANES

    rows = []
    for road in roads:
        for difficulty in difficulties:
            env = gym.make("darom/OnRampMerge-v0", difficulty=difficulty, config=heldout_config({**(config or {}), "road": road}))
            try:
                ls = env.unwrapped._ls
                for seed in seeds:
                    _, info = env.reset(seed=int(seed))
                    for lane in MAINLINE_MERGE_LANES:
                        ids = [v for v in ls.lane.getLastStepVehicleIDs(f"{MERGE_EDGE}_{lane}") if v != "ego"]
                        speed = float(np.mean([ls.vehicle.getSpeed(v) for v in ids])) if ids else np.nan
                        rows.append({"road": road, "difficulty": difficulty, "seed": int(seed),
                                     "entry_time": info["entry_time"], "warm_bucket": info["warm_bucket"],
                                     "lane": lane, "vehicles": len(ids),
                                     "speed_mps": speed})
            finally:
                env.close()
    return pd.DataFrame(rows)


def bucket_spread(difficulty: str = "hard", seeds: range = range(60), buckets: int = 64) -> pd.DataFrame:
    """How different two steady-road episodes of one warm-state bucket are, against two of different buckets.

    Resets ``seeds`` on the held-out buckets (:func:`roads_at_entry`'s lanes at the ego's entry) and
    compares every pair of episodes: the mean absolute difference of the vehicles in the merge section,
    of lane 1's mean speed and of the entry time, over pairs in one bucket and pairs across buckets.

    :return: one row per kind of pair (``"same bucket"``, ``"different buckets"``) with ``pairs``,
        ``vehicles_diff``, ``lane1_speed_diff_mps``, ``entry_time_diff_s``
    """
    import itertools

    entry = roads_at_entry((difficulty,), seeds, ("steady",), {"warm_state_buckets": buckets})
    per = entry.groupby("seed").agg(vehicles=("vehicles", "sum"), entry_time=("entry_time", "first"),
                                    bucket=("warm_bucket", "first"))
    per["lane1_speed"] = entry[entry["lane"] == 1].set_index("seed")["speed_mps"]
    out = {"same bucket": [], "different buckets": []}
    for a, b in itertools.combinations(per.index, 2):
        x, y = per.loc[a], per.loc[b]
        out["same bucket" if x["bucket"] == y["bucket"] else "different buckets"].append(
            (abs(x["vehicles"] - y["vehicles"]), abs(x["lane1_speed"] - y["lane1_speed"]),
             abs(x["entry_time"] - y["entry_time"])))
    return pd.DataFrame([{"pair": kind, "pairs": len(d), **dict(zip(
        ("vehicles_diff", "lane1_speed_diff_mps", "entry_time_diff_s"),
        np.nanmean(np.array(d, dtype=float), axis=0) if d else [np.nan] * 3))} for kind, d in out.items()])


def write_steady_table(carried: str | os.PathLike = "figures/steady/laptop",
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
    scores = scores[scores["method"] != "mpc"]  # the MPC is measured again, on held-out buckets (mpc_rows)
    learned = steady_rows(scores, pd.read_csv(evals))
    episodes = {}  # episodes per seed of each carried row, from the carried tables
    for name in ("table_main_results.csv", "table_ablation.csv"):
        if (carried / name).is_file():
            t = pd.read_csv(carried / name)
            episodes.update({(m, d): n for m, d, n in zip(t["method"], t["difficulty"], t["n_episodes"])})
    learned["n_episodes"] = [episodes.get((m, d)) for m, d in zip(learned["method"], learned["difficulty"])]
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


def roads_mpc_markdown(choices: pd.DataFrame) -> str:
    """The MPC (with delay, without, v_ref = 20 m/s) and the scripted policy on both roads, as a table."""
    rows = choices[choices["variant"].isin(["default", "steady", "release_hard_demand", "release_lane_change_0"])]
    if not len(rows):
        return "_Not measured yet: run `scripts/scenario_choices.py` (command above)._"
    cell = {(r["variant"], r["difficulty"], r["policy"]): f"{float(r['success_rate']):.0f} / "
            f"{float(r['collision_rate']):.0f} / {float(r['avg_velocity']):.1f}" for _, r in rows.iterrows()}
    policies = {"mpc_delay": "MPC", "mpc_no_delay": "MPC, no delay", "mpc_vref20": "MPC, v_ref 20 m/s",
                "scripted": "scripted (no delay)"}
    names = {"default": "paper (default)", "steady": "steady (extension)",
             "release_hard_demand": "paper, the release's Hard demand",
             "release_lane_change_0": "paper, lane-change duration 0 (release)"}
    lines = ["| road | difficulty | " + " | ".join(policies.values()) + " | episodes |",
             "|---|---|" + "---|" * len(policies) + "---|"]
    for variant, name in names.items():
        for difficulty in ("easy", "medium", "hard"):
            cells = [cell.get((variant, difficulty, p), "–") for p in policies]
            if any(c != "–" for c in cells):
                n = rows[(rows["variant"] == variant) & (rows["difficulty"] == difficulty)]["episodes"].max()
                lines.append(f"| {name} | {difficulty.title()} | " + " | ".join(cells) + f" | {int(n)} |")
    return "\n".join(lines) + "\n\nEach cell: success % / collision % / mean ego speed (m/s)."


def bucket_spread_markdown(spread: pd.DataFrame) -> str:
    """:func:`bucket_spread`'s rows as a table."""
    lines = ["| pair of episodes | pairs | vehicles in the merge section (mean abs. difference) | "
             "lane 1 mean speed (m/s) | entry time (s) |", "|---|---|---|---|---|"]
    for _, r in spread.iterrows():
        lines.append(f"| {r['pair']} | {int(r['pairs'])} | {r['vehicles_diff']:.1f} | "
                     f"{r['lane1_speed_diff_mps']:.2f} | {r['entry_time_diff_s']:.1f} |")
    return "\n".join(lines)


def update_roads_page(page: str | os.PathLike = "docs/roads.md",
                      choices: str | os.PathLike = "figures/scenario_choices.csv",
                      spread: str | os.PathLike = "figures/steady/bucket_spread.csv") -> bool:
    """Regenerate the measured blocks of the roads page from the committed CSVs; returns whether it changed."""
    from darom.results.blocks import replace_block

    page = Path(page)
    text = page.read_text()
    new = replace_block(text, "roads-mpc", roads_mpc_markdown(pd.read_csv(choices, keep_default_na=False)))
    if Path(spread).is_file():
        new = replace_block(new, "bucket-spread", bucket_spread_markdown(pd.read_csv(spread)))
    if new != text:
        atomic_write_text(page, new)
    return new != text
