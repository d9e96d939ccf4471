"""The claim checker on hand-built tables: every verdict path of every claim
(reproduced / not reproduced / inconclusive), and the precondition on seeds."""
import pandas as pd
import pytest

from darom.results import claims
from darom.results.claims import INCONCLUSIVE, NOT_REPRODUCED, REPRODUCED
from darom.agents.methods import get_method

IND = "independent training seeds"


def _row(method, s=99.0, s_ci=0.5, c=0.0, c_ci=0.0, v=29.0, v_ci=0.2, profile="uniform", protocol=IND, n=3):
    return {"method": method, "label": get_method(method).label, "difficulty": "hard", "delay_profile": profile,
            "n_episodes": 34, "n_seeds": n, "protocol": protocol, "success_rate_mean": s, "success_rate_ci95": s_ci,
            "collision_rate_mean": c, "collision_rate_ci95": c_ci, "avg_velocity_mean": v, "avg_velocity_ci95": v_ci}


def _main(**rows):
    """A Hard main table where every method is mediocre unless given."""
    base = {m: _row(m, s=50.0, s_ci=5.0, c=10.0, c_ci=2.0) for m in
            ("mpc", "drl-ormoc", "no-encoder", "darom-mlp", "darom-gru-nosc", "darom-gru", "darom-transformer")}
    base.update(rows)
    return pd.DataFrame(list(base.values()))


@pytest.mark.parametrize("row,verdict", [
    (_row("darom-gru", s=99.8, s_ci=0.2, c=0.0, c_ci=0.0), REPRODUCED),
    (_row("darom-gru", s=80.0, s_ci=5.0), NOT_REPRODUCED),  # clearly below 95 %
    (_row("darom-gru", s=99.0, s_ci=0.5, c=3.0, c_ci=0.5), NOT_REPRODUCED),  # collides
    (_row("darom-gru", s=95.0, s_ci=3.0), INCONCLUSIVE),  # interval straddles 95 %
    (_row("darom-gru", s=99.8, s_ci=0.2, protocol="re-runs of one model"), INCONCLUSIVE),  # paper's protocol
    (_row("darom-gru", s=99.8, s_ci=0.2, n=2), INCONCLUSIVE),  # too few seeds
])
def test_claim_1(row, verdict):
    v = claims.claim_1(_main(**{"darom-gru": row}))
    assert v.verdict == verdict, v
    assert "DAROM-GRU" in v.numbers and ">= 95" in v.test


def _rliable(q_gru=99.0, q_mlp=80.0, q_tr=80.0, p_mlp=(0.9, 0.6, 1.0), p_tr=(0.9, 0.6, 1.0)):
    iqm = pd.DataFrame({"method": ["darom-gru", "darom-mlp", "darom-transformer"], "iqm": [q_gru, q_mlp, q_tr]})
    poi = pd.DataFrame({"method_y": ["darom-mlp", "darom-transformer"], "probability": [p_mlp[0], p_tr[0]],
                        "probability_low": [p_mlp[1], p_tr[1]], "probability_high": [p_mlp[2], p_tr[2]]})
    return iqm, poi


@pytest.mark.parametrize("gru,rl,verdict", [
    (_row("darom-gru", s=99.0, s_ci=0.5), _rliable(), REPRODUCED),
    (_row("darom-gru", s=30.0, s_ci=2.0), _rliable(), NOT_REPRODUCED),  # below the baselines
    (_row("darom-gru", s=99.0, s_ci=0.5), _rliable(p_tr=(0.1, 0.0, 0.3)), NOT_REPRODUCED),  # Transformer better
    (_row("darom-gru", s=99.0, s_ci=0.5), _rliable(p_mlp=(0.6, 0.2, 1.0)), INCONCLUSIVE),  # P straddles 0.5
    (_row("darom-gru", s=99.0, s_ci=0.5), _rliable(q_gru=70.0), INCONCLUSIVE),  # GRU's IQM not the best
    (_row("darom-gru", s=56.0, s_ci=3.0), _rliable(), INCONCLUSIVE),  # overlaps the baselines
    (_row("darom-gru", s=99.0, s_ci=0.5, n=1, protocol="re-runs of one model"), _rliable(), INCONCLUSIVE),
])
def test_claim_2(gru, rl, verdict):
    v = claims.claim_2(_main(**{"darom-gru": gru}), *rl)
    assert v.verdict == verdict, v
    assert "P(GRU > DAROM-MLP)" in v.numbers


def test_claim_2_without_rliable_tables_is_inconclusive():
    v = claims.claim_2(_main(**{"darom-gru": _row("darom-gru")}), None, None)
    assert v.verdict == INCONCLUSIVE and "missing" in v.test


@pytest.mark.parametrize("gru,nosc,verdict", [
    (_row("darom-gru", c=0.0, c_ci=0.0, v=29.0), _row("darom-gru-nosc", c=8.0, c_ci=2.0, v=29.3), REPRODUCED),
    (_row("darom-gru", c=5.0, c_ci=1.0, v=29.0), _row("darom-gru-nosc", c=8.0, c_ci=2.0, v=29.0), NOT_REPRODUCED),
    (_row("darom-gru", c=0.0, c_ci=0.0, v=20.0, v_ci=0.5), _row("darom-gru-nosc", c=8.0, c_ci=2.0, v=29.0),
     NOT_REPRODUCED),  # the controller costs 9 m/s
    (_row("darom-gru", c=0.0, c_ci=0.0, v=29.0), _row("darom-gru-nosc", c=0.0, c_ci=0.0, v=29.0),
     INCONCLUSIVE),  # nothing to remove
    (_row("darom-gru", c=0.0, c_ci=0.0, v=27.5, v_ci=1.5), _row("darom-gru-nosc", c=8.0, c_ci=2.0, v=29.0),
     INCONCLUSIVE),  # speed interval neither clearly costs nor clearly free
])
def test_claim_3(gru, nosc, verdict):
    v = claims.claim_3(_main(**{"darom-gru": gru, "darom-gru-nosc": nosc}))
    assert v.verdict == verdict, v


def _ablation(full, **variants):
    rows = {m: _row(m, s=40.0, s_ci=5.0) for m in ("delayed-only", "delayed-delay", "delayed-actions",
                                                   "linear-predictor")}
    rows.update(variants)
    rows["darom-gru"] = full
    return pd.DataFrame(list(rows.values()))


@pytest.mark.parametrize("table,verdict", [
    (_ablation(_row("darom-gru", s=99.0)), REPRODUCED),
    (_ablation(_row("darom-gru", s=60.0, s_ci=3.0), **{"linear-predictor": _row("linear-predictor", s=95.0)}),
     NOT_REPRODUCED),
    (_ablation(_row("darom-gru", s=99.0), **{"linear-predictor": _row("linear-predictor", s=97.0, s_ci=3.0)}),
     INCONCLUSIVE),
])
def test_claim_4(table, verdict):
    assert claims.claim_4(table).verdict == verdict


def test_claim_4_names_the_rows_it_lacks_and_shows_the_others():
    table = _ablation(_row("darom-gru", s=16.7, s_ci=8.4))
    v = claims.claim_4(table[table["method"] != "delayed-actions"])
    assert v.verdict == INCONCLUSIVE and "(row delayed-actions) missing" in v.test
    assert v.numbers.startswith("success ") and v.numbers.count(" %") == 4 and "16.7 ± 8.4" in v.numbers
    assert "(all 5 rows) missing" in claims.claim_4(None).test and claims.claim_4(None).numbers == "–"


def _profiles(uniform=(99.0, 0.5), **others):
    rows = [_row("darom-gru", *uniform, profile="uniform")]
    rows += [_row("darom-gru", *others.get(p, (98.0, 1.0)), profile=p)
             for p in ("bimodal", "bursty", "triangular", "exponential")]
    return pd.DataFrame(rows)


@pytest.mark.parametrize("table,verdict", [
    (_profiles(), REPRODUCED),
    (_profiles(bursty=(70.0, 4.0)), NOT_REPRODUCED),
    (_profiles(bursty=(93.0, 3.0)), INCONCLUSIVE),  # within the margin's reach either way
    (_profiles(uniform=(0.0, 0.0), bimodal=(0.0, 0.0), bursty=(0.0, 0.0), triangular=(0.0, 0.0),
               exponential=(0.0, 0.0)), INCONCLUSIVE),  # nothing to hold up
])
def test_claim_5(table, verdict):
    assert claims.claim_5(table).verdict == verdict


def test_write_claims_reads_a_folder_and_marks_missing_tables(tmp_path):
    _main(**{"darom-gru": _row("darom-gru", s=99.8, s_ci=0.2)}).to_csv(tmp_path / "table_main_results.csv",
                                                                       index=False)
    verdicts = claims.write_claims(tmp_path)
    assert [v.claim for v in verdicts] == [1, 2, 3, 4, 5]
    assert verdicts[0].verdict == REPRODUCED
    assert verdicts[3].verdict == INCONCLUSIVE and "table_ablation.csv" in verdicts[3].test
    md = (tmp_path / "table_claims.md").read_text()
    assert "| 1 " in md and "reproduced" in md and "independent training seeds" in md
    assert pd.read_csv(tmp_path / "table_claims.csv")["verdict"].tolist()[0] == REPRODUCED


def test_an_inconclusive_verdict_names_the_run_that_settles_it():
    overlap = claims.claim_1(_main(**{"darom-gru": {**_row("darom-gru", s=95.0, s_ci=3.0), "preset": "laptop"}}))
    assert overlap.verdict == INCONCLUSIVE
    assert "6 training seeds instead of 3" in overlap.settle and "--seeds 0 1 2 3 4 5" in overlap.settle
    assert "--preset laptop --tables main --methods darom-gru" in overlap.settle
    reruns = claims.claim_3(_main(**{m: _row(m, n=1, protocol="re-runs of one model")
                                     for m in ("darom-gru", "darom-gru-nosc")}))
    assert reruns.verdict == INCONCLUSIVE and "independent training seeds" in reruns.settle
    assert "--methods darom-gru,darom-gru-nosc" in reruns.settle and "--seeds" not in reruns.settle
    missing = claims.claim_4(None)
    assert "--tables ablation --methods darom-gru,delayed-only,delayed-delay,delayed-actions,linear-predictor" \
        in missing.settle
    decided = claims.claim_1(_main(**{"darom-gru": _row("darom-gru", s=99.8, s_ci=0.2)}))
    assert decided.verdict == REPRODUCED and decided.settle == ""
    assert "To settle" in claims.claims_markdown([overlap, decided])
