"""The toy Pendulum RDMDP of notebook 00 (darom.toy): caching, parallel runs, every preset."""
from __future__ import annotations

import pandas as pd

from darom.presets import PRESETS
from darom.toy import TOY_BUDGETS, TOY_SEEDS, run_toy_experiment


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
