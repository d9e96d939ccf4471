"""The claims' verdicts on hand-built per-seed scores: which comparisons each claim reads (claim 4 with the
safety controller held fixed, claim 5 paired), the three-way decisions and the pending state before the
first interim, and the files written."""
import numpy as np
import pandas as pd
import pytest

from darom.agents.methods import get_method
from darom.results import claims
from darom.results.claims import NOT_REPRODUCED, PENDING_FIRST, REPRODUCED

IND = "independent training seeds"
METHODS = ("drl-ormoc", "no-encoder", "darom-mlp", "darom-gru-nosc", "darom-gru", "darom-transformer",
           *claims.ABLATIONS, *(f"{a}-sc" for a in claims.ABLATIONS))


def _scores(n=5, success=None, profile_success=None, protocol=IND, seed=0, **metric_rows):
    """Per-seed scores of every Hard row: success 50 ± noise unless ``success[method]`` (a number or a list)."""
    rng = np.random.default_rng(seed)
    rows = []
    success = success or {}
    cells = [(m, "uniform") for m in METHODS] + [("darom-gru", p) for p in claims.PROFILES]
    for m, p in cells:
        given = (profile_success or {}).get(p) if p != "uniform" else success.get(m)
        s = np.resize(np.asarray(given if given is not None else 50.0, dtype=float), n) + \
            (0.0 if given is not None else rng.normal(0, 2, n))
        for run in range(n):
            row = {"method": m, "label": get_method(m).label, "difficulty": "hard", "delay_profile": p,
                   "protocol": protocol, "run": run, "success_rate": float(np.clip(s[run], 0, 100)),
                   "collision_rate": 10.0 + rng.normal(0, 1), "avg_velocity": 25.0 + rng.normal(0, 0.2),
                   "override_share": (30.0 + rng.normal(0, 1)) if get_method(m).safety else 0.0}
            for metric, per_method in metric_rows.items():
                if m in per_method:
                    row[metric] = float(np.atleast_1d(per_method[m])[run % len(np.atleast_1d(per_method[m]))])
            rows.append(row)
    return pd.DataFrame(rows)


def test_every_claim_is_pending_below_the_first_interim():
    scores = _scores(n=3)
    for c in claims.STATEMENTS:
        v = claims.check_claim(c, scores)
        assert v.verdict == PENDING_FIRST and v.n == 3 and v.interim == "–", v
        assert v.settle.startswith("`python -m darom settle --preset laptop` (to n = 5, trains ")
        assert set(v.trains) == {side[0] for s in claims.claim_specs(c) for side in (s.x, s.y) if side}
        assert set(v.trains.values()) == {(3, 4)}  # seeds 0-2 held: the next interim trains 3 and 4


def test_to_settle_names_the_settle_call_and_the_exact_seeds_a_row_lacks():
    scores = _scores(n=5)
    # DAROM-GRU w/o SC holds seeds 0, 1 and 3 of 5; DAROM-GRU all five: claim 3 trains seeds 2 and 4 of it
    scores = scores[~((scores["method"] == "darom-gru-nosc") & scores["run"].isin([2, 4]))]
    v = claims.check_claim(3, scores)
    assert v.verdict == PENDING_FIRST and v.n == 3
    assert v.settle == "`python -m darom settle --preset laptop` (to n = 5, trains darom-gru-nosc seeds 2, 4)"
    assert v.trains == {"darom-gru-nosc": (2, 4)}
    rerun = claims.check_claim(1, _scores(n=3, protocol="re-runs of one model"))  # re-runs are no training seeds
    assert rerun.trains == {"darom-gru": (0, 1, 2, 3, 4)} and rerun.settle.endswith("darom-gru seeds 0, 1, 2, 3, 4)")
    assert "settle --preset quick` (to n = 5" in claims.check_claim(3, _scores(n=3), "quick").settle  # its preset
    # the delay profiles' rows are played with DAROM-GRU's runs: one entry that says where
    v = claims.check_claim(5, _scores(n=3))
    assert v.settle.endswith("trains darom-gru (played under uniform, bimodal, bursty, triangular, exponential "
                             "delays) seeds 3, 4)"), v.settle


def test_claim_4_reads_the_comparisons_with_the_controller_held_fixed():
    # The paper's comparison (DAROM-GRU with SC 95 % vs the ablations without SC at 10 %) would call it
    # reproduced; with the controller held fixed every variant does as well as the full state: not reproduced.
    same = [95.0, 96.0, 94.0, 95.5, 94.5]
    low = [10.0, 12.0, 8.0, 11.0, 9.0]
    success = {"darom-gru": same, "darom-gru-nosc": low, **{a: low for a in claims.ABLATIONS},
               **{f"{a}-sc": same for a in claims.ABLATIONS}}
    v = claims.check_claim(4, _scores(n=10, success=success))
    assert v.verdict == NOT_REPRODUCED and "equivalent" in v.test, v
    assert "Delayed State Only + SC" in v.test and "S(DAROM-GRU w/o SC) > S(Delayed State Only)" in v.test
    # the full state better on both sides: reproduced at the first interim
    success = {"darom-gru": same, "darom-gru-nosc": [40.0, 42, 38, 41, 39], **{a: low for a in claims.ABLATIONS},
               **{f"{a}-sc": [60.0, 62, 58, 61, 59] for a in claims.ABLATIONS}}
    v = claims.check_claim(4, _scores(n=5, success=success))
    assert v.verdict == REPRODUCED and v.interim == "1 of 2 (n = 5)", v
    # the *-sc rows absent: pending, and the settle command trains them (the ablation_sc table)
    scores = _scores(n=5, success=success)
    v = claims.check_claim(4, scores[~scores["method"].str.endswith("-sc")])
    assert v.verdict == PENDING_FIRST and "rows missing: Delayed State Only + SC" in v.test
    assert v.n == 0  # its n is its least-seeded row's: a missing row holds none, however many the others hold
    assert "delayed-only-sc, delayed-delay-sc, delayed-actions-sc, linear-predictor-sc seeds 0, 1, 2, 3, 4" in v.settle
    assert "darom-gru," not in v.settle  # the rows that hold their five seeds need nothing


def test_claim_5_is_paired_and_independent_of_claim_1s_bar():
    # seeds differ a lot (40..80 %), each profile within 1 point of its own seed's uniform score: paired,
    # the differences decide at n = 5 although uniform is far below claim 1's 95 % bar
    uniform = np.array([40.0, 80.0, 55.0, 70.0, 62.0])
    v = claims.check_claim(5, _scores(n=5, success={"darom-gru": uniform},
                                      profile_success={p: uniform + 1.0 for p in claims.PROFILES}))
    assert v.verdict == REPRODUCED and "paired differences" in v.test, v
    assert "bimodal − uniform 1.0" in v.numbers
    # one profile loses 20 points on every seed: not reproduced
    worse = {p: uniform + 1.0 for p in claims.PROFILES} | {"bursty": uniform - 20.0}
    v = claims.check_claim(5, _scores(n=5, success={"darom-gru": uniform}, profile_success=worse))
    assert v.verdict == NOT_REPRODUCED


def test_claim_1_2_and_3_decide_both_ways():
    high = [99.0, 100.0, 98.5, 99.5, 100.0]
    assert claims.check_claim(1, _scores(success={"darom-gru": high},
                                         collision_rate={"darom-gru": [0.0]})).verdict == REPRODUCED
    assert claims.check_claim(1, _scores(success={"darom-gru": [60.0, 62, 58, 61, 59]})).verdict == NOT_REPRODUCED
    others = {m: [20.0, 22, 18, 21, 19] for m in ("no-encoder", "drl-ormoc", "darom-mlp", "darom-transformer")}
    assert claims.check_claim(2, _scores(success={"darom-gru": high, **others})).verdict == REPRODUCED
    assert claims.check_claim(2, _scores(success={"darom-gru": [20.0, 22, 18, 21, 19],
                                                  "no-encoder": high})).verdict == NOT_REPRODUCED
    v = claims.check_claim(3, _scores(collision_rate={"darom-gru": [0.0], "darom-gru-nosc": [60.0, 65, 55, 70, 62]},
                                      avg_velocity={"darom-gru": [29.0, 29.1, 28.9, 29.0, 29.2],
                                                    "darom-gru-nosc": [12.0, 14, 10, 13, 11]}))
    assert v.verdict == REPRODUCED and "V(DAROM-GRU) > V(DAROM-GRU w/o SC) − 1" in v.test


def test_override_share_is_a_claim_and_a_number():
    v = claims.check_claim(6, _scores(override_share={"darom-gru": [7.0, 6, 8, 7, 6.5]}))
    assert v.verdict == REPRODUCED and "O(DAROM-GRU) 6.9" in v.numbers  # 30 % for the others
    assert "SC overrides (% of steps): " in claims.check_claim(2, _scores()).numbers


def test_re_runs_of_one_model_decide_nothing():
    v = claims.check_claim(1, _scores(success={"darom-gru": [100.0]}, protocol="re-runs of one model"))
    assert v.verdict == PENDING_FIRST and "not independent training seeds" in v.test and v.n == 5


def test_unknown_claim_names_the_allowed_ones():
    with pytest.raises(ValueError, match="allowed: 1, 2, 3, 4, 5, 6"):
        claims.claim_specs(7)


def test_write_claims_reads_run_scores_and_writes_the_table(tmp_path):
    _scores(n=3).to_csv(tmp_path / "run_scores_main.csv", index=False)
    verdicts = claims.write_claims(tmp_path)
    assert [v.claim for v in verdicts] == [1, 2, 3, 4, 5, 6]
    md = (tmp_path / "table_claims.md").read_text()
    assert md.count(PENDING_FIRST) == 6 and "| N " in md and "| Interim " in md
    back = pd.read_csv(tmp_path / "table_claims.csv")
    assert list(back.columns) == claims.COLUMNS and set(back["n"]) == {3}
