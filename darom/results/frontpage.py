"""The README's first screen: the ``verdicts`` block, one line per claim, from ``table_claims.csv``.

Written by :func:`darom.results.report.update_readme` (so by every ``python -m darom report`` and
``python -m darom settle`` of the headline preset, :mod:`darom.results.folders`), after the claims table
is rewritten. Each line names the claim in a few words (:data:`IN_BRIEF`), its verdict as the table has it
(reproduced, not reproduced, open, inconclusive or pending), the test's short name (:data:`TEST_SHORT`),
n and the interim, and for an undecided claim the table's "To settle" entry: the training seeds the next
interim needs (:func:`darom.results.settling.settle_text`), or at the last interim the seeds per row a
decision would need. One line above the list states the preset, its Hard budget and the design.
"""
from __future__ import annotations

import os
import re
from pathlib import Path

import pandas as pd

from darom.results.claims import ALPHA, TEST_NAMES, preset_interims
from darom.results.blocks import PAPER_STEPS, _rel

BLOCK = "verdicts"  # the README's <!-- verdicts:start --> ... <!-- verdicts:end -->
IN_BRIEF = {  # claim -> the claim in a few words (table_claims.csv has it in full)
    1: "DAROM-GRU merges in nearly every episode, without collisions",
    2: "the Delay-Aware Encoders beat No Encoder and DRL-ORMOC, the GRU best",
    3: "the safety controller removes the remaining collisions without costing speed",
    4: "only the full augmented state works (the safety controller held fixed on both sides)",
    5: "DAROM-GRU trained on uniform delays holds up under the four other delay profiles",
    6: "beyond the paper: with the safety controller on, DAROM-GRU drives by itself (fewest overrides)",
}
TEST_SHORT = {TEST_NAMES["pairwise"]: "permutation test", TEST_NAMES["one"]: "one-sample t-test",
              TEST_NAMES["paired"]: "paired t-test"}
ORDINALS = ("first", "second", "third", "fourth", "fifth")


def hard_steps(figures: Path, preset: str) -> int:
    """The SAC steps per Hard agent: the main table's Hard ``timesteps`` (the largest), else the preset's
    budget for DAROM-GRU on Hard (:func:`darom.experiments.presets.steps_for`)."""
    main = figures / "table_main_results.csv"
    if main.is_file():
        df = pd.read_csv(main)
        if "timesteps" in df:
            hard = df.loc[df["difficulty"] == "hard", "timesteps"].dropna()
            if not hard.empty:
                return int(hard.max())
    from darom.experiments.presets import resolve_preset, steps_for

    return steps_for(resolve_preset(preset), "darom-gru", "hard")


def short_test_name(test: str) -> str:
    """The short name of the test a claims table's ``test`` entry describes."""
    return next((short for long, short in TEST_SHORT.items() if long in str(test)), "group-sequential test")


def interim_text(n: int, interim: str, interims: tuple[int, ...]) -> str:
    """n and the interim, e.g. "n = 5, first interim" (``interim`` as the table has it: "1 of 2 (n = 5)",
    or "–" before the first)."""
    found = re.match(r"\s*(\d+) of (\d+)", str(interim))
    if found is None:
        return f"n = {n}, before the first interim at n = {interims[0]}"
    k, looks = int(found.group(1)), int(found.group(2))
    name = ORDINALS[k - 1] if k <= len(ORDINALS) else f"interim {k}"
    return f"n = {n}, {name}{' and last' if k == looks and looks > 1 else ''} interim"


def next_step(settle: str, preset: str) -> str:
    """The "To settle" entry without the ``settle`` call the line above the list names once."""
    settle = "" if pd.isna(settle) else str(settle).strip()
    call = f"`python -m darom settle --preset {preset}` ("
    if settle.startswith(call) and settle.endswith(")"):
        return "next: " + settle[len(call):-1]
    return settle


def verdict_line(row: pd.Series, preset: str, interims: tuple[int, ...]) -> str:
    """One claim of ``table_claims.csv`` as one line of the list."""
    claim = int(row["claim"])
    what = IN_BRIEF.get(claim, str(row["statement"]))
    verdict = str(row["verdict"]).split(" (")[0]
    line = (f"{claim}. {what[:1].upper()}{what[1:]}: **{verdict}** ({short_test_name(row['test'])}; "
            f"{interim_text(int(row['n']), row['interim'], interims)})")
    rest = next_step(row["settle"], preset)
    return line + (f"; {rest}." if rest else ".")


def verdicts_block(figures: str | os.PathLike, preset: str, readme_dir: str | os.PathLike) -> str:
    """The README's ``verdicts`` block from ``figures/table_claims.csv`` (see the module docstring).

    :param figures: the folder of the claims table and the main table
    :param preset: the preset the tables come from
    :param readme_dir: the folder of the README (links are relative to it)
    :raises FileNotFoundError: no claims table in ``figures``
    """
    figures, readme_dir = Path(figures), Path(readme_dir)
    path = figures / "table_claims.csv"
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist: python -m darom claims --figures {figures} writes it")
    claims = pd.read_csv(path)
    interims = preset_interims(preset)
    steps = hard_steps(figures, preset)
    design = _rel(readme_dir / "docs" / "preregistration.md", readme_dir)
    head = (f"At the `{preset}` preset's budget, {steps:,} SAC steps per Hard agent ({100 * steps / PAPER_STEPS:.2g} % "
            f"of the paper's 7M), each claim is decided by a test pre-registered in [{design}]({design}) "
            f"(interims at n = {' and '.join(map(str, interims))} training seeds per row, α = {ALPHA:g} per claim); "
            f"`python -m darom settle --preset {preset}` trains what the open ones need next (`--dry-run` lists it) "
            f"and rewrites this list from `{_rel(path, readme_dir)}`:")
    lines = [verdict_line(r, preset, interims) for _, r in claims.sort_values("claim").iterrows()]
    return "\n".join([head, ""] + lines)
