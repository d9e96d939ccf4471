"""The paper's tables from evaluation summaries, as CSV, Markdown and LaTeX (booktabs).

The CSV keeps numbers (``<metric>_mean``, ``<metric>_ci95`` (Student-t half-width) and
``<metric>_low`` / ``_high`` (the percentile-bootstrap interval over seeds,
:func:`darom.experiments.metrics.seed_interval`)) for machines; Markdown and LaTeX show
``mean [low, high]`` in the paper's layout, so that no printed interval of a rate leaves [0, 100].
Every table has the safety controller's override share (% of steps); the ablation table says
which rows have the controller; the main table says each row's training seeds and SAC steps, so a row that
trained on a smaller budget shows it. Every file is written atomically.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import pandas as pd

from darom.utils import atomic_write, atomic_write_text
from darom.validation import check_choice

HEADERS = {
    "success_rate": "Success Rate (%)", "collision_rate": "Collision Rate (%)",
    "no_merge_rate": "No Merge Rate (%)", "avg_return": "Avg. Return",
    "avg_velocity": "Avg. Ego Vel. (m/s)", "avg_jerk": "Avg. Jerk (m/s³)",
    "override_share": "SC Overrides (% steps)",
}
RATE_METRICS = ("success_rate", "collision_rate", "no_merge_rate", "override_share")  # %, kept in [0, 100]
KINDS: dict[str, dict[str, Any]] = {
    "main": {"keys": [("difficulty", "Difficulty"), ("label", "Method")],
             "metrics": list(HEADERS)},
    "ablation": {"keys": [("label", "Ablation Variant")],
                 "metrics": ["success_rate", "collision_rate", "no_merge_rate", "avg_return", "override_share"]},
    "delay_profiles": {"keys": [("delay_profile", "Delay Profile")],
                       "metrics": ["success_rate", "collision_rate", "no_merge_rate", "avg_return", "override_share"]},
}
CAPTIONS = {  # table file -> its LaTeX caption, the same whichever writer (notebook or ``settle``) writes it
    "table_main_results": "Comparative performance of DAROM variants and baselines",
    "table_ablation": "Ablation study (Hard)",
    "table_ablation_sc": "Ablation study with the safety controller on every row (Hard)",
    "table_delay_profiles": "DAROM-GRU trained on uniform delays, evaluated on five profiles (Hard)",
}


def summaries_frame(summaries: Iterable[dict[str, Any]], preset: str | None = None) -> pd.DataFrame:
    """One numeric row per evaluation summary (see :func:`darom.experiments.evaluation.evaluate`).

    :param preset: when given, each row also records it (``preset``) and its training
        budget (``timesteps``, env steps per agent; empty for the MPC), so that a table
        says which budget produced it (:mod:`darom.results.report` reads them)
    """
    from darom.agents.methods import get_method
    from darom.experiments.presets import get_preset, steps_for

    cfg = get_preset(preset) if preset is not None else None
    rows = []
    for s in summaries:
        row = {k: s.get(k) for k in ("method", "label", "difficulty", "delay_profile", "n_episodes",
                                      "n_seeds", "protocol", "interval")}
        row["model_env_steps"] = s.get("model_env_steps")  # per seed, "/"-joined: which model each played
        row["road"] = summary_road(s)
        if s.get("archived_note"):  # archived episodes of another key stood in (--accept-archived)
            row["archived_note"] = s["archived_note"]
        if cfg is not None:
            row["preset"] = preset
            row["timesteps"] = steps_for(cfg, s["method"], s["difficulty"]) if get_method(s["method"]).learned \
                else None
        for metric in HEADERS:
            cell = s.get(metric) or {"mean": np.nan, "ci95": np.nan}  # absent: a summary made before it existed
            row[f"{metric}_mean"], row[f"{metric}_ci95"] = cell["mean"], cell["ci95"]
            row[f"{metric}_low"], row[f"{metric}_high"] = cell.get("low", np.nan), cell.get("high", np.nan)
        faults = s.get("sim_error_rate", {"mean": 0.0, "ci95": 0.0})  # absent: made before faults were counted
        row["sim_error_rate_mean"], row["sim_error_rate_ci95"] = faults["mean"], faults["ci95"]
        rows.append(row)
    return pd.DataFrame(rows)


def summary_road(summary: dict[str, Any]) -> str:
    """The road (``darom.scenario.config.ROADS``) an evaluation summary was played on. A summary made
    before the ``road`` key existed (its key has no ``format``) was played on the steady road, then the
    only one."""
    key = summary.get("key") or {}
    if "format" not in key:
        return "steady"
    return (key.get("env_config") or {}).get("road", "paper")


def road_of(df: pd.DataFrame) -> str:
    """The road of a table (its ``road`` column; a table without one predates the key: ``"steady"``);
    several roads in one table are "mixed"."""
    roads = set(df["road"].dropna().astype(str)) if "road" in df else {"steady"}
    return roads.pop() if len(roads) == 1 else "mixed"


def _nan(x: Any) -> bool:
    return x is None or (isinstance(x, (float, np.floating)) and np.isnan(x))


def _cell(mean: float, ci: float, low: float = np.nan, high: float = np.nan, rate: bool = False) -> str:
    """``mean [low, high]``; without a bootstrap interval the Student-t one (a rate's clipped to [0, 100])."""
    if _nan(mean):
        return "–"
    if _nan(low) or _nan(high):
        if _nan(ci):
            return f"{mean:.2f}"
        low, high = mean - ci, mean + ci
        if rate:
            low, high = max(low, 0.0), min(high, 100.0)
    return f"{mean:.2f} [{low:.2f}, {high:.2f}]"


def _count(value: Any) -> str:
    """A whole number with thousands separators, ``–`` where there is none (the MPC trains no steps)."""
    return "–" if value is None or pd.isna(value) else f"{int(value):,}"


def _column(df: pd.DataFrame, name: str) -> list[Any]:
    return list(df[name]) if name in df else [np.nan] * len(df)


def format_table(df: pd.DataFrame, kind: str = "main") -> pd.DataFrame:
    """Strings in the paper's layout for a table kind (``main``, ``ablation``, ``delay_profiles``)."""
    check_choice("table kind", kind, tuple(KINDS))
    spec = KINDS[kind]
    out = pd.DataFrame({header: df[col].astype(str).str.title() if col == "difficulty" or col == "delay_profile"
                        else df[col] for col, header in spec["keys"]})
    if kind == "ablation":
        from darom.agents.methods import get_method

        out.insert(1, "Safety Controller", ["with SC" if get_method(m).safety else "without SC" for m in df["method"]])
    if kind == "main":  # the budget each row holds at, in the table itself (a carried row may train less)
        out.insert(2, "Seeds", [_count(v) for v in _column(df, "n_seeds")])
        out.insert(3, "SAC Steps", [_count(v) for v in _column(df, "timesteps")])
    for metric in spec["metrics"]:
        out[HEADERS[metric]] = [_cell(*v, rate=metric in RATE_METRICS) for v in zip(
            _column(df, f"{metric}_mean"), _column(df, f"{metric}_ci95"), _column(df, f"{metric}_low"),
            _column(df, f"{metric}_high"))]
    return out.reset_index(drop=True)


ABLATION_NOTE = ("The paper's comparison is the full augmented state with the safety controller against the "
                 "variants without it: it confounds the state with the controller and decides nothing. Claim 4 "
                 "compares with the controller held fixed (`*-sc` variants against DAROM-GRU; variants without "
                 "SC against DAROM-GRU w/o SC): docs/preregistration.md.")


def protocol_note(df: pd.DataFrame) -> str:
    """One line under a Markdown table: what the ± intervals are over (from the summaries' ``protocol``)."""
    if "protocol" not in df or df.empty:
        return ""
    parts = set(df["protocol"].dropna().astype(str))
    protocols = "; ".join(sorted(parts))
    training = {p for p in parts if p.startswith("independent training seeds")}
    # what n counts: independent training seeds, re-runs (evaluation seeds) of one model, or both in one table
    kind = "training seeds" if parts and parts == training else "seeds" if training else "evaluation seeds"
    seeds = sorted(set(df["n_seeds"].dropna().astype(int))) if "n_seeds" in df else []
    episodes = sorted(set(df["n_episodes"].dropna().astype(int))) if "n_episodes" in df else []
    intervals = "; ".join(sorted(set(df["interval"].dropna().astype(str)))) if "interval" in df else ""
    archived = sorted(set(df["archived_note"].dropna().astype(str))) if "archived_note" in df else []
    carried = sorted(set(df["carried_from"].dropna().astype(str))) if "carried_from" in df else []
    bootstrap = "low" in "".join(df.columns)
    interval = "95 % percentile-bootstrap interval over seeds" if bootstrap else (intervals or "1.96·sd/√n")
    return (f"\nMean [{interval}] over n = {'/'.join(map(str, seeds))} {kind} of "
            f"{'/'.join(map(str, episodes))} episodes each; seeds are: {protocols}. Road: {road_of(df)}.\n"
            + "".join(f"Some rows are {n} (used with --accept-archived).\n" for n in archived)
            + "".join(f"Rows marked{CARRIED_MARK} are {n}.\n" for n in carried))


def with_reference(ablation: pd.DataFrame, main: str | os.PathLike) -> pd.DataFrame:
    """The ablation table with the Hard DAROM-GRU w/o SC row of the main table ``main`` (a CSV) appended: claim 4
    compares the variants without the controller against it. Only a main table of the same preset and road
    counts; an ablation table that has the row, or no such main table, is returned as it is."""
    from darom.agents.methods import get_method

    path = Path(main)
    if "darom-gru-nosc" in set(ablation["method"]) or not path.is_file() \
            or all(get_method(m).safety for m in ablation["method"]):  # the variants with SC: no such reference
        return ablation
    other = pd.read_csv(path)
    ref = other[(other["method"] == "darom-gru-nosc") & (other["difficulty"] == "hard")
                & (other["delay_profile"] == "uniform")]
    same = all(set(ref[c].astype(str)) == set(ablation[c].astype(str)) for c in ("preset", "road")
               if c in ref and c in ablation)
    return pd.concat([ablation, ref], ignore_index=True) if not ref.empty and same else ablation


def write_table(df: pd.DataFrame, name: str, kind: str = "main", folder: str | os.PathLike = "figures",
                caption: str | None = None) -> dict[str, Path]:
    """Write ``<name>.csv`` (numbers), ``<name>.md`` and ``<name>.tex`` (booktabs) into ``folder``; an ablation
    table gets the main table's DAROM-GRU w/o SC row from ``folder`` (:func:`with_reference`).

    :param caption: the LaTeX caption; by default the table's own (:data:`CAPTIONS`)."""
    folder = Path(folder)
    caption = CAPTIONS.get(name) if caption is None else caption
    if kind == "ablation":  # claim 4's reference without the controller, from the main table beside it
        df = label_ablation(with_reference(df, folder / "table_main_results.csv"))
    pretty = format_table(df, kind)
    paths = {"csv": atomic_write(folder / f"{name}.csv", lambda tmp: df.to_csv(tmp, index=False))}
    note = protocol_note(df) + (f"\n{ABLATION_NOTE}\n" if kind == "ablation" else "")
    paths["md"] = atomic_write_text(folder / f"{name}.md", pretty.to_markdown(index=False, disable_numparse=True)
                                    + "\n" + note)
    n_keys = pretty.shape[1] - len(KINDS[kind]["metrics"])  # the key and budget columns, left-aligned
    tex = pretty.style.hide(axis="index").to_latex(
        hrules=True, column_format="l" * n_keys + "c" * (pretty.shape[1] - n_keys), caption=caption)
    paths["tex"] = atomic_write_text(folder / f"{name}.tex", tex.replace("±", r"$\pm$").replace("³", r"$^3$"))
    return paths


def write_frame(df: pd.DataFrame, name: str, folder: str | os.PathLike = "figures",
                caption: str | None = None) -> dict[str, Path]:
    """Write any small table as ``<name>.csv``, ``.md`` and booktabs ``.tex``."""
    folder = Path(folder)
    paths = {"csv": atomic_write(folder / f"{name}.csv", lambda tmp: df.to_csv(tmp, index=False))}
    paths["md"] = atomic_write_text(folder / f"{name}.md", df.to_markdown(index=False) + "\n")
    tex = df.style.hide(axis="index").to_latex(hrules=True, caption=caption)
    paths["tex"] = atomic_write_text(folder / f"{name}.tex", tex.replace("ω", r"$\omega$"))
    return paths


CARRIED_MARK = " †"  # appended to the label of a row carried from an earlier run (darom.results.interim)


def is_carried(label: Any) -> bool:
    """Whether a row's label carries :data:`CARRIED_MARK`."""
    return str(label).endswith(CARRIED_MARK)


def marked(label: Any, carried: bool = True) -> str:
    """``label`` with :data:`CARRIED_MARK` exactly once when ``carried``, without it otherwise."""
    base = str(label).removesuffix(CARRIED_MARK)
    return base + CARRIED_MARK if carried else base
FULL_STATE_LABEL = "Full Augmented State"  # the ablation table's name of the full DAROM-GRU row


def label_ablation(df: pd.DataFrame) -> pd.DataFrame:
    """The ablation table's labels: the full DAROM-GRU row is the paper's "Full Augmented State", DAROM-GRU
    w/o SC (claim 4's reference without the controller) "Full Augmented State w/o SC" (in place)."""
    for method, label in (("darom-gru", FULL_STATE_LABEL), ("darom-gru-nosc", f"{FULL_STATE_LABEL} w/o SC")):
        rows = df["method"] == method  # a carried row keeps its mark (darom.results.interim)
        df.loc[rows, "label"] = [marked(label, is_carried(x)) for x in df.loc[rows, "label"]]
    return df


PAPER_RESULTS = Path(__file__).resolve().parents[1] / "data" / "paper_results.csv"  # package data (darom/data)


def paper_results(table: str) -> pd.DataFrame:
    """The paper's numbers of a table (``main``, ``ablation``, ``delay_profiles``) from ``data/``."""
    df = pd.read_csv(PAPER_RESULTS)
    if table not in set(df["table"]):
        raise ValueError(f"unknown paper table {table!r}; allowed: {', '.join(sorted(set(df['table'])))}")
    return df[df["table"] == table].reset_index(drop=True)


def compare_with_paper(ours: pd.DataFrame, table: str,
                       metrics: tuple[str, ...] = ("success_rate", "collision_rate", "no_merge_rate", "avg_return")
                       ) -> pd.DataFrame:
    """Our means beside the paper's, one row per (method, difficulty, delay profile)."""
    keys = ["method", "difficulty", "delay_profile"]
    paper = paper_results(table)[keys + [f"{m}_mean" for m in metrics]]
    mine = ours[keys + [f"{m}_mean" for m in metrics]]
    both = mine.merge(paper, on=keys, how="left", suffixes=("", "_paper"))
    cols = keys + [c for m in metrics for c in (f"{m}_mean", f"{m}_mean_paper")]
    return both[cols].rename(columns=lambda c: c.replace("_mean_paper", " (paper)").replace("_mean", " (ours)"))
