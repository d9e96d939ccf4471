"""The tables of a grid that is part-way: ``python -m darom interim --preset laptop``.

A long preset (``laptop``: 66 training runs, one night or several sittings)
evaluates a table row only when all of the row's training seeds are trained,
and the notebooks need every row. This module shows what the finished part
says while the rest trains:

1. ``python -m darom grid --preset P --trained-only`` evaluates every row whose
   training runs are finished (:func:`darom.grid.plan`); those evaluations are
   the grid's own and are reused when the whole grid runs;
2. :func:`write_interim` writes the rows evaluated so far as the usual tables
   (``table_main_results``, ``table_ablation``, ``table_delay_profiles``), the
   rliable tables and figure over the Hard rows there are, and the claims'
   verdicts (:func:`darom.claims.write_claims`: a claim whose rows are missing
   is ``inconclusive``, "missing"), into a folder of their own (never the
   committed ``figures/`` of the quick run), with ``interim.json`` listing the
   rows evaluated and the rows still missing.

The tables and claims are computed by the same functions as the notebooks'.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Sequence

from darom.utils import atomic_write_json

KINDS = {"main": ("table_main_results", "main"), "ablation": ("table_ablation", "ablation"),
         "delay_profiles": ("table_delay_profiles", "delay_profiles")}  # grid kind -> (table, table kind)


def evaluated_rows(preset: str, runs: str | os.PathLike = "runs", overrides: dict[str, Any] | None = None,
                   seeds: Sequence[int] | None = None) -> dict[str, tuple[list[dict[str, Any]], list[str]]]:
    """Per grid kind: the summaries of the rows evaluated so far (grid order) and the ids of the rest.

    :param preset: a name of :data:`darom.presets.PRESETS`
    :param runs: the run folder of the grid
    :param overrides: the grid's preset overrides (``--set``)
    :param seeds: the grid's training seeds (default: the preset's)
    """
    from darom.evaluation import cached_summary
    from darom.grid import plan

    out: dict[str, tuple[list[dict[str, Any]], list[str]]] = {}
    for kind in KINDS:
        p = plan([kind], preset, seeds, runs, overrides)
        found = [(r, cached_summary(r.out, r.key)) for r in p.rows]
        out[kind] = ([s for _, s in found if s is not None], [r.id for r, s in found if s is None])
    return out


def write_interim(preset: str, runs: str | os.PathLike = "runs", folder: str | os.PathLike | None = None,
                  overrides: dict[str, Any] | None = None, seeds: Sequence[int] | None = None) -> dict[str, Any]:
    """Write the tables, rliable statistics and claims of the rows evaluated so far.

    :param preset: the grid's preset, e.g. ``laptop``
    :param runs: its run folder
    :param folder: where to write (default ``outputs/<preset>/interim``)
    :param overrides: the grid's preset overrides (``--set``)
    :param seeds: the grid's training seeds (default: the preset's)
    :return: the content of ``interim.json``: rows evaluated and missing per table, verdicts
    """
    from darom.claims import write_claims
    from darom.presets import get_preset
    from darom.stats import run_scores, write_reliable, write_scores
    from darom.tables import label_ablation, summaries_frame, write_table

    get_preset(preset)
    folder = Path(folder) if folder is not None else Path("outputs") / preset / "interim"
    folder.mkdir(parents=True, exist_ok=True)
    for pattern in ("table_*", "run_scores_*", "fig_reliable_*"):  # nothing of an earlier call outlives it
        for stale in folder.glob(pattern):
            stale.unlink()
    result: dict[str, Any] = {"preset": preset, "runs": str(Path(runs).absolute()), "overrides": overrides or {},
                              "tables": {}}
    rows = evaluated_rows(preset, runs, overrides, seeds)
    for kind, (name, table_kind) in KINDS.items():
        summaries, missing = rows[kind]
        result["tables"][name] = {"evaluated": [f"{s['method']}/{s['difficulty']}/{s['delay_profile']}"
                                                for s in summaries], "missing": missing}
        if not summaries:
            continue
        df = summaries_frame(summaries, preset)
        if kind == "ablation":
            label_ablation(df)
        write_table(df, name, table_kind, folder, caption=f"{name} of preset {preset}, rows evaluated so far")
        profiles = sorted(set(df["delay_profile"]))
        scores = run_scores(kind, preset, runs, profiles, overrides, skip_missing=True)
        keep = set(zip(df["method"], df["difficulty"], df["delay_profile"]))
        scores = scores[[k in keep for k in zip(scores["method"], scores["difficulty"], scores["delay_profile"])]]
        write_scores(scores, kind, folder)
        hard = scores[(scores["difficulty"] == "hard") & (scores["delay_profile"] == "uniform")]
        if kind == "main" and "darom-gru" in set(hard["method"]) and hard["method"].nunique() > 1:
            write_reliable(hard, folder)
    result["claims"] = {v.claim: v.verdict for v in write_claims(folder)}
    atomic_write_json(folder / "interim.json", result)
    return result
