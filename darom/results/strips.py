"""The per-seed scores of the Hard rows a claim reads, as a strip plot per row (issue 37, item 4):
``figures/fig_run_scores_hard.png``.

Small multiples, one panel per metric (:data:`STRIP_METRICS`: success %, collision %, the safety
controller's override share in % of steps, mean ego speed in m/s); y: the Hard rows of
:func:`strip_rows` (every row a claim of :mod:`darom.results.claims` reads, and the MPC for
reference), grouped by whether the safety controller (SC) filters the agent's actions; x: the metric.
Each training seed is one dot: its marker is its seed number (:data:`SEED_MARKERS`, in the legend) and
it is moved up or down by a fixed offset per seed number (no random jitter: the same scores draw the
same file); the row's mean over its seeds is a black tick. A row a claim reads that holds no seed yet
keeps its place, labelled "no seeds yet".

Inputs are the per-seed scores ``run_scores_*.csv`` (:func:`darom.results.claims.read_scores`).
:func:`write_run_scores_figure` draws a figures folder's own; ``python -m darom settle`` (through
:func:`darom.results.interim.write_interim`) and ``python -m darom report`` (through
:func:`darom.results.resultspage.update_results_page`) call it.
"""
from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Iterable

import numpy as np
import pandas as pd

from darom.results.tables import CARRIED_MARK, marked
from darom.results.plots import plt, save_figure
from darom.utils import atomic_write

FIGURE = "fig_run_scores_hard.png"  # in the figures folder (darom.results.folders places it per preset)
STRIP_METRICS = (("success_rate", "success (% of episodes)"), ("collision_rate", "collision (% of episodes)"),
                 ("override_share", "SC override share (% of steps)"), ("avg_velocity", "mean ego speed (m/s)"))
SEED_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*", "<", ">")  # training seed k: SEED_MARKERS[k % 10]
GROUPS = ("safety controller on", "safety controller off", "reference: MPC (no learned agent)")
GROUP_COLORS = ("#1f77b4", "#d62728", "0.35")
DOT_GID, MEAN_GID = "seed-dot", "row-mean"  # the artists' ids (the tests count the dots by them)


def row_label(method: str, profile: str) -> str:
    """How a Hard row is named on the figure and the results page, e.g. ``DAROM-GRU, bimodal``.

    :param method: a name of :data:`darom.agents.methods.METHODS`
    :param profile: the delay profile the row is evaluated under
    """
    from darom.agents.methods import get_method

    return get_method(method).label + ("" if profile == "uniform" else f", {profile}")


def claim_rows() -> list[tuple[str, str]]:
    """Every Hard row (method, delay profile) a claim reads (:func:`darom.results.claims.claim_specs`),
    once, in the order of the claims."""
    from darom.results.claims import STATEMENTS, claim_specs

    rows = [side for c in STATEMENTS for s in claim_specs(c) for side in (s.x, s.y) if side is not None]
    return list(dict.fromkeys(rows))


def _order(method: str, profile: str) -> tuple[int, int, int]:
    from darom.agents.methods import METHODS

    names = list(METHODS)
    group = {"main": 0, "ablation-sc": 2, "ablation": 2}[METHODS[method].group]
    return (group + (profile != "uniform"), names.index(method), 0 if profile == "uniform" else 1)


def strip_rows(scores: pd.DataFrame) -> pd.DataFrame:
    """The rows of the strip plot and of the results page's tables: every row a claim reads
    (:func:`claim_rows`) and the Hard MPC row where ``scores`` holds it, ordered by group
    (:data:`GROUPS`), then main table, delay profiles, ablations.

    :param scores: per-seed scores (``method``, ``difficulty``, ``delay_profile``, ``run`` and the metrics)
    :return: ``method, delay_profile, label, group, sc, n_seeds`` per row (``group`` indexes :data:`GROUPS`)
    """
    from darom.agents.methods import get_method

    hard = scores[scores["difficulty"] == "hard"] if len(scores) else scores
    rows = claim_rows()
    if len(hard) and ("mpc", "uniform") in set(zip(hard["method"], hard["delay_profile"])):
        rows.append(("mpc", "uniform"))
    out = []
    for method, profile in rows:
        m = get_method(method)
        group = 2 if not m.learned else 0 if m.safety else 1
        sel = hard[(hard["method"] == method) & (hard["delay_profile"] == profile)] if len(hard) else hard
        carried = len(sel) > 0 and "carried_from" in sel and bool(sel["carried_from"].notna().any())
        out.append({"method": method, "delay_profile": profile,
                    "label": marked(row_label(method, profile), carried),
                    "group": group, "sc": bool(m.safety), "n_seeds": int(sel["run"].nunique()) if len(sel) else 0})
    df = pd.DataFrame(out)
    keys = [(r["group"], *_order(r["method"], r["delay_profile"])) for _, r in df.iterrows()]
    return df.iloc[sorted(range(len(df)), key=lambda i: keys[i])].reset_index(drop=True)


def seed_offset(seed: int) -> float:
    """The vertical offset of training seed ``seed``'s dot within its row (rows are 1 apart)."""
    k = int(seed) % len(SEED_MARKERS)
    return (k % 5 - 2) * 0.1 + (0.05 if k >= 5 else 0.0)  # seeds 0-4 (the first interim) 0.1 apart, 5-9 between


def draw_run_scores(scores: pd.DataFrame, title: str | None = None) -> plt.Figure:
    """The strip plot of the module docstring, drawn and returned (not saved).

    :param scores: per-seed scores (:func:`darom.results.claims.read_scores`); rows of other difficulties
        are ignored
    :param title: figure title (default: names the seeds and the budget it cannot see)
    """
    rows = strip_rows(scores)
    hard = scores[scores["difficulty"] == "hard"] if len(scores) else scores
    learned = hard[hard["method"] != "mpc"] if len(hard) else hard
    seeds = "protocol" not in learned or set(learned["protocol"].astype(str)) <= {"independent training seeds"}
    unit = "seed" if seeds else "run"  # the paper's protocol (quick): the runs are re-runs of one model
    what = ("each dot is one training seed (MPC: one re-run on other episodes)" if seeds else
            "each dot is one run (a re-run of one model on other episodes: the table's protocol)")
    ys, ticks, y = [], [], 0.0  # a heading line above each group
    for g in sorted(set(rows["group"])):
        ticks.append((y, GROUPS[g], g, True))
        y += 1
        for i in rows.index[rows["group"] == g]:
            ys.append((i, y))
            n = rows.loc[i, "n_seeds"]
            ticks.append((y, f"{rows.loc[i, 'label']} ({f'no {unit}s yet' if n == 0 else f'n = {n}'})", g, False))
            y += 1
    height = 1.2 + 0.26 * max(y, 1)
    fig, axes = plt.subplots(1, len(STRIP_METRICS), figsize=(3.0 * len(STRIP_METRICS) + 2.2, height), sharey=True)
    seeds_seen: set[int] = set()
    for ax, (metric, xlabel) in zip(np.atleast_1d(axes), STRIP_METRICS):
        for i, yy in ys:
            r = rows.loc[i]
            sel = hard[(hard["method"] == r["method"]) & (hard["delay_profile"] == r["delay_profile"])] \
                if len(hard) and metric in hard else hard.iloc[0:0]
            sel = sel[np.isfinite(sel[metric].astype(float))] if len(sel) else sel
            color = GROUP_COLORS[r["group"]]
            for seed, s in sel.groupby("run"):
                seed = int(seed)
                seeds_seen.add(seed)
                dots = ax.scatter(s[metric].astype(float), np.full(len(s), yy + seed_offset(seed)), s=26,
                                  marker=SEED_MARKERS[seed % len(SEED_MARKERS)], facecolor=color, edgecolor="white",
                                  linewidth=0.5, alpha=0.9, zorder=3)
                dots.set_gid(DOT_GID)
            if len(sel):
                mean = ax.scatter([float(sel[metric].astype(float).mean())], [yy], marker="|", s=220, color="black",
                                  linewidth=1.8, zorder=4)
                mean.set_gid(MEAN_GID)
        for yy, _, g, head in ticks:
            if head and yy > 0:
                ax.axhline(yy - 0.5, color="0.6", lw=0.8)
        if metric not in hard:
            ax.text(0.5, 0.5, "not recorded in these tables", transform=ax.transAxes, ha="center", va="center",
                    color="0.4", fontsize="small")
        ax.set_xlabel(xlabel)
        if metric != "avg_velocity":
            ax.set_xlim(-4, 104)
        ax.grid(axis="y", visible=False)
    ax0 = np.atleast_1d(axes)[0]
    ax0.set_yticks([t[0] for t in ticks], [t[1] for t in ticks])
    for label, (_, _, g, head) in zip(ax0.get_yticklabels(), ticks):
        label.set_color(GROUP_COLORS[g])
        if head:
            label.set_fontweight("bold")
    ax0.set_ylim(y - 0.5, -0.6)
    ax0.set_ylabel(f"Hard row (n = {'training seeds' if seeds else 'runs'})")
    handles = [plt.Line2D([], [], ls="", marker=SEED_MARKERS[k % len(SEED_MARKERS)], color="0.3",
                          label=f"{'seed' if seeds else 'run'} {k}") for k in sorted(seeds_seen)]
    handles.append(plt.Line2D([], [], ls="", marker="|", markersize=12, mew=1.8, color="black", label=f"mean of {unit}s"))
    notes = sorted(set(hard["carried_from"].dropna().astype(str))) if len(hard) and "carried_from" in hard else []
    foot = 0.3 * len(notes)  # inches under the legend: what the mark of carried rows means
    fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 11), frameon=False, fontsize="small",
               title=what, title_fontsize="small", bbox_to_anchor=(0.5, foot / height))
    if notes:  # rows carried from an earlier run (darom.results.interim)
        fig.text(0.01, 0.02 / height, "\n".join(f"{CARRIED_MARK.strip()} {n}" for n in notes),
                 fontsize="x-small", color="0.3", va="bottom")
    fig.suptitle(title or f"Per-{unit} scores of the Hard rows the claims read (dots: {unit}s, tick: mean)",
                 fontsize="medium")
    fig.tight_layout(rect=(0, (0.55 + foot) / height, 1, 1))
    return fig


def fig_run_scores(scores: pd.DataFrame, paths: Iterable[str | os.PathLike], title: str | None = None) -> list[Path]:
    """Draw the strip plot (:func:`draw_run_scores`) and save it to each of ``paths``.

    :param scores: per-seed scores (:func:`darom.results.claims.read_scores`)
    :param paths: files to write (format from the suffix)
    :param title: figure title
    """
    return save_figure(draw_run_scores(scores, title), paths)


def write_run_scores_figure(folder: str | os.PathLike, out: str | os.PathLike | None = None) -> Path:
    """Draw the strip plot of ``folder``'s ``run_scores_*.csv`` into ``out`` (default ``folder``/:data:`FIGURE`),
    atomically; a file that holds the same picture already is not touched (a second ``report`` writes nothing).

    :param folder: a figures folder (:mod:`darom.results.folders`)
    :param out: the file to write
    :raises FileNotFoundError: ``folder`` holds no ``run_scores_*.csv``
    """
    from darom.results.claims import SCORE_FILES, read_scores

    folder = Path(folder)
    if not any((folder / f).is_file() for f in SCORE_FILES):
        raise FileNotFoundError(f"no per-seed scores in {folder} (none of {', '.join(SCORE_FILES)}): "
                                "python -m darom settle or the notebooks 03-05 write them")
    path = Path(out) if out is not None else folder / FIGURE
    fig = draw_run_scores(read_scores(folder))
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=150, bbox_inches="tight")  # as save_figure does
    plt.close(fig)
    data = buf.getvalue()
    if path.is_file() and path.read_bytes() == data:  # the same scores: the file is left as it is
        return path
    return atomic_write(path, lambda tmp: Path(tmp).write_bytes(data))
