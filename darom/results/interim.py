"""The tables of a grid that is part-way: ``python -m darom interim --preset laptop``.

A long preset (``laptop``: 66 training runs, one night or several sittings)
evaluates a table row only when all of the row's training seeds are trained,
and the notebooks need every row. This module shows what the finished part
says while the rest trains:

1. ``python -m darom grid --preset P --trained-only`` evaluates every row whose
   training runs are finished (:func:`darom.experiments.plan.plan`); those evaluations are
   the grid's own and are reused when the whole grid runs;
2. :func:`write_interim` writes the rows evaluated so far as the usual tables
   (``table_main_results``, ``table_ablation``, ``table_delay_profiles``), the
   rliable tables and figure over the Hard rows there are, the strip plot of
   their per-seed scores (``fig_run_scores_hard.png``, :mod:`darom.results.strips`), and the claims'
   verdicts (:func:`darom.results.claims.write_claims`: a claim whose rows are missing
   is ``inconclusive``, "missing"), into a folder of their own (never the
   committed ``figures/`` of the quick run), with ``interim.json`` listing the
   rows evaluated and the rows still missing.

A sitting on a fresh machine has lost the last sitting's run folder. ``--carry FOLDER``
(an earlier interim folder of the same preset and overrides, e.g. the committed one)
keeps the rows it holds that are not evaluated here: their table rows and per-run scores
are copied, their labels marked :data:`CARRIED_MARK` and their ``carried_from`` set to the folder's
``interim.json`` ``note`` (what those rows are; the note under each table says it), and ``interim.json``
names them under ``carried``. ``python -m darom settle`` carries the laptop preset's rows from
``figures/laptop-2026-12-17`` (the first laptop run, trained before complete run keys) until the
campaign has evaluated each of them. (Rows made with
``grid --archive`` need no carrying: their episodes come back, :mod:`darom.experiments.archive`.)

The tables and claims are computed by the same functions as the notebooks'.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Sequence

from darom.results.tables import CARRIED_MARK, marked  # appended to the label of a carried row (tables, scores, figures)
from darom.utils import atomic_write_json

KINDS = {"main": ("table_main_results", "main"), "ablation": ("table_ablation", "ablation"),
         "ablation_sc": ("table_ablation_sc", "ablation"),  # the ablations with the controller (claim 4)
         "delay_profiles": ("table_delay_profiles", "delay_profiles")}  # grid kind -> (table, table kind)


def evaluated_rows(preset: str, runs: str | os.PathLike = "runs", overrides: dict[str, Any] | None = None,
                   seeds: Sequence[int] | None = None
                   ) -> dict[str, tuple[list[dict[str, Any]], list[str], list[str]]]:
    """Per grid kind: the summaries of the rows evaluated so far, the ids of the rest, the ids of all (grid order).

    :param preset: a name of :data:`darom.experiments.presets.PRESETS`
    :param runs: the run folder of the grid
    :param overrides: the grid's preset overrides (``--set``)
    :param seeds: the grid's training seeds (default: the preset's)
    """
    from darom.experiments.evaluation import cached_summary
    from darom.experiments.plan import plan

    out: dict[str, tuple[list[dict[str, Any]], list[str], list[str]]] = {}
    for kind in KINDS:
        p = plan([kind], preset, seeds, runs, overrides)
        found = [(r, cached_summary(r.out, r.key)) for r in p.rows]
        if seeds is None:  # every seed that exists: a row evaluated over other seeds (``settle``) counts too
            found = [(r, s if s is not None else other_seeds_summary(kind, preset, runs, overrides, r))
                     for r, s in found]
        out[kind] = ([s for _, s in found if s is not None], [r.id for r, s in found if s is None],
                     [r.id for r in p.rows])
    return out


def other_seeds_summary(kind: str, preset: str, runs: str | os.PathLike, overrides: dict[str, Any] | None,
                        row: Any) -> dict[str, Any] | None:
    """The summary of ``row`` evaluated over other training seeds than the preset's (``python -m darom
    settle`` brings the rows a claim reads to more seeds), if its key is exactly the one those seeds
    (sorted) give: the same episodes, env and runs, so a row's n is every seed it was evaluated on."""
    import json

    from darom.experiments.evaluation import cached_summary
    from darom.experiments.plan import plan

    try:
        key = json.loads((Path(row.out) / "summary.json").read_text())["key"]
        seeds = sorted(int(s) for s in key["seeds"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if not seeds or seeds == sorted(row.key["seeds"]):
        return None
    found = [r for r in plan([kind], preset, seeds, runs, overrides, methods=[key["method"]],
                             difficulties=[key["difficulty"]], profiles={kind: [key["delay_profile"]]}).rows
             if r.id == row.id]
    return cached_summary(found[0].out, found[0].key) if found else None


def read_carry(folder: str | os.PathLike, preset: str, overrides: dict[str, Any] | None = None
               ) -> dict[str, tuple[Any, Any]]:
    """An earlier interim folder's tables and per-run scores: ``{table: (table rows, run scores)}``, each
    row's label marked :data:`CARRIED_MARK` and its ``carried_from`` the folder's ``note`` (else its path).

    :raises ValueError: no ``interim.json`` there, or one of another preset or other overrides
    """
    from darom.artifacts import has_keys, quote, read_csv, read_json

    record = Path(folder) / "interim.json"
    if not record.is_file():
        raise ValueError(f"--carry {folder}: no interim.json there (an interim folder is needed)")
    fix = (f"restore the folder (git checkout -- {quote(folder)}) or write it again with python -m darom interim "
           f"--out {quote(folder)} where its runs are")
    saved = read_json(record, fix=fix, check=has_keys("preset"))
    if saved.get("preset") != preset or (saved.get("overrides") or {}) != (overrides or {}):
        raise ValueError(f"--carry {folder} holds preset {saved.get('preset')!r} with overrides "
                         f"{saved.get('overrides') or {}}, not preset {preset!r} with {overrides or {}}")
    note = str(saved.get("note") or f"carried from {folder}")
    out = {}
    for kind, (name, _) in KINDS.items():
        table, scores = Path(folder) / f"{name}.csv", Path(folder) / f"run_scores_{kind}.csv"
        if table.is_file():
            out[name] = tuple(_mark(read_csv(f, fix=fix), note) if f.is_file() else None for f in (table, scores))
    return out


def _mark(df: Any, note: str) -> Any:
    """Carried rows: the label marked once (:data:`CARRIED_MARK`), ``carried_from`` = ``note``."""
    df = df.copy()
    if "label" in df:
        df["label"] = [marked(x) for x in df["label"]]
    df["carried_from"] = note
    return df


def _ids(df: Any) -> list[str]:
    from darom.experiments.plan import row_id

    return [row_id(*k) for k in zip(df["method"], df["difficulty"], df["delay_profile"])]


def write_interim(preset: str, runs: str | os.PathLike = "runs", folder: str | os.PathLike | None = None,
                  overrides: dict[str, Any] | None = None, seeds: Sequence[int] | None = None,
                  carry: str | os.PathLike | None = None) -> dict[str, Any]:
    """Write the tables, rliable statistics and claims of the rows evaluated so far.

    :param preset: the grid's preset, e.g. ``laptop``
    :param runs: its run folder
    :param folder: where to write (default ``outputs/<preset>/interim``)
    :param overrides: the grid's preset overrides (``--set``)
    :param seeds: the grid's training seeds (default: the preset's)
    :param carry: an earlier interim folder (may be ``folder`` itself) whose rows not evaluated
        here are kept (:func:`read_carry`)
    :return: the content of ``interim.json``: rows evaluated, carried and missing per table, verdicts
    """
    import pandas as pd

    from darom.results.claims import write_claims
    from darom.experiments.presets import get_preset
    from darom.results.stats import run_scores, write_reliable, write_scores
    from darom.results.strips import write_run_scores_figure
    from darom.results.tables import CAPTIONS, label_ablation, summaries_frame, write_table

    get_preset(preset)
    carried = read_carry(carry, preset, overrides) if carry is not None else {}  # before stale files go
    folder = Path(folder) if folder is not None else Path("outputs") / preset / "interim"
    folder.mkdir(parents=True, exist_ok=True)
    for pattern in ("table_*", "run_scores_*", "fig_reliable_*", "fig_run_scores_*"):  # nothing of an earlier call outlives it
        for stale in folder.glob(pattern):
            stale.unlink()
    result: dict[str, Any] = {"preset": preset, "runs": str(Path(runs).absolute()), "overrides": overrides or {},
                              "carried_from": str(carry) if carry is not None else None, "tables": {}}
    rows = evaluated_rows(preset, runs, overrides, seeds)
    for kind, (name, table_kind) in KINDS.items():
        summaries, missing, ids = rows[kind]
        order = {rid: i for i, rid in enumerate(ids)}
        df = summaries_frame(summaries, preset) if summaries else None
        scores = None
        if df is not None:
            scores = run_scores(kind, preset, runs, sorted(set(df["delay_profile"])), overrides, skip_missing=True)
            evaluated = set(_ids(df))
            scores = scores[[i in evaluated for i in _ids(scores)]]
        old_table, old_scores = carried.get(name, (None, None))
        take = [] if old_table is None else [i for i in _ids(old_table) if i in missing]
        if take:
            df = pd.concat([x for x in (df, old_table[[i in take for i in _ids(old_table)]]) if x is not None],
                           ignore_index=True)
            if old_scores is not None:
                scores = pd.concat([x for x in (scores, old_scores[[i in take for i in _ids(old_scores)]])
                                    if x is not None], ignore_index=True)
        result["tables"][name] = {"evaluated": [f"{s['method']}/{s['difficulty']}/{s['delay_profile']}"
                                                for s in summaries], "carried": [i[5:] for i in take],
                                  "missing": [i for i in missing if i not in take]}
        if df is None:
            continue
        keys = _ids(df)
        df = df.iloc[sorted(range(len(df)), key=lambda i: order[keys[i]])].reset_index(drop=True)
        if kind == "ablation":
            label_ablation(df)
        part = result["tables"][name]["missing"]  # a part-way table says so in its caption
        write_table(df, name, table_kind, folder, caption=None if not part else
                    f"{CAPTIONS.get(name, name)} (preset {preset}; {len(part)} rows still to evaluate)")
        if scores is None:
            continue
        write_scores(scores, kind, folder)
        hard = scores[(scores["difficulty"] == "hard") & (scores["delay_profile"] == "uniform")]
        if kind == "main" and "darom-gru" in set(hard["method"]) and hard["method"].nunique() > 1:
            write_reliable(hard, folder)
    if any(folder.glob("run_scores_*.csv")):  # every seed of every Hard row a claim reads (darom.results.strips)
        write_run_scores_figure(folder)
    result["claims"] = {v.claim: v.verdict for v in write_claims(folder, preset=preset)}
    atomic_write_json(folder / "interim.json", result)
    return result
