"""The toy Pendulum RDMDP of notebook 00 (darom.experiments.toy): caching, parallel runs, every preset."""
from __future__ import annotations

import pandas as pd

from darom.experiments.presets import PRESETS
from darom.experiments.toy import TOY_BUDGETS, TOY_SEEDS, run_toy_experiment


def test_every_preset_has_a_toy_budget_and_seeds():
    assert set(TOY_BUDGETS) == set(PRESETS) == set(TOY_SEEDS)


def test_parallel_toy_runs_equal_sequential_ones_and_are_cached(tmp_path):
    sequential = run_toy_experiment(tmp_path / "a", 300, seeds=(0, 1), eval_episodes=1, jobs=1)
    parallel = run_toy_experiment(tmp_path / "b", 300, seeds=(0, 1), eval_episodes=1, jobs=2)
    pd.testing.assert_frame_equal(sequential, parallel)
    assert sorted(sequential.groupby(["view", "seed"]).groups) == [("delayed_only", 0), ("delayed_only", 1),
                                                                  ("full", 0), ("full", 1)]
    assert sequential.groupby("seed")["episode_return"].sum().nunique() == 2  # the seeds differ
    stamps = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "b").iterdir()}
    again = run_toy_experiment(tmp_path / "b", 300, seeds=(0, 1), eval_episodes=1, jobs=2)
    pd.testing.assert_frame_equal(again, parallel)
    assert {p.name: p.stat().st_mtime_ns for p in (tmp_path / "b").iterdir()} == stamps  # nothing retrained


def test_an_archive_gives_a_fresh_machine_the_toy_runs_without_training(tmp_path, monkeypatch):
    import darom.experiments.toy as toy

    archive = tmp_path / "archive"
    first = run_toy_experiment(tmp_path / "a", 300, seeds=(0,), eval_episodes=1, archive=archive)
    assert sorted(p.name for p in (archive / "toy").iterdir()) == sorted(p.name for p in (tmp_path / "a").iterdir())

    def no_training(*_args):
        raise AssertionError("a toy run in the archive was trained again")
    monkeypatch.setattr(toy, "_train_and_cache", no_training)
    fresh = run_toy_experiment(tmp_path / "fresh", 300, seeds=(0,), eval_episodes=1, archive=archive)
    pd.testing.assert_frame_equal(fresh, first)
    # a run the archive lacks is still trained (another budget: another name)
    monkeypatch.undo()
    other = run_toy_experiment(tmp_path / "fresh", 200, seeds=(0,), eval_episodes=1, archive=archive)
    assert other["env_steps"].max() <= 200 and len(list((archive / "toy").iterdir())) == 8
