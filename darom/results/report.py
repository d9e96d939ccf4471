"""The README's and the documentation's numbers, generated from committed files:
``python -m darom report`` (the preset is the one the tables in ``figures/`` record, or ``--preset``).
Only the headline preset's blocks are the README's and the pages' (:mod:`darom.results.folders`): a
smoke run rewrites a scratch copy under ``outputs/smoke/``, and ``quick`` or ``paper`` only their own
claims table in ``figures/<preset>/``.

Blocks between markers ``<!-- name:start -->`` … ``<!-- name:end -->`` are rewritten
from the files they name, never typed by hand. In ``README.md``:

- ``results``: the claims' verdicts (:mod:`darom.results.claims`), the Hard rows of the main
  table and one line on the preset, budget and seeds behind them;
- ``paper-gap``: per table, our success rate minus the paper's with its interval, the largest
  gaps first (``data/paper_results.csv``; a misprinted paper row is left out);
- ``tutorials``: links to the published executed notebooks (:mod:`darom.results.tutorials`);
- ``verdicts``: on the first screen, one line per claim from ``table_claims.csv`` (its verdict, test,
  n and interim, and what would settle it) and the budget behind them (:mod:`darom.results.frontpage`).

In the documentation pages of ``docs/`` (each updated only if the page exists, so a
smoke run's scratch README touches no page; :data:`DOC_BLOCKS`):

- ``results.md``: ``results-full`` (every table, the rliable table, the figures) and
  ``paper-gap-full`` (ours beside the paper's, row by row);
- ``reproducing.md``: ``presets`` (every preset's budget, seeds and evaluation, from
  :data:`darom.experiments.presets.PRESETS`);
- ``scenario.md``: ``scenario-choices`` (``figures/scenario_choices.csv``) and
  ``mpc-compensation`` (``figures/mpc_delay_compensation.csv``);
- ``measurements.md``: ``measurements`` (every JSON and text output in
  ``docs/measurements/`` and ``figures/bench_env_hard.json``);
- ``cluster.md``: ``cluster-size`` (the paper preset's core-hours, from the measured SAC rates in
  ``docs/measurements/bench_train_steps300_cpu.json`` and the runs of the grid).

Everything outside the markers is left as it is. Each number says which file and
command produced it. The output depends only on the files read, so a second run
changes nothing (:func:`update_readme` returns whether any text changed).
"""
from __future__ import annotations

import os
from pathlib import Path

from darom.results.blocks import (TABLES, paper_gap_block, replace_block, results_block, road_line,  # noqa: F401
                                  tables_preset, tutorials_block)
from darom.results.folders import REPO_ROOT
from darom.results.frontpage import verdicts_block
from darom.results.pages import DOC_PAGES, update_docs  # noqa: F401 (the pages' blocks)
from darom.utils import atomic_write_text

BLOCKS = ("results", "paper-gap", "tutorials", "verdicts")


def report_paths(readme: str | os.PathLike | None = None, figures: str | os.PathLike | None = None,
                 preset: str | None = None, tutorials: str | os.PathLike | None = None,
                 root: str | os.PathLike = REPO_ROOT) -> tuple[Path | None, Path, str, Path]:
    """(README, figures folder, preset, tutorials folder) of a ``report`` call: what is not given is the
    preset's own (:func:`darom.results.folders.preset_folders`; no preset and no folder: the headline).
    The README is ``None`` for a preset whose blocks are nobody's (``quick``, ``paper``: only its claims
    table is written).

    :raises ValueError: an unknown preset, or a path another preset's committed results own
        (:func:`darom.results.folders.check_own`: ``--preset quick`` into the headline's ``figures/``
        or ``README.md``)
    """
    from darom.experiments.presets import get_preset
    from darom.results.folders import HEADLINE_PRESET, check_own, preset_folders

    if preset is not None:
        get_preset(preset)
    if figures is None:
        preset = preset or HEADLINE_PRESET
        figures = preset_folders(preset, root).figures
    figures = Path(figures)
    if not figures.is_dir():
        raise FileNotFoundError(f"figures folder {figures} does not exist")
    preset = tables_preset(figures) if preset is None else preset
    own = preset_folders(preset, root)
    readme = Path(readme) if readme is not None else own.readme
    tutorials = Path(tutorials) if tutorials is not None else own.tutorials
    check_own(preset, root, figures=figures, readme=readme)
    return readme, figures, preset, tutorials


def update_readme(readme: str | os.PathLike | None = None, figures: str | os.PathLike | None = None,
                  preset: str | None = None, tutorials: str | os.PathLike | None = None,
                  out: str | os.PathLike | None = None, docs: str | os.PathLike | None = None,
                  root: str | os.PathLike = REPO_ROOT) -> bool:
    """Regenerate the marked blocks of ``readme`` (written to ``out``, default in place) and of the
    documentation pages in ``docs`` (default: ``docs/`` beside the README, pages that exist only);
    also rewrites ``figures/table_claims.{md,csv}``. Returns whether the README or a page changed.
    What is not given is the preset's own (:func:`report_paths`): a preset without README blocks
    (``quick``, ``paper``) gets only its claims table, and no preset writes another's folder or blocks.

    :param preset: the preset the tables come from (for the commands; a table that records
        another preset is an error); ``None``: the one they record (:func:`tables_preset`)
    :param root: the repository whose committed folders are each one preset's
    """
    from darom.results.claims import write_claims
    from darom.results.folders import check_own

    readme, figures, preset, tutorials = report_paths(readme, figures, preset, tutorials, root)
    if readme is None:
        write_claims(figures)
        return False
    if not readme.exists():
        raise FileNotFoundError(f"{readme} does not exist")
    out = Path(out) if out is not None else readme
    docs = Path(docs) if docs is not None else readme.parent / "docs"
    check_own(preset, root, readme=out, docs=docs)
    text = readme.read_text()
    new = replace_block(text, "results", results_block(figures, preset, out.parent))
    new = replace_block(new, "paper-gap", paper_gap_block(figures, preset))
    new = replace_block(new, "tutorials", tutorials_block(tutorials, out.parent))
    new = replace_block(new, "verdicts", verdicts_block(figures, preset, out.parent))  # after the claims table
    if out != readme or new != text:
        atomic_write_text(out, new)
    pages = update_docs(docs, figures, preset)
    return new != text or bool(pages)
