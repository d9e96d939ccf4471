"""scripts/selection_study.py and scripts/selection_analysis.py: disjoint episode sets, the rules'
picks and regrets on constructed checkpoint scores, and a real smoke study (SUMO + SB3) whose replayed
selection episodes reproduce the run's own in-training evaluation."""
import importlib.util
import sys
from pathlib import Path

import pandas as pd
import pytest

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


def _load(name):
    sys.path.insert(0, str(SCRIPTS))
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def study():
    return _load("selection_study")


@pytest.fixture(scope="module")
def analysis():
    return _load("selection_analysis")


def test_selection_fresh_and_table_episodes_are_disjoint(study):
    from darom.experiments.episodes import episode_seed

    table = {episode_seed(e, i) for e in range(48) for i in range(500)}  # evaluation seeds 0-47
    for seed in (90, 91):  # the study's training seeds (the in-training episodes of seed 0 meet evaluation
        # seed 9's: 10,000,030 = episode_seed(9, 0); the common-random-numbers work of issue 35 item 1)
        s, f = study.episode_seeds("selection", seed, 50), study.episode_seeds("fresh", seed, 50)
        assert len(set(s)) == 50 and not set(s) & set(f)
        assert s[:10] == [10_000_000 + seed * 1000 + i for i in range(10)]  # the in-training episodes
        assert not (set(s) | set(f)) & table
    for seed in range(1000):  # fresh episodes meet no table episode of any training seed
        assert not set(study.episode_seeds("fresh", seed, 500)) & table
    assert not set(study.episode_seeds("fresh", 90, 1000)) & set(study.episode_seeds("fresh", 91, 1000))
    with pytest.raises(ValueError, match="episodes per set must be in 1..1000"):
        study.episode_seeds("fresh", 0, 1001)


def _ckpts(method, seed, s_rates, f_rates):
    """Checkpoint rows: s_rates / f_rates map step -> (success, collision) on S (every N) and F."""
    rows = []
    for step, (succ, coll) in s_rates.items():
        for n in (10, 20, 50):
            rows.append({"method": method, "seed": seed, "env_steps": step, "set": f"S{n}", "episodes": n,
                         "success_rate": succ,
                         "collision_rate": coll, "avg_return": -1000.0 - 5 * (100 - coll)})
    for step, (succ, coll) in f_rates.items():
        rows.append({"method": method, "seed": seed, "env_steps": step, "set": "F", "episodes": 50,
                     "success_rate": succ,
                     "collision_rate": coll, "no_merge_rate": 100 - succ - coll, "avg_return": 0.0,
                     "avg_velocity": 20.0, "safety_overrides": 0.0})
    return rows


def test_picks_regret_and_the_crash_the_current_rule_keeps(analysis):
    # a run that never merges on S: a crash at 5k, stalls later; on F the 10k stall merges sometimes
    run = _ckpts("nosc", 90, {5000: (0, 100), 10000: (0, 0), 15000: (0, 30)},
                 {5000: (0, 100), 10000: (20, 0), 15000: (10, 40)})
    p = analysis.picks(pd.DataFrame(run), [5000, 10000, 15000]).set_index("rule")
    assert p.loc["current", "picked_steps"] == 5000 and p.loc["current", "regret"] == 20.0
    assert p.loc["current", "miss"] and not p.loc["current", "admissible"]
    assert p.loc["succ-coll-later-50", "picked_steps"] == 10000 and p.loc["succ-coll-later-50", "regret"] == 0.0
    assert p.loc["final", "picked_steps"] == 15000 and p.loc["final", "regret"] == 10.0
    assert p.loc["final", "best_steps"] == "10000"
    unfinished = pd.DataFrame(_ckpts("gru", 90, {5000: (100, 0)}, {5000: (100, 0)}))
    assert analysis.picks(unfinished, [5000, 10000, 15000]).empty  # a run not fully played does not count
    s = analysis.summary(p.reset_index()).set_index("rule")
    assert s.loc["current", "mean_regret"] == 20.0 and s.loc["current", "misses"] == 1


def _episodes(seeds, outcomes, ret=-1000.0):
    return pd.DataFrame({"seed": seeds, "outcome": outcomes, "return": ret, "velocity": 20.0, "jerk": 0.0,
                         "abs_jerk": 0.0, "merge_time": float("nan"), "safety_overrides": 3})


def test_an_interrupted_study_is_read_on_the_episodes_every_checkpoint_has(analysis, tmp_path):
    run = tmp_path / "run"
    (run / "evaluated").mkdir(parents=True)
    (run / "plays").mkdir()
    evals = pd.DataFrame({"env_steps": [5000, 10000], "success_rate": [30.0, 0.0], "collision_rate": [70.0, 0.0],
                          "no_merge_rate": [0.0, 100.0], "avg_return": [-900.0, -1400.0], "avg_velocity": [9.0, 3.0]})
    evals.to_csv(run / "evals.csv", index=False)
    for step in (5000, 10000):
        (run / "evaluated" / f"step-{step:06d}.zip").write_bytes(b"")
        _episodes(range(10), ["success"] * 5 + ["no_merge"] * 5).to_csv(
            run / "plays" / f"step-{step:06d}-fresh-000.csv", index=False)
    _episodes(range(10, 20), ["collision"] * 10).to_csv(run / "plays" / "step-005000-selection-010.csv", index=False)
    _episodes(range(10, 20), ["success"] * 10).to_csv(run / "plays" / "step-010000-fresh-010.csv", index=False)
    rows = pd.DataFrame(analysis.checkpoint_rows("m", 90, run, 50)).set_index(["env_steps", "set"])
    assert rows.loc[(5000, "S10"), "success_rate"] == 30.0 and rows.loc[(10000, "S10"), "collision_rate"] == 0.0
    assert rows.loc[(5000, "S10"), "avg_return"] == -900.0 and not rows["s0_replayed"].any()
    assert (10000, "S20") not in rows.index  # checkpoint 10k has no selection chunk 1: no S20 for any
    assert (rows.xs("F", level="set")["episodes"] == 10).all()  # F on the 10 episodes both have
    assert rows.loc[(10000, "F"), "success_rate"] == 50.0
    _episodes(range(10, 20), ["no_merge"] * 10).to_csv(run / "plays" / "step-010000-selection-010.csv", index=False)
    replay = _episodes(range(10), ["success"] * 3 + ["collision"] * 7, ret=-900.0)
    replay.to_csv(run / "plays" / "step-005000-selection-000.csv", index=False)
    rows = pd.DataFrame(analysis.checkpoint_rows("m", 90, run, 50)).set_index(["env_steps", "set"])
    assert rows.loc[(5000, "S20"), "collision_rate"] == 85.0 and rows.loc[(10000, "S20"), "no_merge_rate"] == 100.0
    assert rows.loc[(5000, "S20"), "replay_matches_evals"] == 1.0 and rows.loc[(5000, "S20"), "s0_replayed"]


@pytest.mark.slow
@pytest.mark.sumo
def test_smoke_study_replays_the_in_training_evaluation(study, analysis, tmp_path):
    out, figs = tmp_path / "runs", tmp_path / "figs"
    common = ["--preset", "smoke", "--steps", "100", "--eval-freq", "100", "--episodes", "2", "--seeds", "90",
              "--methods", "no-encoder", "--out", str(out)]
    assert study.main(["run", *common]) == 0
    run = next((out / "no-encoder" / "hard").glob("s90-*"))
    assert sorted(p.name for p in (run / "evaluated").iterdir()) == ["step-000100.zip"]
    played = sorted(p.name for p in (run / "plays").iterdir())
    assert played == ["step-000100-fresh-000.csv", "step-000100-selection-000.csv"]
    stamp = {p: p.stat().st_mtime_ns for p in (run / "plays").iterdir()}
    assert study.main(["run", *common]) == 0  # resumed: nothing is played again
    assert {p: p.stat().st_mtime_ns for p in (run / "plays").iterdir()} == stamp
    assert study.main(["analyse", *common, "--figures", str(figs)]) == 0
    ckpts = pd.read_csv(figs / "checkpoints.csv")
    assert (ckpts["replay_matches_evals"] == 1.0).all()  # S[:N] starts with the run's own evaluation episodes
    assert set(pd.read_csv(figs / "picks.csv")["rule"]) == set(analysis.CANDIDATES)
    assert (figs / "checkpoint_scores.png").stat().st_size > 10_000


def test_bad_method_is_one_error_line(study, capsys):
    assert study.main(["run", "--methods", "mpc", "--out", "/nonexistent/x"]) == 2
    assert capsys.readouterr().err.startswith("error: method 'mpc' is not learned")
