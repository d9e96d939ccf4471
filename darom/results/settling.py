"""What ``python -m darom settle`` trains for a claim's rows: the training seeds each lacks, and the "To
settle" entry of the claims table that says so (:func:`settle_text`).

A row is a Hard table row (method, delay profile) of the per-seed scores ``run_scores_*.csv``
(:func:`darom.results.claims.read_scores`); which rows a claim's next interim needs is
:func:`darom.results.claims.open_rows`. ``settle`` brings every such row to seeds ``0..n−1``
(:func:`darom.results.campaign.groups`), so the seeds it trains are those of ``0..n−1`` a row lacks.
"""
from __future__ import annotations

from typing import Sequence

import pandas as pd

Row = tuple[str, str]  # (method, delay profile) of a Hard table row
INDEPENDENT = "independent training seeds"  # the protocol of the only rows a claim counts


def seeds_held(scores: pd.DataFrame, row: Row) -> list[int]:
    """The training seeds a Hard row holds in ``scores``, sorted (the runs of a row of another protocol, e.g.
    re-runs of one model, are no training seeds: none; nor are the seeds of a row carried from an earlier run,
    ``carried_from`` set by :func:`darom.results.interim.read_carry`: ``settle`` trains them all again)."""
    sel = scores[(scores["method"] == row[0]) & (scores["difficulty"] == "hard") & (scores["delay_profile"] == row[1])]
    if "protocol" in sel:
        sel = sel[sel["protocol"].astype(str) == INDEPENDENT]
    if "carried_from" in sel:
        sel = sel[sel["carried_from"].isna()]
    return sorted(int(r) for r in sel["run"].dropna().unique())


def held_rows(scores: pd.DataFrame, more_than: int) -> dict[Row, int]:
    """Every Hard row of ``scores`` that holds training seeds ``0..n−1`` for some ``n > more_than`` (its own,
    not carried), with the largest such ``n``: the rows a table reads at more seeds than the preset trains,
    which ``settle`` merges again at their n after the archive brought the preset's rows back."""
    hard = scores[scores["difficulty"] == "hard"] if len(scores) else scores
    out: dict[Row, int] = {}
    for row in dict.fromkeys(zip(hard["method"], hard["delay_profile"])) if len(hard) else ():
        held = seeds_held(scores, row)
        n = next((k for k in range(len(held), 0, -1) if held[:k] == list(range(k))), 0)
        if n > more_than:
            out[row] = n
    return out


def settle_seeds(rows: Sequence[Row], scores: pd.DataFrame, n: int) -> dict[str, tuple[int, ...]]:
    """Per method, the training seeds of ``0..n−1`` its ``rows`` lack in ``scores``: what ``settle`` trains
    for them (a row under another delay profile is played with the runs of its method, trained on uniform).

    :param rows: the rows to bring to ``n`` training seeds
    :param scores: per-seed scores
    :param n: the training seeds per row of the next interim
    """
    out: dict[str, set[int]] = {}
    for row in rows:
        held = set(seeds_held(scores, row))
        missing = {s for s in range(n) if s not in held}
        if missing:
            out.setdefault(row[0], set()).update(missing)
    return {m: tuple(sorted(s)) for m, s in out.items()}


def settle_text(rows: Sequence[Row], scores: pd.DataFrame, n: int, preset: str = "laptop") -> str:
    """The "To settle" entry of ``rows``: the ``settle`` call of ``preset`` and what it trains to bring them to
    ``n`` training seeds, e.g. "`python -m darom settle --preset laptop` (to n = 5, trains darom-gru seeds
    3, 4)"; methods that lack the same seeds share one entry, and a method with rows under other delay
    profiles says where it is played."""
    trains = settle_seeds(rows, scores, n)
    by_seeds: dict[tuple[int, ...], list[str]] = {}
    for method, seeds in trains.items():
        profiles = sorted(dict.fromkeys(p for m, p in rows if m == method), key=lambda p: p != "uniform")
        name = method if profiles == ["uniform"] else f"{method} (played under {', '.join(profiles)} delays)"
        by_seeds.setdefault(seeds, []).append(name)
    what = "; ".join(f"{', '.join(names)} seeds {', '.join(map(str, seeds))}" for seeds, names in by_seeds.items())
    cmd = f"`python -m darom settle --preset {preset}`"
    return f"{cmd} (to n = {n}, trains {what})" if what else f"{cmd} (n = {n}: its rows hold these seeds already)"
