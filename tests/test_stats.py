"""rliable statistics over runs: IQM and probability of improvement with seeded
stratified-bootstrap intervals, per-run scores read from evaluations, the figure."""
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pandas as pd
import pytest

from darom.results import stats

REPS = 200


def _scores(values):
    rows = [{"method": m, "label": m, "difficulty": "hard", "delay_profile": "uniform",
             "protocol": "independent training seeds", "run": i, "success_rate": float(s)}
            for m, runs in values.items() for i, s in enumerate(runs)]
    return pd.DataFrame(rows)


def test_iqm_is_rliables_trimmed_mean_and_the_interval_contains_it():
    df = _scores({"darom-gru": [10, 20, 30, 40], "no-encoder": [50, 50, 50, 50]})
    est = stats.iqm_estimates(df, reps=REPS).set_index("method")
    assert est.loc["darom-gru", "iqm"] == pytest.approx(25.0)  # mean of the middle two runs
    assert est.loc["darom-gru", "iqm_low"] <= 25.0 <= est.loc["darom-gru", "iqm_high"]
    assert est.loc["darom-gru", "iqm_high"] - est.loc["darom-gru", "iqm_low"] > 0
    assert est.loc["no-encoder", ["iqm_low", "iqm_high"]].tolist() == [50.0, 50.0]
    assert est.loc["darom-gru", "n_runs"] == 4


def test_probability_of_improvement_orders_methods():
    df = _scores({"darom-gru": [90, 95, 99], "no-encoder": [10, 20, 30], "darom-mlp": [90, 95, 99],
                  "drl-ormoc": [99.5, 99.7, 100]})
    p = stats.improvement_probabilities(df, reps=REPS).set_index("method_y")
    assert list(p.index) == ["no-encoder", "darom-mlp", "drl-ormoc"]  # the target is not its own baseline
    assert p.loc["no-encoder", "probability"] == 1.0 and p.loc["no-encoder", "probability_low"] == 1.0
    assert p.loc["darom-mlp", "probability"] == 0.5  # identical runs: ties count one half
    assert p.loc["drl-ormoc", "probability"] == 0.0 and p.loc["drl-ormoc", "probability_high"] == 0.0


def test_estimates_are_seeded_and_leave_numpys_generator_alone():
    rng = np.random.default_rng(3)
    df = _scores({"darom-gru": rng.uniform(0, 100, 5), "no-encoder": rng.uniform(0, 100, 5)})
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    a = stats.improvement_probabilities(df, reps=REPS, seed=7)
    assert np.array_equal(np.random.get_state()[1], before)
    b = stats.improvement_probabilities(df, reps=REPS, seed=7)
    c = stats.improvement_probabilities(df, reps=REPS, seed=8)
    pd.testing.assert_frame_equal(a, b)
    assert not a[["probability_low", "probability_high"]].equals(c[["probability_low", "probability_high"]])


def test_unknown_method_is_a_clear_error():
    with pytest.raises(ValueError, match="no runs of method 'darom-gru' on 'easy'"):
        stats.iqm_estimates(_scores({"darom-gru": [1, 2]}), "easy", methods=["darom-gru"])


def test_write_reliable_writes_tables_and_a_real_figure(tmp_path):
    df = _scores({"darom-gru": [90, 95, 99], "no-encoder": [10, 20, 30], "mpc": [80, 81, 82]})
    paths = stats.write_reliable(df, tmp_path, reps=REPS)
    poi = pd.read_csv(tmp_path / "table_probability_of_improvement.csv")
    assert poi["method_y"].tolist() == ["no-encoder", "mpc"] and (poi["probability"] == 1.0).all()
    assert "P" in (tmp_path / "table_probability_of_improvement.md").read_text()
    assert r"\toprule" in (tmp_path / "table_probability_of_improvement.tex").read_text()
    image = mpimg.imread(paths["fig"])
    assert paths["fig"] == tmp_path / "fig_reliable_hard.png" and image.shape[1] > 500 and image.std() > 0.01


def test_run_scores_reads_each_evaluations_episodes(tmp_path):
    """Per-run success rates come from each row's episodes.csv (one run per eval_seed)."""
    from darom.experiments.jobs import evaluation_jobs

    jobs = evaluation_jobs("ablation", "laptop", tmp_path)
    for k, job in enumerate(jobs):
        eps = pd.DataFrame([{"eval_seed": s, "outcome": "success" if i < s + k else "no_merge", "return": 1.0,
                             "velocity": 20.0, "jerk": 0.0, "abs_jerk": 0.0, "merge_time": 5.0,
                             "safety_overrides": 0} for s in job["seeds"] for i in range(4)])
        Path(job["out"]).mkdir(parents=True)
        eps.to_csv(Path(job["out"]) / "episodes.csv", index=False)
    df = stats.run_scores("ablation", "laptop", tmp_path)
    assert len(df) == 5 * 3 and set(df["protocol"]) == {"independent training seeds"}
    first = df[df["method"] == jobs[0]["method"]].sort_values("run")
    assert first["success_rate"].tolist() == [0.0, 25.0, 50.0]  # s successes of 4 for run s
    with pytest.raises(FileNotFoundError, match="episodes.csv is missing"):
        stats.run_scores("main", "laptop", tmp_path)
