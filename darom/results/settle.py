"""What the open claims need at their next interim: ``python -m darom settle --preset P --dry-run``.

From the decisions so far (:func:`darom.results.claims.check_claim` over the per-seed scores of a figures
folder), each claim that is pending or open needs its rows brought to the next interim's n
(:data:`darom.results.claims.INTERIMS`); a comparison already decided at a look needs no more seeds (it
has stopped), so at an open claim only the rows of its undecided comparisons count. This module lists the
Hard training runs (method, seed) and the evaluations (method, delay profile, seed) that are missing for
that, and estimates their compute from the measured runs (``compute_training.csv``: the median wall time
of the preset's finished Hard runs of the method, or of its variant without ``-sc``, else of all;
``compute_evaluation.csv``: the median wall seconds per evaluated seed). It trains nothing.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from darom.results import claims as C
from darom.results.sequential import OPEN, decide


def _rows_needed(claim: int, scores: pd.DataFrame) -> tuple[str, int | None, list[tuple[str, str]]]:
    """The claim's verdict, the n of its next interim (``None``: decided or past the last) and its rows that need it."""
    specs = C.claim_specs(claim)
    made = [C.comparison(s, scores) for s in specs]
    if any(isinstance(m, str) for m in made):
        return C.PENDING_FIRST, C.INTERIMS[0], _sides(specs)
    d = decide(made, C.INTERIMS, C.ALPHA, C.POWER, C.EXACT_LIMIT, C.PERMUTATIONS)
    if d.look is None:
        return d.verdict, C.INTERIMS[0], _sides(specs)
    if not d.verdict.startswith(C.OPEN_):
        return d.verdict, None, []
    undecided = [s for s, o in zip(specs, d.outcomes) if o.decision == OPEN]
    return d.verdict, C.INTERIMS[d.look], _sides(undecided)


def _sides(specs: list[C.Spec]) -> list[tuple[str, str]]:
    return list(dict.fromkeys(side for s in specs for side in [s.x] + ([s.y] if s.y is not None else [])))


def _seconds(table: pd.DataFrame | None, method: str, column: str, per: str | None = None) -> float:
    if table is None or table.empty:
        return float("nan")
    for name in (method, method.removesuffix("-sc")):
        sel = table[table["method"] == name]
        if not sel.empty:
            values = sel[column] / (sel[per] if per else 1)
            return float(np.median(values))
    return float(np.median(table[column] / (table[per] if per else 1)))


def settle_plan(figures: str | os.PathLike = "figures", preset: str = "laptop") -> dict[str, Any]:
    """The training runs and evaluations the open claims need at their next interim, with estimated compute.

    :param figures: the folder of ``run_scores_*.csv`` and ``compute_*.csv``
    :param preset: whose measured compute is used and whose grid the commands name
    :return: ``claims`` (per claim: verdict, next interim n, rows), ``training`` and ``evaluations`` (what is
        missing), ``hours`` (estimated wall hours, one process), ``commands``
    """
    from darom.experiments.presets import get_preset

    get_preset(preset)
    figures = Path(figures)
    scores = C.read_scores(figures)
    train = pd.read_csv(figures / "compute_training.csv") if (figures / "compute_training.csv").is_file() else None
    if train is not None:
        train = train[(train["difficulty"] == "hard") & (train["preset"] == preset) & train["complete"].astype(bool)]
    evals = pd.read_csv(figures / "compute_evaluation.csv") if (figures / "compute_evaluation.csv").is_file() \
        else None
    if evals is not None:
        evals = evals[evals["difficulty"] == "hard"]
    per_claim, training, evaluations = {}, {}, {}
    for claim in C.STATEMENTS:
        verdict, n, rows = _rows_needed(claim, scores)
        per_claim[claim] = {"verdict": verdict, "next_n": n, "rows": [f"{m}/{p}" for m, p in rows],
                            "command": C.settle_run(claim, n, preset) if n else ""}
        for method, profile in rows:
            have = set(scores.loc[(scores["method"] == method) & (scores["delay_profile"] == profile)
                                  & (scores["difficulty"] == "hard"), "run"].astype(int))
            for seed in range(n):
                if seed not in have:
                    evaluations[(method, profile, seed)] = _seconds(evals, method, "wall_s", "chunks")
                    # the profile rows play the uniform-trained model: one training run per (method, seed)
                    have_trained = set(scores.loc[(scores["method"] == method) & (scores["difficulty"] == "hard"),
                                                  "run"].astype(int))
                    if seed not in have_trained:
                        training[(method, seed)] = _seconds(train, method, "wall_s")
    hours = (np.nansum(list(training.values())) + np.nansum(list(evaluations.values()))) / 3600.0
    return {"preset": preset, "claims": per_claim,
            "training": [{"method": m, "difficulty": "hard", "seed": s, "wall_s": round(w, 1)}
                         for (m, s), w in sorted(training.items())],
            "evaluations": [{"method": m, "delay_profile": p, "seed": s, "wall_s": round(w, 1)}
                            for (m, p, s), w in sorted(evaluations.items())],
            "hours": round(float(hours), 2)}


def settle_text(plan: dict[str, Any]) -> str:
    """The plan as lines for the terminal."""
    out = [f"settle --preset {plan['preset']} --dry-run: what the open claims need at their next interim"]
    for claim, c in plan["claims"].items():
        need = f"n = {c['next_n']} for {', '.join(c['rows'])}" if c["next_n"] else "nothing (decided)"
        out.append(f"  claim {claim}: {c['verdict']}; needs {need}")
    by_method: dict[str, list[int]] = {}
    for t in plan["training"]:
        by_method.setdefault(t["method"], []).append(t["seed"])
    out.append(f"  {len(plan['training'])} Hard training runs: " +
               "; ".join(f"{m} seeds {' '.join(map(str, s))}" for m, s in by_method.items()))
    out.append(f"  {len(plan['evaluations'])} evaluations (row × seed); estimated {plan['hours']:.1f} wall hours "
               "in one process (median measured run of each method, figures/compute_*.csv)")
    return "\n".join(out)
