"""The paper's five claims on Hard, and one beyond it, decided by a pre-registered group-sequential test:
``python -m darom claims``.

The design is ``docs/preregistration.md`` (its constants are :data:`DESIGN`, cross-checked by a test);
the procedure is :func:`darom.results.sequential.decide`. Inputs: the per-training-seed scores
``run_scores_*.csv`` of a figures folder (:func:`darom.results.stats.run_scores`), Hard rows, seeds
in order. Output: ``table_claims.md`` / ``.csv`` with, per claim, the verdict, n, the interim, the
test and its p-values, the numbers (mean and percentile-bootstrap interval over seeds, which stays in
[0, 100] for a rate; the safety controller's override share) and what ``python -m darom settle`` would train to
settle it (:mod:`darom.results.settling`).

Verdicts: ``reproduced``, ``not reproduced`` (the opposite shown, or the difference shown inside the
equivalence margin), ``pending (first interim at n = 5)`` (fewer seeds, or rows missing),
``open (next interim at n = 10)``, ``inconclusive`` (only at the last interim, with the seeds per row a
decision would need at the observed effect, power 0.8). Only rows of independent training seeds count.

The comparisons (x claimed above y), with S success, C collision, V speed, O override share:

1. DAROM-GRU merges in nearly every episode without collisions: S > 95 and C < 1 (one sample, t).
2. S(DAROM-GRU) > S of No Encoder, DRL-ORMOC, DAROM-MLP, DAROM-Transformer (permutation; ±5 equivalence).
3. C(DAROM-GRU) < C(w/o SC) (±5 equivalence) and V(DAROM-GRU) > V(w/o SC) − 1 m/s (non-inferiority).
4. With the controller held fixed: S(DAROM-GRU) > S(each ``*-sc`` ablation), and S(DAROM-GRU w/o SC) >
   S(each ablation without SC) (±5 equivalence). The paper's comparison (DAROM-GRU with SC against the
   ablations without) is in the ablation table and decides nothing.
5. Paired per seed: S(profile) − S(uniform) > −5 for each other profile (one sample of differences, t).
6. (beyond the paper) with SC: O(DAROM-GRU) < O(No Encoder) and < O(each ``*-sc`` ablation) (±5).
"""
from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from darom.results.sequential import OPEN as UNDECIDED, Comparison, Decision, decide
from darom.results.settling import INDEPENDENT, settle_seeds, settle_text
from darom.utils import atomic_write, atomic_write_text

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

REPRODUCED, NOT_REPRODUCED, INCONCLUSIVE = "reproduced", "not reproduced", "inconclusive"
PENDING, OPEN_ = "pending", "open"
PENDING_FIRST = f"pending (first interim at n = {INTERIMS[0]})"
STATEMENTS = {
    1: "DAROM-GRU merges in nearly every episode without collisions",
    2: "the Delay-Aware Encoders beat No Encoder and DRL-ORMOC; the GRU is the best encoder",
    3: "the safety controller removes the remaining collisions without costing speed",
    4: "only the full augmented state (o_t, u_t, ω_t) works: each ablation does worse (controller held fixed)",
    5: "DAROM-GRU trained on uniform delays holds up under the four other profiles",
    6: "(beyond the paper) with the safety controller, the full augmented state drives by itself: "
       "DAROM-GRU's override share is below No Encoder's and each ablation's",
}
ABLATIONS = ("delayed-only", "delayed-delay", "delayed-actions", "linear-predictor")
PROFILES = ("bimodal", "bursty", "triangular", "exponential")
SHORT = {"success_rate": "S", "collision_rate": "C", "avg_velocity": "V", "override_share": "O"}
SCORE_FILES = ("run_scores_main.csv", "run_scores_ablation.csv", "run_scores_ablation_sc.csv",
               "run_scores_delay_profiles.csv")
TEST_NAMES = {"pairwise": "two-sample permutation test of the difference of per-seed means",
              "one": "one-sided one-sample Student-t on per-seed values",
              "paired": "one-sided Student-t on per-seed paired differences from uniform"}


@dataclass(frozen=True)
class Spec:
    """One comparison of a claim, by rows: ``x`` (method, profile) claimed above ``y`` on ``metric``.

    :param higher: whether higher is better on ``metric`` (else both sides are negated)
    :param shift: the bound of x − y (−margin: non-inferiority); for one sample the threshold, as measured
    :param paired: x − y per seed as one sample (claim 5)
    """

    metric: str
    x: tuple[str, str]
    y: tuple[str, str] | None = None
    higher: bool = True
    shift: float = 0.0
    equivalence: float = 0.0
    paired: bool = False


def claim_specs(claim: int) -> list[Spec]:
    """The pre-registered comparisons of ``claim`` (module docstring)."""
    u = "uniform"
    if claim == 1:
        return [Spec("success_rate", ("darom-gru", u), shift=NEARLY_ALL),
                Spec("collision_rate", ("darom-gru", u), higher=False, shift=NEARLY_NONE)]
    if claim == 2:
        return [Spec("success_rate", ("darom-gru", u), (m, u), equivalence=EQUIVALENCE["success_rate"])
                for m in ("no-encoder", "drl-ormoc", "darom-mlp", "darom-transformer")]
    if claim == 3:
        return [Spec("collision_rate", ("darom-gru", u), ("darom-gru-nosc", u), higher=False,
                     equivalence=EQUIVALENCE["collision_rate"]),
                Spec("avg_velocity", ("darom-gru", u), ("darom-gru-nosc", u), shift=-SPEED_MARGIN)]
    if claim == 4:
        e = EQUIVALENCE["success_rate"]
        return [Spec("success_rate", ("darom-gru", u), (f"{a}-sc", u), equivalence=e) for a in ABLATIONS] + \
            [Spec("success_rate", ("darom-gru-nosc", u), (a, u), equivalence=e) for a in ABLATIONS]
    if claim == 5:
        return [Spec("success_rate", ("darom-gru", p), ("darom-gru", u), shift=-HOLD_MARGIN, paired=True)
                for p in PROFILES]
    if claim == 6:
        return [Spec("override_share", ("darom-gru", u), (m, u), higher=False,
                     equivalence=EQUIVALENCE["override_share"]) for m in ("no-encoder", *(f"{a}-sc" for a in ABLATIONS))]
    raise ValueError(f"unknown claim {claim!r}; allowed: {', '.join(map(str, STATEMENTS))}")


@dataclass(frozen=True)
class Verdict:
    """One claim's verdict with n, the interim, the test and the numbers behind it."""

    claim: int
    statement: str
    verdict: str
    n: int
    interim: str
    numbers: str
    test: str
    source: str
    settle: str = ""  # an undecided verdict: the ``settle`` call and what it trains (settling.settle_text)
    trains: dict[str, tuple[int, ...]] = field(default_factory=dict)  # those seeds per method (not in the CSV)


def read_scores(folder: str | os.PathLike) -> pd.DataFrame:
    """Every per-seed score of ``folder``'s ``run_scores_*.csv`` (one row per method, difficulty, profile, run)."""
    frames = [pd.read_csv(Path(folder) / f) for f in SCORE_FILES if (Path(folder) / f).is_file()]
    if not frames:
        return pd.DataFrame(columns=["method", "difficulty", "delay_profile", "protocol", "run"])
    df = pd.concat(frames, ignore_index=True)
    return df.drop_duplicates(["method", "difficulty", "delay_profile", "run"]).reset_index(drop=True)


def _label(method: str) -> str:
    from darom.agents.methods import get_method

    return get_method(method).label


def _values(scores: pd.DataFrame, row: tuple[str, str], metric: str) -> pd.Series | None:
    """A Hard row's per-seed values in seed order (``None`` if the row or the metric is absent)."""
    sel = scores[(scores["method"] == row[0]) & (scores["difficulty"] == "hard")
                 & (scores["delay_profile"] == row[1])]
    if sel.empty or metric not in sel or sel[metric].isna().all():
        return None
    return sel.sort_values("run").set_index("run")[metric].astype(float)


def _name(spec: Spec, side: tuple[str, str]) -> str:
    profile = f", {side[1]}" if spec.paired or side[1] != "uniform" else ""
    return f"{SHORT.get(spec.metric, spec.metric)}({_label(side[0])}{profile})"


def spec_label(spec: Spec) -> str:
    """How the claims table writes a comparison, e.g. ``S(DAROM-GRU) > S(No Encoder) ± 5``."""
    op = ">" if spec.higher else "<"
    if spec.paired:
        return f"{_name(spec, spec.x)} − {_name(spec, spec.y)} > {spec.shift:g}"
    if spec.y is None:
        return f"{_name(spec, spec.x)} {op} {abs(spec.shift):g}"
    margin = f" {'−' if spec.higher else '+'} {abs(spec.shift):g}" if spec.shift else ""
    eq = f" (equivalence ±{spec.equivalence:g})" if spec.equivalence else ""
    return f"{_name(spec, spec.x)} {op} {_name(spec, spec.y)}{margin}{eq}"


def comparison(spec: Spec, scores: pd.DataFrame) -> Comparison | str:
    """The oriented :class:`~darom.results.sequential.Comparison` of ``spec``, or why it cannot be made
    (a missing row, or rows not of independent training seeds)."""
    rows = [spec.x] + ([spec.y] if spec.y is not None else [])
    series = [_values(scores, r, spec.metric) for r in rows]
    missing = [f"{_label(r[0])} ({r[1]})" for r, v in zip(rows, series) if v is None]
    if missing:
        return "rows missing: " + ", ".join(missing)
    for r in rows:
        protocols = set(scores.loc[(scores["method"] == r[0]) & (scores["delay_profile"] == r[1])
                                   & (scores["difficulty"] == "hard"), "protocol"].astype(str))
        if protocols != {INDEPENDENT}:
            return f"{_label(r[0])}: rows are {'; '.join(sorted(protocols))}, not {INDEPENDENT}"
    sign = 1.0 if spec.higher else -1.0
    x = series[0]
    if spec.paired:
        y = series[1]
        common = x.index.intersection(y.index)
        return Comparison(spec_label(spec), tuple(x[common] - y[common]), None, spec.shift)
    if spec.y is None:
        return Comparison(spec_label(spec), tuple(sign * x), None, sign * spec.shift)
    return Comparison(spec_label(spec), tuple(sign * x), tuple(sign * series[1]), spec.shift, spec.equivalence)


def _interval(values: pd.Series | None, unit: str) -> str:
    from darom.experiments.metrics import seed_interval

    if values is None:
        return "–"
    low, high = seed_interval(values)
    band = f" [{low:.1f}, {high:.1f}]" if not np.isnan(low) else ""
    return f"{values.mean():.1f}{band} {unit} (n = {len(values)})"


def numbers(claim: int, scores: pd.DataFrame) -> str:
    """Each row's mean with its percentile-bootstrap interval over seeds, and the override share of the rows
    with the controller (claim 5: the paired differences from uniform)."""
    from darom.agents.methods import get_method

    parts, seen = [], set()
    for spec in claim_specs(claim):
        unit = "m/s" if spec.metric == "avg_velocity" else "%"
        if spec.paired:
            x, y = _values(scores, spec.x, spec.metric), _values(scores, spec.y, spec.metric)
            diff = None if x is None or y is None else (x - y).dropna()
            parts.append(f"{spec.x[1]} − uniform {_interval(diff, 'points')}")
            continue
        for side in [spec.x] + ([spec.y] if spec.y is not None else []):
            if (side, spec.metric) not in seen:
                seen.add((side, spec.metric))
                parts.append(f"{_name(spec, side)} {_interval(_values(scores, side, spec.metric), unit)}")
    if claim in (1, 2, 3, 4, 5):
        rows = sorted({s.x for s in claim_specs(claim)} | {s.y for s in claim_specs(claim) if s.y is not None})
        share = [f"{_label(m)}{'' if p == 'uniform' else ', ' + p} "
                 f"{_interval(_values(scores, (m, p), 'override_share'), '%')}"
                 for m, p in rows if get_method(m).safety and _values(scores, (m, p), "override_share") is not None]
        if share:
            parts.append("SC overrides (% of steps): " + ", ".join(share))
    return "; ".join(parts)


def _table(method: str, profile: str) -> str:
    from darom.agents.methods import get_method

    if profile != "uniform":
        return "profiles"
    return {"ablation": "ablation", "ablation-sc": "ablation_sc"}.get(get_method(method).group, "main")


def open_rows(claim: int, decision: Decision | None) -> list[tuple[str, str]]:
    """The Hard rows (method, delay profile) whose seeds ``claim``'s next interim needs: every row it reads
    while pending (``decision`` ``None``: rows missing; or below the first interim), the rows of its
    undecided comparisons while open, none once decided or inconclusive. The one rule ``settle`` plans by
    (:func:`darom.results.campaign.open_needs`) and the "To settle" column states."""
    specs = claim_specs(claim)
    if decision is not None and decision.look is not None:
        specs = [s for s, o in zip(specs, decision.outcomes) if o.decision == UNDECIDED] \
            if decision.verdict.startswith(OPEN_) else []
    return list(dict.fromkeys(side for s in specs for side in [s.x] + ([s.y] if s.y is not None else [])))


def _settle(rows: list[tuple[str, str]], scores: pd.DataFrame, n: int,
            preset: str) -> tuple[str, dict[str, tuple[int, ...]]]:
    """The "To settle" entry of ``rows`` at ``n`` seeds and the seeds per method it trains."""
    return settle_text(rows, scores, n, preset), settle_seeds(rows, scores, n)


def _test_text(claim: int, decision: Decision | None, reason: str = "",
               interims: Sequence[int] = INTERIMS) -> str:
    kind = "paired" if claim == 5 else "one" if claim == 1 else "pairwise"
    head = (f"group-sequential, interims n = {'/'.join(map(str, interims))}, α = {ALPHA:g} per claim "
            f"(α/{len(interims)} a look; against the claim α/({len(interims)}·m)); {TEST_NAMES[kind]}; "
            f"reproduced if all of: " + "; ".join(spec_label(s) for s in claim_specs(claim)))
    if reason:
        return f"{head}. Not testable yet: {reason}"
    if decision is None or decision.look is None:
        return head
    tested = [f"{o.label}: {o.decision}" + (f" at look {o.look}" if o.look else "")
              + (f" (p = {o.p_claimed:.3g} / against {o.p_against:.3g})" if not np.isnan(o.p_claimed) else "")
              + (f", needs n ≈ {o.seeds}" if o.seeds else "") for o in decision.outcomes]
    return head + ". " + "; ".join(tested)


def check_claim(claim: int, scores: pd.DataFrame, preset: str = "laptop") -> Verdict:
    """One claim's verdict from per-seed ``scores`` (:func:`read_scores`), at ``preset``'s interims
    (:func:`preset_interims`)."""
    interims = preset_interims(preset)
    made = [comparison(s, scores) for s in claim_specs(claim)]
    source = ", ".join(sorted({f"run_scores_{_table(*side).replace('profiles', 'delay_profiles')}" for s in
                               claim_specs(claim) for side in [s.x] + ([s.y] if s.y is not None else [])}))
    reasons = [m for m in made if isinstance(m, str)]
    if reasons:
        present = [_values(scores, side, s.metric) for s in claim_specs(claim) for side in [s.x] + [s.y]
                   if side is not None]
        n = min([0 if v is None else len(v) for v in present], default=0)  # a row with no seed yet holds 0
        return Verdict(claim, STATEMENTS[claim], f"pending (first interim at n = {interims[0]})", n, "–",
                       numbers(claim, scores), _test_text(claim, None, "; ".join(dict.fromkeys(reasons)), interims),
                       source, *_settle(open_rows(claim, None), scores, interims[0], preset))
    d = decide(made, interims, ALPHA, POWER, EXACT_LIMIT, PERMUTATIONS)
    interim = "–" if d.look is None else f"{d.look} of {len(interims)} (n = {interims[d.look - 1]})"
    settle, trains = "", {}
    if d.verdict.startswith((PENDING, OPEN_)):
        settle, trains = _settle(open_rows(claim, d), scores, interims[0] if d.look is None else interims[d.look],
                                 preset)
    elif d.verdict == INCONCLUSIVE:
        settle = (f"a decision needs about n = {d.seeds} seeds per row at the observed effect (power {POWER:g}, "
                  "normal approximation); beyond the pre-registered design" if d.seeds else
                  "no bound in reach at the observed effect (no spread)")
    return Verdict(claim, STATEMENTS[claim], d.verdict, d.n, interim, numbers(claim, scores),
                   _test_text(claim, d, interims=interims), source, settle, trains)


def check_claims(folder: str | os.PathLike = "figures", claims: Sequence[int] = tuple(STATEMENTS),
                 preset: str | None = None) -> list[Verdict]:
    """The verdicts from the per-seed scores in ``folder`` (see the module docstring), at ``preset``'s
    interims (default: the preset its tables record, :func:`folder_preset`)."""
    scores = read_scores(folder)
    presets = sorted(set(scores["preset"].dropna().astype(str))) if "preset" in scores else []
    preset = preset or (presets[0] if len(presets) == 1 else folder_preset(folder))
    return [check_claim(c, scores, preset) for c in claims]


COLUMNS = ["claim", "statement", "verdict", "n", "interim", "numbers", "test", "source", "settle"]


def claims_frame(verdicts: Sequence[Verdict], claims: Sequence[int] | None = None) -> pd.DataFrame:
    """The verdicts as a table (only ``claims`` when given)."""
    rows = [asdict(v) for v in verdicts if claims is None or v.claim in claims]
    return pd.DataFrame(rows, columns=COLUMNS)


def headed(frame: pd.DataFrame) -> pd.DataFrame:
    """A verdict frame (or a selection of its columns) with the headings the tables print."""
    return frame.rename(columns=lambda c: "To settle" if c == "settle" else c.capitalize())


def claims_markdown(verdicts: Sequence[Verdict], claims: Sequence[int] | None = None) -> str:
    """The verdict table in Markdown, with a note on the design."""
    df = headed(claims_frame(verdicts, claims))
    note = (f"\nVerdicts by `darom.results.claims`, by the design pre-registered in docs/preregistration.md: "
            f"interims at n = {' and '.join(map(str, INTERIMS))} training seeds per row (seeds 0–{INTERIMS[0] - 1} "
            f"first), α = {ALPHA:g} family-wise per claim, split across looks. Intervals: 95 % percentile "
            f"bootstrap over per-seed values (inside [0, 100] for a rate; descriptive: verdicts come from the "
            f"tests). Only rows of {INDEPENDENT} count.\n")
    return df.to_markdown(index=False, disable_numparse=True) + "\n" + note


def write_claims(folder: str | os.PathLike = "figures", out: str | os.PathLike | None = None,
                 preset: str | None = None) -> list[Verdict]:
    """Check the claims from ``folder``'s per-seed scores and write ``table_claims.md`` and ``.csv``
    into ``out`` (default: ``folder``); returns the verdicts (``preset``: :func:`check_claims`)."""
    verdicts = check_claims(folder, preset=preset)
    out = Path(out) if out is not None else Path(folder)
    atomic_write_text(out / "table_claims.md", claims_markdown(verdicts))
    atomic_write(out / "table_claims.csv", lambda tmp: claims_frame(verdicts).to_csv(tmp, index=False))
    return verdicts


# --- the interims of a preset (issue 35: ``claims_interims``; laptop's are the pre-registered ones) ---

def preset_interims(preset: str | None) -> tuple[int, ...]:
    """The training seeds per row at each look for ``preset``: its ``claims_interims`` key
    (:data:`darom.experiments.presets.PRESETS`; ``laptop``: the pre-registered :data:`INTERIMS`; ``smoke``:
    tiny test-only ones), :data:`INTERIMS` when the preset has none or is ``None``.

    :raises ValueError: an unknown preset, or interims that are not increasing positive integers
    """
    if preset is None:
        return INTERIMS
    from darom.experiments.presets import get_preset

    interims = tuple(get_preset(preset).get("claims_interims", INTERIMS))
    if not interims or any(isinstance(n, bool) or not isinstance(n, int) or n < 1 for n in interims) \
            or list(interims) != sorted(set(interims)):
        raise ValueError(f"claims_interims of preset {preset!r} must be increasing positive integers, got {interims!r}")
    return interims


RECORDING_TABLES = ("table_main_results", "table_ablation", "table_delay_profiles")  # tables with a preset column


def recorded_presets(folder: str | os.PathLike) -> dict[str, str]:
    """The presets the tables in ``folder`` record (their ``preset`` column): ``{preset: table name}``."""
    found: dict[str, str] = {}
    for name in RECORDING_TABLES:
        path = Path(folder) / f"{name}.csv"
        if path.exists():
            df = pd.read_csv(path)
            if "preset" in df:
                found.update({str(v): name for v in df["preset"].dropna().unique()})
    return found


def folder_preset(folder: str | os.PathLike) -> str:
    """The preset whose tables ``folder`` holds (:func:`recorded_presets`), ``laptop`` unless exactly one says."""
    found = recorded_presets(folder)
    return next(iter(found)) if len(found) == 1 else "laptop"
