"""The paper's five claims on Hard, checked from the tables: ``python -m darom claims``.

Each claim gets one verdict, ``reproduced``, ``not reproduced`` or
``inconclusive``, with the numbers and the test that decided it. Inputs are the
CSV tables in a figures folder (``table_main_results.csv``,
``table_ablation.csv``, ``table_delay_profiles.csv``, and for claim 2 the rliable
tables ``table_iqm_hard.csv`` and ``table_probability_of_improvement.csv`` of
:mod:`darom.results.stats`). The output is ``table_claims.md`` (and ``.csv``).

Intervals. A row's interval is ``[mean - ci95, mean + ci95]`` as its table
prints it: under the ``training_seeds`` protocol (the only one that can decide a
claim, below) Student-t, t_{0.975, n-1}·sd/√n over its n training seeds
(:func:`darom.experiments.metrics.half_width`); claim 2 (b) uses rliable's stratified
bootstrap. "A above B" means A's lower end exceeds B's upper end; "A below B"
the reverse; anything else is an overlap.

Precondition (every claim). Every row a claim reads must come from independent
training seeds (``protocol == "independent training seeds"``) with at least
:data:`MIN_SEEDS` of them. Otherwise the claim is ``inconclusive``: intervals
over evaluation re-runs of one model (the paper's protocol) say nothing about
training variance, which is what decides whether a method works or beats
another. A missing table also makes its claims ``inconclusive``.

The tests, with S = success rate (%), C = collision rate (%), V = ego speed (m/s):

1. *DAROM-GRU merges in nearly every episode without collisions (paper 99.8 / 0.0).*
   reproduced: low(S) >= :data:`NEARLY_ALL` and high(C) <= :data:`NEARLY_NONE`;
   not reproduced: high(S) < NEARLY_ALL or low(C) > NEARLY_NONE.
2. *The Delay-Aware Encoders beat No Encoder and DRL-ORMOC; the GRU is the best encoder.*
   (a) S(DAROM-GRU) above S(No Encoder) and above S(DRL-ORMOC); (b) for E in
   DAROM-MLP, DAROM-Transformer: IQM(GRU) >= IQM(E) and the 95 % interval of
   P(GRU > E) lies above 0.5. reproduced: (a) and (b); not reproduced: S(GRU)
   below either baseline's, or P(GRU > E) interval below 0.5 for some E.
3. *The safety controller removes the remaining collisions without costing speed.*
   DAROM-GRU against DAROM-GRU w/o SC. Removes: high(C_GRU) <= NEARLY_NONE and
   C_GRU below C_noSC. No speed cost: low(V_GRU) >= mean(V_noSC) -
   :data:`SPEED_MARGIN`. reproduced: both; not reproduced: low(C_GRU) > NEARLY_NONE,
   or C_GRU above C_noSC, or V_GRU below V_noSC.
4. *Only the full augmented state (o_t, u_t, ω_t) works: each ablation and the linear
   predictor do worse.* reproduced: S(full) above S(A) for each of the four
   variants of the ablation table; not reproduced: S(full) below S(A) for some A.
5. *DAROM-GRU trained on uniform delays holds up under the four other profiles.*
   reproduced: low(S_uniform) >= NEARLY_ALL and low(S_P) >= mean(S_uniform) -
   :data:`HOLD_MARGIN` for every other profile P; not reproduced: high(S_P) <
   mean(S_uniform) - HOLD_MARGIN for some P. (An agent that fails on uniform too
   has nothing to hold up: inconclusive.)

Everything else is ``inconclusive``, and an inconclusive verdict names the run that would settle it
(``settle``): the grid that trains the missing rows, the laptop preset's independent seeds where the
rows are re-runs of one model, or twice the training seeds where the intervals overlap (n = 6 instead
of 3 narrows a Student-t interval about 2.4-fold: t 2.57 vs 4.30, and √2). The thresholds are ours (the paper states
the claims in words) and were fixed before any run was checked.
"""
from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from darom.utils import atomic_write, atomic_write_text

MIN_SEEDS = 3  # independent training seeds a row needs
# The pre-registered design (docs/preregistration.md; tests/test_preregistration.py cross-checks the two)
ALPHA = 0.05  # family-wise error per claim
INTERIMS = (5, 10)  # training seeds per row at each look
FIRST_GROUP = (0, 1, 2, 3, 4)  # the seeds of the first interim
POWER = 0.8  # power of the seeds a decision would need (an inconclusive verdict)
EXACT_LIMIT = 20000  # permutation tests enumerate every split below this many, else Monte Carlo
PERMUTATIONS = 9999  # Monte Carlo permutations (seed 0)
NEARLY_ALL = 95.0  # success rate (%) that counts as "nearly every episode"
NEARLY_NONE = 1.0  # collision rate (%) that counts as "without collisions"
SPEED_MARGIN = 1.0  # m/s of ego speed the safety controller may cost and still cost "nothing"
HOLD_MARGIN = 5.0  # percentage points of success a delay profile may lose and still "hold up"
EQUIVALENCE = {"success_rate": 5.0, "collision_rate": 5.0, "override_share": 5.0}  # ± points: "no difference"
DESIGN = {"ALPHA": ALPHA, "INTERIMS": INTERIMS, "FIRST_GROUP": FIRST_GROUP, "POWER": POWER,
          "EXACT_LIMIT": EXACT_LIMIT, "PERMUTATIONS": PERMUTATIONS, "NEARLY_ALL": NEARLY_ALL,
          "NEARLY_NONE": NEARLY_NONE, "SPEED_MARGIN": SPEED_MARGIN, "HOLD_MARGIN": HOLD_MARGIN,
          **{f'EQUIVALENCE["{k}"]': v for k, v in EQUIVALENCE.items()}}
INDEPENDENT = "independent training seeds"
REPRODUCED, NOT_REPRODUCED, INCONCLUSIVE = "reproduced", "not reproduced", "inconclusive"
STATEMENTS = {
    1: "DAROM-GRU merges in nearly every episode without collisions",
    2: "the Delay-Aware Encoders beat No Encoder and DRL-ORMOC; the GRU is the best encoder",
    3: "the safety controller removes the remaining collisions without costing speed",
    4: "only the full augmented state (o_t, u_t, ω_t) works: each ablation does worse",
    5: "DAROM-GRU trained on uniform delays holds up under the four other profiles",
}
# the grid table and the methods each claim reads (for the run that would settle it)
CLAIM_ROWS = {1: ("main", ("darom-gru",)),
              2: ("main", ("darom-gru", "no-encoder", "drl-ormoc", "darom-mlp", "darom-transformer")),
              3: ("main", ("darom-gru", "darom-gru-nosc")),
              4: ("ablation", ("darom-gru", "delayed-only", "delayed-delay", "delayed-actions", "linear-predictor")),
              5: ("profiles", ("darom-gru",))}
SOURCES = {1: "table_main_results", 2: "table_main_results, table_iqm_hard, table_probability_of_improvement",
           3: "table_main_results", 4: "table_ablation", 5: "table_delay_profiles"}


@dataclass(frozen=True)
class Verdict:
    """One claim's verdict with its numbers and the test that decided it."""

    claim: int
    statement: str
    verdict: str
    numbers: str
    test: str
    source: str
    settle: str = ""  # an inconclusive verdict: the run that would settle it


class _Row:
    """A table row's mean and interval for the metrics the claims read."""

    def __init__(self, row: pd.Series) -> None:
        self.row, self.label = row, str(row["label"])

    def mean(self, metric: str) -> float:
        return float(self.row[f"{metric}_mean"])

    def low(self, metric: str) -> float:
        return self.mean(metric) - self._ci(metric)

    def high(self, metric: str) -> float:
        return self.mean(metric) + self._ci(metric)

    def _ci(self, metric: str) -> float:
        ci = float(self.row[f"{metric}_ci95"])
        return 0.0 if np.isnan(ci) else ci

    def text(self, metric: str, unit: str = "%") -> str:
        ci = float(self.row[f"{metric}_ci95"])
        interval = f" ± {ci:.1f}" if not np.isnan(ci) else ""
        return f"{self.label} {self.mean(metric):.1f}{interval} {unit}"

    def independent(self) -> bool:
        return self.row.get("protocol") == INDEPENDENT and int(self.row.get("n_seeds", 0)) >= MIN_SEEDS


def above(a: _Row, b: _Row, metric: str) -> bool:
    """A's interval lies entirely above B's."""
    return a.low(metric) > b.high(metric)


def below(a: _Row, b: _Row, metric: str) -> bool:
    """A's interval lies entirely below B's."""
    return a.high(metric) < b.low(metric)


def _read(folder: Path, name: str) -> pd.DataFrame | None:
    path = folder / f"{name}.csv"
    return pd.read_csv(path) if path.exists() else None


def _rows(df: pd.DataFrame | None, methods: Sequence[str], difficulty: str = "hard",
          profile: str = "uniform") -> dict[str, _Row] | None:
    if df is None:
        return None
    sel = df[(df["difficulty"] == difficulty) & (df["delay_profile"] == profile)].set_index("method")
    if any(m not in sel.index for m in methods):
        return None
    return {m: _Row(sel.loc[m]) for m in methods}


def _decide(reproduced: bool, refuted: bool, rows: Sequence[_Row]) -> tuple[str, str]:
    """The verdict, and the precondition's note when it fails."""
    if not all(r.independent() for r in rows):
        seeds = sorted({int(r.row.get("n_seeds", 0)) for r in rows})
        protocols = sorted({str(r.row.get("protocol")) for r in rows})
        return INCONCLUSIVE, (f"precondition failed: rows are {'; '.join(protocols)} (n = {'/'.join(map(str, seeds))})"
                              f", need {INDEPENDENT}, n >= {MIN_SEEDS}. ")
    if refuted:
        return NOT_REPRODUCED, ""
    return (REPRODUCED if reproduced else INCONCLUSIVE), ""


def settle_run(claim: int, why: str, rows: Sequence[_Row] = ()) -> str:
    """The command that would settle an inconclusive ``claim``: ``why`` is "missing" (rows or tables
    absent), "seeds" (rows not from independent training seeds) or "overlap" (intervals too wide)."""
    table, methods = CLAIM_ROWS[claim]
    preset = next((str(r.row["preset"]) for r in rows if isinstance(r.row.get("preset"), str)), "laptop")
    grid = f"python -m darom grid --preset {{}} --tables {table} --methods {','.join(methods)}"
    if why == "overlap":
        n = max(int(r.row.get("n_seeds", MIN_SEEDS)) for r in rows) if rows else MIN_SEEDS
        seeds = " ".join(str(s) for s in range(2 * n))
        return (f"{2 * n} training seeds instead of {n}: `{grid.format(preset)} --seeds {seeds}`, then "
                f"`python -m darom claims`")
    if why == "seeds":
        return (f"independent training seeds (>= {MIN_SEEDS}): `{grid.format('laptop')}`, then `python -m darom "
                f"claims` (or `./run_all.sh --preset laptop`)")
    return f"`{grid.format(preset)}`, then `python -m darom claims`"


def _verdict(claim: int, outcome: tuple[str, str], numbers: str, test: str, rows: Sequence[_Row] = ()) -> Verdict:
    settle = "" if outcome[0] != INCONCLUSIVE else settle_run(claim, "seeds" if outcome[1] else "overlap", rows)
    return Verdict(claim, STATEMENTS[claim], outcome[0], numbers, outcome[1] + test, SOURCES[claim], settle)


def _missing(claim: int, what: str, numbers: str = "–") -> Verdict:
    return Verdict(claim, STATEMENTS[claim], INCONCLUSIVE, numbers, f"{what} missing: nothing to test",
                   SOURCES[claim], settle_run(claim, "missing"))


def _absent(df: pd.DataFrame | None, methods: Sequence[str]) -> tuple[str, list[_Row]]:
    """Which Hard uniform rows of ``methods`` a table lacks (words), and the rows it has."""
    if df is None:
        return f"all {len(methods)} rows", []
    sel = df[(df["difficulty"] == "hard") & (df["delay_profile"] == "uniform")].set_index("method")
    lacking = [m for m in methods if m not in sel.index]
    return ("row " if len(lacking) == 1 else "rows ") + ", ".join(lacking), \
        [_Row(sel.loc[m]) for m in methods if m in sel.index]


def claim_1(main: pd.DataFrame | None) -> Verdict:
    rows = _rows(main, ["darom-gru"])
    if rows is None:
        return _missing(1, "table_main_results.csv (Hard DAROM-GRU row)")
    g = rows["darom-gru"]
    ok = g.low("success_rate") >= NEARLY_ALL and g.high("collision_rate") <= NEARLY_NONE
    bad = g.high("success_rate") < NEARLY_ALL or g.low("collision_rate") > NEARLY_NONE
    return _verdict(1, _decide(ok, bad, [g]),
                    f"success {g.text('success_rate')}, collision {g.text('collision_rate')}",
                    f"low(S) >= {NEARLY_ALL:g} % and high(C) <= {NEARLY_NONE:g} %", [g])


def claim_2(main: pd.DataFrame | None, iqm: pd.DataFrame | None, poi: pd.DataFrame | None) -> Verdict:
    baselines, encoders = ["no-encoder", "drl-ormoc"], ["darom-mlp", "darom-transformer"]
    rows = _rows(main, ["darom-gru", *baselines, *encoders])
    if rows is None:
        return _missing(2, "table_main_results.csv (Hard rows)")
    if iqm is None or poi is None or not set(encoders) <= set(poi["method_y"]) \
            or not {"darom-gru", *encoders} <= set(iqm["method"]):
        return _missing(2, "table_iqm_hard.csv / table_probability_of_improvement.csv")
    g = rows["darom-gru"]
    q = iqm.set_index("method")["iqm"]
    p = poi.set_index("method_y")
    beats = all(above(g, rows[b], "success_rate") for b in baselines)
    best = all(q["darom-gru"] >= q[e] and p.loc[e, "probability_low"] > 0.5 for e in encoders)
    refuted = any(below(g, rows[b], "success_rate") for b in baselines) or \
        any(p.loc[e, "probability_high"] < 0.5 for e in encoders)
    numbers = "success " + ", ".join(rows[m].text("success_rate") for m in ["darom-gru", *baselines]) + "; " + \
        "; ".join(f"IQM {rows[e].label} {q[e]:.1f} %, P(GRU > {rows[e].label}) {p.loc[e, 'probability']:.2f} "
                  f"[{p.loc[e, 'probability_low']:.2f}, {p.loc[e, 'probability_high']:.2f}]" for e in encoders) + \
        f"; IQM DAROM-GRU {q['darom-gru']:.1f} %"
    used = [g, *(rows[m] for m in baselines + encoders)]
    return _verdict(2, _decide(beats and best, refuted, used), numbers,
                    "S(GRU) above S(No Encoder) and S(DRL-ORMOC); IQM(GRU) >= IQM(MLP), IQM(Transformer) and "
                    "P(GRU > E) interval above 0.5 for both", used)


def claim_3(main: pd.DataFrame | None) -> Verdict:
    rows = _rows(main, ["darom-gru", "darom-gru-nosc"])
    if rows is None:
        return _missing(3, "table_main_results.csv (Hard DAROM-GRU and w/o SC rows)")
    g, n = rows["darom-gru"], rows["darom-gru-nosc"]
    removes = g.high("collision_rate") <= NEARLY_NONE and below(g, n, "collision_rate")
    no_cost = g.low("avg_velocity") >= n.mean("avg_velocity") - SPEED_MARGIN
    refuted = g.low("collision_rate") > NEARLY_NONE or above(g, n, "collision_rate") or below(g, n, "avg_velocity")
    return _verdict(3, _decide(removes and no_cost, refuted, [g, n]),
                    f"collision {g.text('collision_rate')} vs {n.text('collision_rate')}; speed "
                    f"{g.text('avg_velocity', 'm/s')} vs {n.text('avg_velocity', 'm/s')}",
                    f"high(C_GRU) <= {NEARLY_NONE:g} % and C_GRU below C_noSC; "
                    f"low(V_GRU) >= mean(V_noSC) - {SPEED_MARGIN:g} m/s", [g, n])


def claim_4(ablation: pd.DataFrame | None) -> Verdict:
    variants = ["delayed-only", "delayed-delay", "delayed-actions", "linear-predictor"]
    rows = _rows(ablation, ["darom-gru", *variants])
    if rows is None:  # say which rows are missing, and what the others show
        lacking, have = _absent(ablation, ["darom-gru", *variants])
        return _missing(4, f"table_ablation.csv ({lacking})",
                        "success " + ", ".join(r.text("success_rate") for r in have) if have else "–")
    full = rows["darom-gru"]
    ok = all(above(full, rows[v], "success_rate") for v in variants)
    bad = any(below(full, rows[v], "success_rate") for v in variants)
    return _verdict(4, _decide(ok, bad, list(rows.values())),
                    "success " + ", ".join(r.text("success_rate") for r in rows.values()),
                    "S(full) above S(A) for each of the four variants", list(rows.values()))


def claim_5(profiles: pd.DataFrame | None) -> Verdict:
    others = ["bimodal", "bursty", "triangular", "exponential"]
    if profiles is None:
        return _missing(5, "table_delay_profiles.csv")
    by_profile = {p: _rows(profiles, ["darom-gru"], profile=p) for p in ["uniform", *others]}
    if any(r is None for r in by_profile.values()):
        return _missing(5, "table_delay_profiles.csv (all five profiles)")
    rows = {p: r["darom-gru"] for p, r in by_profile.items()}
    u = rows["uniform"]
    floor = u.mean("success_rate") - HOLD_MARGIN
    ok = u.low("success_rate") >= NEARLY_ALL and all(rows[p].low("success_rate") >= floor for p in others)
    bad = any(rows[p].high("success_rate") < floor for p in others)
    numbers = "success " + ", ".join(f"{p} {rows[p].text('success_rate').split(' ', 1)[1]}" for p in rows)
    return _verdict(5, _decide(ok, bad, list(rows.values())), numbers,
                    f"low(S_uniform) >= {NEARLY_ALL:g} % and low(S_P) >= mean(S_uniform) - {HOLD_MARGIN:g} "
                    "for every other profile P", list(rows.values()))


def check_claims(folder: str | os.PathLike = "figures") -> list[Verdict]:
    """The five verdicts from the tables in ``folder`` (see the module docstring)."""
    folder = Path(folder)
    main = _read(folder, "table_main_results")
    return [claim_1(main), claim_2(main, _read(folder, "table_iqm_hard"),
                                   _read(folder, "table_probability_of_improvement")),
            claim_3(main), claim_4(_read(folder, "table_ablation")), claim_5(_read(folder, "table_delay_profiles"))]


def claims_frame(verdicts: Sequence[Verdict], claims: Sequence[int] | None = None) -> pd.DataFrame:
    """The verdicts as a table (only ``claims`` when given)."""
    rows = [asdict(v) for v in verdicts if claims is None or v.claim in claims]
    return pd.DataFrame(rows, columns=["claim", "statement", "verdict", "numbers", "test", "source", "settle"])


def headed(frame: pd.DataFrame) -> pd.DataFrame:
    """A verdict frame (or a selection of its columns) with the headings the tables print."""
    return frame.rename(columns=lambda c: "To settle" if c == "settle" else c.capitalize())


def claims_markdown(verdicts: Sequence[Verdict], claims: Sequence[int] | None = None) -> str:
    """The verdict table in Markdown, with the rule that decided each verdict."""
    df = headed(claims_frame(verdicts, claims))
    note = (f"\nVerdicts by `darom.results.claims` (tests in its docstring). Intervals are the tables' 95 % intervals "
            f"(Student-t over training seeds, t(0.975, n−1)·sd/√n); claim 2 (b) uses rliable's stratified "
            f"bootstrap. A verdict needs rows from >= {MIN_SEEDS} independent training seeds, else it is "
            f"inconclusive.\n")
    return df.to_markdown(index=False, disable_numparse=True) + "\n" + note


def write_claims(folder: str | os.PathLike = "figures", out: str | os.PathLike | None = None) -> list[Verdict]:
    """Check the claims from ``folder``'s tables and write ``table_claims.md`` and ``.csv``
    into ``out`` (default: ``folder``); returns the verdicts."""
    verdicts = check_claims(folder)
    out = Path(out) if out is not None else Path(folder)
    atomic_write_text(out / "table_claims.md", claims_markdown(verdicts))
    atomic_write(out / "table_claims.csv", lambda tmp: claims_frame(verdicts).to_csv(tmp, index=False))
    return verdicts
