"""What the campaign showed: the generated blocks of ``docs/results.md`` about the claims, the safety
controller's share of the driving, the per-seed scores and the MPC (issue 37, item 4).

:func:`update_results_page` rewrites, between their markers (``<!-- name:start -->`` …
``<!-- name:end -->``, :func:`darom.results.blocks.replace_block`), the blocks of :data:`PAGE_BLOCKS`
from a figures folder's ``table_claims.csv`` (:mod:`darom.results.claims`) and per-seed scores
``run_scores_*.csv``, and draws the strip plot ``fig_run_scores_hard.png`` there
(:mod:`darom.results.strips`); the page's hand-written text outside the markers is kept as it is:

- ``claims-detail``: per claim its verdict, test, interim, n, numbers, and for a claim not decided the
  n of its next interim (from its verdict) and the seeds each row it reads holds;
- ``override-share``: per Hard row, SC on or off, n seeds, the mean override share (% of steps) and the
  mean success, each with its 95 % percentile-bootstrap interval over seeds;
- ``run-scores``: the strip plot;
- ``mpc-comparison``: the learned Hard rows beside the MPC row (success, collisions, speed; ours − MPC).

It runs inside ``python -m darom report`` and ``python -m darom settle`` (both through
:func:`darom.results.pages.update_docs`, which only the headline preset's README reaches:
:mod:`darom.results.folders`), and alone as
``python -m darom.results.resultspage [--page docs/results.md] [--figures figures] [--preset laptop]``.
The output depends only on the files read: a second call changes nothing.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from darom.results.blocks import _rel, replace_block
from darom.utils import atomic_write_text

PAGE_BLOCKS = ("claims-detail", "override-share", "run-scores", "mpc-comparison")
CLAIMS_FILE = "table_claims.csv"
DECIDED = ("reproduced", "not reproduced")


def _mean_interval(values: pd.Series | None, digits: int = 1) -> str:
    """``mean [low, high]`` over seeds (:func:`darom.experiments.metrics.seed_interval`), ``–`` for none."""
    from darom.experiments.metrics import seed_interval

    if values is None or len(values) == 0:
        return "–"
    low, high = seed_interval(list(values))
    band = f" [{low:.{digits}f}, {high:.{digits}f}]" if not np.isnan(low) else ""
    return f"{values.mean():.{digits}f}{band}"


def _hard_row(scores: pd.DataFrame, method: str, profile: str) -> pd.DataFrame:
    """The per-seed scores of one Hard row."""
    return scores[(scores["method"] == method) & (scores["difficulty"] == "hard") & (scores["delay_profile"] == profile)]


def _row_values(scores: pd.DataFrame, method: str, profile: str, metric: str) -> pd.Series | None:
    sel = _hard_row(scores, method, profile)
    if sel.empty or metric not in sel:
        return None
    v = sel.sort_values("run")[metric].astype(float).dropna()
    return v if len(v) else None


def _seeds(scores: pd.DataFrame, method: str, profile: str) -> list[int]:
    return sorted(int(r) for r in _hard_row(scores, method, profile)["run"].dropna().unique())


def _held(label: str, seeds: list[int]) -> str:
    return f"{label}: {len(seeds)}" + (f" (seeds {_seed_list(seeds)})" if seeds else "")


def _seed_list(seeds: Sequence[int]) -> str:
    if not seeds:
        return "none"
    if list(seeds) == list(range(seeds[0], seeds[-1] + 1)) and len(seeds) > 2:
        return f"{seeds[0]}–{seeds[-1]}"
    return ", ".join(map(str, seeds))


def read_claims_table(figures: Path) -> pd.DataFrame:
    """``table_claims.csv`` of ``figures``, every cell as text.

    :raises FileNotFoundError: it is not there (``python -m darom claims`` writes it)
    """
    path = figures / CLAIMS_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist: python -m darom claims (or report, or settle) writes it")
    return pd.read_csv(path, dtype=str, keep_default_na=False)


def claims_detail_block(claims: pd.DataFrame, scores: pd.DataFrame, preset: str) -> str:
    """The ``claims-detail`` block: per claim of ``claims`` (``table_claims.csv``) its verdict, test, interim,
    n and numbers as the table has them, and what a claim not decided still needs.

    :param claims: ``table_claims.csv`` as text (:func:`read_claims_table`)
    :param scores: the per-seed scores the claims were decided from (:func:`darom.results.claims.read_scores`)
    :param preset: whose interims (:func:`darom.results.claims.preset_interims`)
    """
    import re

    from darom.results.claims import claim_specs
    from darom.results.strips import row_label

    out = [f"Generated from `{CLAIMS_FILE}` (its verdicts as they are) and the per-seed scores `run_scores_*.csv` "
           f"(the seeds each row holds) of preset `{preset}`.", ""]
    for _, r in claims.iterrows():
        out += [f"#### Claim {r['claim']}: {r['statement']}", "",
                f"- **Verdict:** {r['verdict']}; n = {r['n']} training seeds per row; interim: {r['interim']}",
                f"- **Test:** {r['test']}", f"- **Numbers** (mean [95 % percentile-bootstrap interval over seeds]): "
                                           f"{r['numbers'] or '–'}"]
        target = re.search(r"at n = (\d+)", r["verdict"])  # "pending (first interim at n = 5)", "open (next ...)"
        if r["verdict"] in DECIDED:
            out.append("- **Still needs:** nothing; decided (a decided comparison stops: its rows get no more seeds "
                       "for this claim)")
        elif target and str(r["claim"]).isdigit():
            rows = dict.fromkeys(side for s in claim_specs(int(r["claim"])) for side in (s.x, s.y) if side is not None)
            held = [_held(row_label(m, p), _seeds(scores, m, p)) for m, p in rows]
            out.append(f"- **Still needs:** the next interim, n = {target.group(1)} training seeds per row of its "
                       f"comparisons still open; seeds held now by the rows it reads: {'; '.join(held)}")
        if r.get("settle"):
            out.append(f"- **To settle:** {r['settle']}")
        out.append("")
    return "\n".join(out).strip()


def override_share_block(scores: pd.DataFrame) -> str:
    """The ``override-share`` block: per Hard row of :func:`darom.results.strips.strip_rows`, whether the
    safety controller is on, n seeds, the mean override share (% of steps) and the mean success (%)."""
    from darom.results.strips import strip_rows

    out = ["Generated from `run_scores_*.csv` (column `override_share`: the share of the episode's steps on which "
           "the safety controller replaced the agent's action, averaged over the row's table episodes per seed). "
           "Mean [95 % percentile-bootstrap interval over seeds].", "",
           "| Hard row | SC | n seeds | SC override share (% of steps) | success (% of episodes) |",
           "|---|---|---|---|---|"]
    for _, r in strip_rows(scores).iterrows():
        m, p = r["method"], r["delay_profile"]
        share = _mean_interval(_row_values(scores, m, p, "override_share")) if r["sc"] else "– (no controller)"
        out.append(f"| {r['label']} | {'on' if r['sc'] else 'off'} | {r['n_seeds']} | {share} | "
                   f"{_mean_interval(_row_values(scores, m, p, 'success_rate'))} |")
    return "\n".join(out)


def run_scores_block(figures: Path, page_dir: Path, scores: pd.DataFrame) -> str:
    """The ``run-scores`` block: the strip plot (:mod:`darom.results.strips`) and what it shows."""
    from darom.results.claims import SCORE_FILES
    from darom.results.strips import FIGURE, strip_rows

    rows = strip_rows(scores)
    dots = int(rows["n_seeds"].sum())
    files = ", ".join(f"`{f}`" for f in SCORE_FILES if (figures / f).is_file())
    empty = [r["label"] for _, r in rows.iterrows() if r["n_seeds"] == 0]
    return "\n".join([
        f"Drawn by `darom.results.strips.fig_run_scores` from {files}: {len(rows)} Hard rows, {dots} (row, seed) "
        "pairs, each one dot per panel (marker: the training seed's number; black tick: the row's mean)."
        + (f" Rows a claim reads that hold no seed yet: {', '.join(empty)}." if empty else ""), "",
        f"![Per-seed scores of the Hard rows]({_rel(figures / FIGURE, page_dir)})"])


def mpc_comparison_block(scores: pd.DataFrame) -> str:
    """The ``mpc-comparison`` block: every learned Hard row with seeds beside the Hard MPC row (success,
    collisions, mean speed: ours, ours − MPC with our interval shifted by the MPC's mean; seeds at or above
    the MPC's success)."""
    from darom.results.strips import strip_rows

    rows = strip_rows(scores)
    metrics = (("success_rate", "success %"), ("collision_rate", "collision %"), ("avg_velocity", "speed m/s"))
    mpc = {k: _row_values(scores, "mpc", "uniform", k) for k, _ in metrics}
    if mpc["success_rate"] is None:
        return "_No Hard MPC row in `run_scores_main.csv` yet: the main table's notebook (`03_main_results`) writes it._"
    base = {k: float(v.mean()) for k, v in mpc.items() if v is not None}
    out = ["Generated from `run_scores_*.csv`. The MPC is a deterministic controller: its "
           f"{len(mpc['success_rate'])} runs are the same controller on different episodes. Ours − MPC is the "
           "difference of the means, with our 95 % percentile-bootstrap interval over seeds shifted by the "
           "MPC's mean.", "",
           "MPC, Hard: " + "; ".join(f"{name} {base[k]:.1f}" for k, name in metrics if k in base) + ".", "",
           "| Hard row | SC | n seeds | " + " | ".join(f"{name} | − MPC" for _, name in metrics)
           + " | seeds at MPC's success or above |", "|---|---|---|" + "---|---|" * len(metrics) + "---|"]
    from darom.experiments.metrics import seed_interval

    for _, r in rows[rows["method"] != "mpc"].iterrows():
        if r["n_seeds"] == 0:
            continue
        cells = []
        for k, _ in metrics:
            v = _row_values(scores, r["method"], r["delay_profile"], k)
            if v is None or k not in base:
                cells += ["–", "–"]
                continue
            low, high = seed_interval(list(v))
            band = f" [{low - base[k]:+.1f}, {high - base[k]:+.1f}]" if not np.isnan(low) else ""
            cells += [f"{v.mean():.1f}", f"{v.mean() - base[k]:+.1f}{band}"]
        s = _row_values(scores, r["method"], r["delay_profile"], "success_rate")
        reach = f"{int((s >= base['success_rate'] - 1e-9).sum())} of {len(s)}" if s is not None else "–"
        out.append(f"| {r['label']} | {'on' if r['sc'] else 'off'} | {r['n_seeds']} | " + " | ".join(cells)
                   + f" | {reach} |")
    return "\n".join(out)


def results_page_blocks(figures: str | os.PathLike, preset: str, page_dir: str | os.PathLike) -> dict[str, str]:
    """Every block of :data:`PAGE_BLOCKS`, from ``figures``' ``table_claims.csv`` and ``run_scores_*.csv``.

    :param figures: the figures folder (:mod:`darom.results.folders`)
    :param preset: the preset the tables come from
    :param page_dir: the folder of the page (for the image's relative link)
    :raises FileNotFoundError: ``table_claims.csv`` or every ``run_scores_*.csv`` is missing
    """
    from darom.results.claims import SCORE_FILES, read_scores

    figures = Path(figures)
    claims = read_claims_table(figures)
    if not any((figures / f).is_file() for f in SCORE_FILES):
        raise FileNotFoundError(f"no per-seed scores in {figures} (none of {', '.join(SCORE_FILES)}): "
                                "python -m darom settle or the notebooks 03-05 write them")
    scores = read_scores(figures)
    return {"claims-detail": claims_detail_block(claims, scores, preset),
            "override-share": override_share_block(scores),
            "run-scores": run_scores_block(figures, Path(page_dir), scores),
            "mpc-comparison": mpc_comparison_block(scores)}


def update_results_page(page: str | os.PathLike, figures: str | os.PathLike, preset: str) -> bool:
    """Rewrite the blocks of :data:`PAGE_BLOCKS` in ``page`` and draw the strip plot into ``figures``
    (:func:`darom.results.strips.write_run_scores_figure`); everything is read and checked before anything
    is written. Returns whether the page's text changed.

    :param page: the results page (``docs/results.md``), with one start and one end marker per block
    :param figures: the figures folder of ``preset`` (:func:`darom.results.folders.preset_folders`)
    :param preset: a name of :data:`darom.experiments.presets.PRESETS`
    :raises ValueError: an unknown preset, a page without a block's markers, or a folder another preset owns
    :raises FileNotFoundError: the page, ``table_claims.csv`` or every ``run_scores_*.csv`` is missing
    """
    from darom.experiments.presets import get_preset
    from darom.results.folders import check_own
    from darom.results.strips import write_run_scores_figure

    get_preset(preset)
    page, figures = Path(page), Path(figures)
    if not page.is_file():
        raise FileNotFoundError(f"results page {page} does not exist")
    check_own(preset, figures=figures, docs=page.parent)
    text = new = page.read_text()
    for name, body in results_page_blocks(figures, preset, page.parent).items():
        new = replace_block(new, name, body)
    write_run_scores_figure(figures)
    if new != text:
        atomic_write_text(page, new)
    return new != text


def main(argv: list[str] | None = None) -> int:
    """``python -m darom.results.resultspage``: rewrite the results page's blocks (module docstring)."""
    from darom.results.folders import HEADLINE_PRESET, REPO_ROOT

    parser = argparse.ArgumentParser(prog="python -m darom.results.resultspage", description=__doc__.splitlines()[0])
    parser.add_argument("--page", default=str(REPO_ROOT / "docs" / "results.md"))
    parser.add_argument("--figures", default=str(REPO_ROOT / "figures"))
    parser.add_argument("--preset", default=HEADLINE_PRESET)
    args = parser.parse_args(argv)
    try:
        changed = update_results_page(args.page, args.figures, args.preset)
    except (ValueError, OSError) as exc:
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    print(f"{args.page}: {'rewritten' if changed else 'unchanged'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
