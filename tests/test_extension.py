"""The steady road's table (darom.results.extension): carried per-run scores, Student-t intervals, first checkpoints."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy.stats import t

from darom.results.extension import carried_model_steps, write_steady_table


def _scores(method: str, label: str, difficulty: str, success: list[float]) -> pd.DataFrame:
    return pd.DataFrame({"method": method, "label": label, "difficulty": difficulty, "delay_profile": "uniform",
                         "protocol": "independent training seeds", "run": range(len(success)),
                         "success_rate": success, "collision_rate": 0.0, "no_merge_rate": 0.0,
                         "avg_return": 1.0, "avg_velocity": 10.0})


def _evals(method: str, seed: int, success: list[float]) -> pd.DataFrame:
    return pd.DataFrame({"env_steps": [5000 * (i + 1) for i in range(len(success))], "success_rate": success,
                         "method": method, "seed": seed})


def test_the_old_selection_is_recovered_and_first_checkpoints_marked() -> None:
    evals = pd.concat([_evals("a", 0, [0, 0, 0]), _evals("a", 1, [0, 20, 20]), _evals("b", 0, [30, 10, 0])])
    steps = carried_model_steps(evals).set_index(["method", "seed"])
    assert steps.loc[("a", 0), "model_env_steps"] == 5000 and steps.loc[("a", 0), "first_checkpoint"]
    assert steps.loc[("a", 1), "model_env_steps"] == 10000 and not steps.loc[("a", 1), "first_checkpoint"]
    # a run whose first evaluation really was its best is marked too: it played that model
    assert steps.loc[("b", 0), "first_checkpoint"]


def test_steady_table_recomputes_student_t_intervals_and_labels_the_road(tmp_path) -> None:
    carried = tmp_path / "carried"
    carried.mkdir()
    pd.concat([_scores("darom-gru", "DAROM-GRU", "hard", [10.0, 20.0, 30.0]),
               _scores("darom-gru", "DAROM-GRU", "easy", [50.0, 50.0, 80.0])]).to_csv(
        carried / "run_scores_main.csv", index=False)
    pd.concat([_scores("darom-gru", "DAROM-GRU", "hard", [10.0, 20.0, 30.0]),
               _scores("delayed-only", "Delayed State Only", "hard", [0.0, 0.0, 0.0])]).to_csv(
        carried / "run_scores_ablation.csv", index=False)
    evals = tmp_path / "evals.csv"
    pd.concat([_evals("darom-gru", s, [0, 10 * s, 20]) for s in range(3)]
              + [_evals("delayed-only", s, [0, 0, 0]) for s in range(3)]).to_csv(evals, index=False)
    choices = tmp_path / "choices.csv"
    pd.DataFrame([{"variant": "steady", "road": "steady", "difficulty": d, "policy": p, "episodes": 60,
                   "success_rate": s, "collision_rate": 100 - s, "no_merge_rate": 0.0, "avg_return": 0.0,
                   "avg_velocity": 20.0} for d in ("easy", "hard") for p, s in (("mpc_delay", 5.0),
                                                                           ("mpc_no_delay", 25.0), ("scripted", 90.0))]
                 ).to_csv(choices, index=False)
    df = write_steady_table(carried, evals, choices, tmp_path / "out")
    hard_gru = df[(df["difficulty"] == "hard") & (df["method"] == "darom-gru")].iloc[0]
    assert len(df[df["method"] == "darom-gru"]) == 2  # the shared Full-state row is not counted twice
    assert hard_gru["success_rate_mean"] == pytest.approx(20.0)
    assert hard_gru["success_rate_ci95"] == pytest.approx(t.ppf(0.975, 2) * 10.0 / np.sqrt(3))
    assert hard_gru["model_env_steps"] == "15000/15000/10000" and not hard_gru["first_checkpoint"]
    assert df[df["method"] == "delayed-only"].iloc[0]["first_checkpoint"]
    mpc = df[df["method"] == "mpc"]
    assert set(mpc["label"]) == {"MPC", "MPC (no delay, Ω_max = 0)"} and len(mpc) == 4
    assert list(df["difficulty"].drop_duplicates()) == ["easy", "hard"]
    md = (tmp_path / "out" / "table_steady_road.md").read_text()
    assert "Beyond the paper" in md and "Delayed State Only ¹" in md and "percentile-bootstrap interval over seeds" in md
    with pytest.raises(FileNotFoundError, match="run_scores_main.csv is missing"):
        write_steady_table(tmp_path / "nowhere", evals, choices, tmp_path / "out2")


def test_the_two_roads_at_the_egos_entry_with_real_sumo() -> None:
    """The paper's road is filling (ego at 10 s); the steady road is full (ego after 120 s)."""
    from darom.results.extension import roads_at_entry

    df = roads_at_entry(("hard",), range(2))
    assert set(df["lane"]) == {1, 2, 3, 4, 5} and len(df) == 2 * 2 * 5
    entry = df.groupby("road")["entry_time"]
    assert entry.max()["paper"] == pytest.approx(10.0) and entry.min()["steady"] >= 120.0
    per_road = df.groupby("road")["vehicles"].sum()
    assert per_road["steady"] > 2 * per_road["paper"]


def test_two_episodes_of_one_bucket_are_closer_than_two_of_different_buckets() -> None:
    from darom.results.extension import bucket_spread

    spread = bucket_spread("hard", range(8), buckets=2).set_index("pair")
    assert spread["pairs"].sum() == 8 * 7 // 2 and spread.loc["same bucket", "pairs"] > 0
    # a bucket's episodes differ only by 0..10 s of settling: their roads are far closer than other buckets'
    assert spread.loc["same bucket", "lane1_speed_diff_mps"] < spread.loc["different buckets", "lane1_speed_diff_mps"]


def test_the_roads_page_is_what_the_committed_measurements_generate(tmp_path) -> None:
    import shutil
    from pathlib import Path

    from darom.results.extension import update_roads_page

    root = Path(__file__).resolve().parents[1]
    page = tmp_path / "roads.md"
    shutil.copy(root / "docs" / "roads.md", page)
    assert update_roads_page(page, root / "figures" / "scenario_choices.csv",
                             root / "figures" / "steady" / "bucket_spread.csv") is False
    choices = pd.read_csv(root / "figures" / "scenario_choices.csv", keep_default_na=False)
    choices.loc[choices["variant"] == "default", "success_rate"] = 12.5
    choices.to_csv(tmp_path / "choices.csv", index=False)
    assert (choices["variant"] == "default").any()  # the paper's road is measured in the committed CSV
    assert update_roads_page(page, tmp_path / "choices.csv", tmp_path / "none.csv") is True
    assert "| paper (default) | Hard | 12 / " in page.read_text()


def test_steady_table_cli_names_a_missing_input(tmp_path, capsys) -> None:
    from darom import cli

    assert cli.main(["steady-table", "--carried", str(tmp_path / "nowhere"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "nowhere/run_scores_main.csv is missing" in err
    assert not (tmp_path / "o").exists()  # nothing written
