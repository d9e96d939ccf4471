"""The laptop campaign's tables while it runs: rows it has not evaluated yet are carried from the first laptop
run (``figures/laptop-2026-12-17``), marked in every table and figure, and never counted as its own."""
from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from darom.results.campaign import defaults
from darom.results.interim import CARRIED_MARK, write_interim

ROOT = Path(__file__).resolve().parents[1]
LEGACY = ROOT / "figures" / "laptop-2026-12-17"


@pytest.fixture(scope="module")
def carried(tmp_path_factory):
    """Every laptop row carried: a run folder with nothing in it, the committed 2026-12-17 folder to carry."""
    tmp = tmp_path_factory.mktemp("carry")
    (tmp / "runs").mkdir()
    result = write_interim("laptop", tmp / "runs", tmp / "out", carry=LEGACY)
    return tmp / "out", result


def test_the_committed_first_run_is_a_folder_settle_carries_from(monkeypatch):
    monkeypatch.chdir(ROOT)
    assert defaults("laptop")["carry"] == Path("figures") / "laptop-2026-12-17"
    assert defaults("quick")["carry"] is None  # only the headline preset has an earlier run to carry
    note = json.loads((LEGACY / "interim.json").read_text())["note"]
    assert "2026-12-17" in note and "5,000" in note  # says which run, and that Easy/Medium are at 5k


def test_every_carried_row_is_marked_and_keeps_its_numbers(carried):
    out, result = carried
    for name in ("table_main_results", "table_ablation", "table_delay_profiles"):
        mine, theirs = pd.read_csv(out / f"{name}.csv"), pd.read_csv(LEGACY / f"{name}.csv")
        assert len(mine) >= len(theirs) - 1 and result["tables"][name]["evaluated"] == []
        assert all(str(x).endswith(CARRIED_MARK) for x in mine["label"]), name
        assert set(mine["carried_from"]) == {json.loads((LEGACY / "interim.json").read_text())["note"]}
        keys = ["method", "difficulty", "delay_profile"]
        both = mine.merge(theirs, on=keys, suffixes=("", "_then"))
        assert len(both) and (both["success_rate_mean"] == both["success_rate_mean_then"]).all()
        md = (out / f"{name}.md").read_text()
        assert f"Rows marked{CARRIED_MARK} are the 2026-12-17 laptop run" in md
    ablation = pd.read_csv(out / "table_ablation.csv")  # the relabelled reference rows keep the mark too
    assert f"Full Augmented State w/o SC{CARRIED_MARK}" in set(ablation["label"])


def test_the_scores_and_rliable_tables_mark_the_carried_methods(carried):
    out, _ = carried
    scores = pd.read_csv(out / "run_scores_main.csv")
    assert scores["label"].str.endswith(CARRIED_MARK).all() and scores["carried_from"].notna().all()
    iqm = pd.read_csv(out / "table_iqm_hard.csv")
    assert iqm["label"].str.endswith(CARRIED_MARK).all()
    poi = pd.read_csv(out / "table_probability_of_improvement.csv")
    assert poi["label_x"].str.endswith(CARRIED_MARK).all() and poi["label_y"].str.endswith(CARRIED_MARK).all()


def test_the_claims_count_a_carried_row_at_its_own_n_and_stay_pending(carried):
    out, result = carried
    claims = pd.read_csv(out / "table_claims.csv")
    assert set(claims["verdict"].str.split().str[0]) == {"pending"} and set(result["claims"]) == set(range(1, 7))
    # a carried row counts at its own 3 seeds; claims 4 and 6 also read the *-sc rows, which hold none
    assert dict(zip(claims["claim"], claims["n"])) == {1: 3, 2: 3, 3: 3, 4: 0, 5: 3, 6: 0}


def test_the_strip_plot_names_a_carried_row_and_says_what_the_mark_means(carried):
    from darom.results.claims import read_scores
    from darom.results.strips import draw_run_scores, strip_rows

    out, _ = carried
    scores = read_scores(out)
    rows = strip_rows(scores)
    held = rows[rows["n_seeds"] > 0]
    assert len(held) and held["label"].str.endswith(CARRIED_MARK).all()
    assert not rows[rows["n_seeds"] == 0]["label"].str.endswith(CARRIED_MARK).any()  # "no seeds yet": nothing carried
    fig = draw_run_scores(scores)
    texts = [t.get_text() for t in fig.texts]
    assert any(t.startswith(CARRIED_MARK.strip() + " the 2026-12-17 laptop run") for t in texts)


def test_what_settle_trains_for_a_carried_row_is_every_seed_of_the_interim(carried):
    from darom.results.claims import read_scores
    from darom.results.settling import seeds_held, settle_text

    out, _ = carried
    scores = read_scores(out)
    assert seeds_held(scores, ("no-encoder", "uniform")) == []  # its seeds 0-2 are the 2026-12-17 run's
    assert "no-encoder seeds 0, 1, 2, 3, 4" in settle_text([("no-encoder", "uniform")], scores, 5)
    campaign = scores.assign(carried_from=None)  # the same seeds as the campaign's own: only 3 and 4 are left
    assert seeds_held(campaign, ("no-encoder", "uniform")) == [0, 1, 2]


def test_a_part_way_table_says_so_in_its_caption_and_a_whole_one_has_the_usual_caption(tmp_path):
    """A carry folder without the main table's MPC rows: the main table is written part-way, the rest whole."""
    import shutil
    from darom.results.tables import CAPTIONS
    carry = tmp_path / "carry"
    shutil.copytree(LEGACY, carry)
    main = pd.read_csv(carry / "table_main_results.csv")
    main[main["method"] != "mpc"].to_csv(carry / "table_main_results.csv", index=False)
    (tmp_path / "runs").mkdir()
    result = write_interim("laptop", tmp_path / "runs", tmp_path / "out", carry=carry)
    assert len(result["tables"]["table_main_results"]["missing"]) == 3  # MPC on three difficulties
    for name in ("table_main_results", "table_ablation", "table_delay_profiles"):
        tex, missing = (tmp_path / "out" / f"{name}.tex").read_text(), result["tables"][name]["missing"]
        if missing:
            assert f"{CAPTIONS[name]} (preset laptop; {len(missing)} rows still to evaluate)" in tex, name
        else:
            assert f"\\caption{{{CAPTIONS[name]}}}" in tex, name
