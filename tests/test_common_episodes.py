"""Common random numbers (darom.experiments.episodes): every training seed and every method of a table
meets the same episodes, and the in-training selection episodes are disjoint from the tables' on both
roads (seeds below / above SELECTION_SEED_BASE; on the steady road, warm states of their own), for every
preset."""
from __future__ import annotations

import gymnasium as gym
import pandas as pd
import pytest

import darom
from darom.experiments.episodes import (SELECTION_SEED_BASE, TABLE_SEED_BASE, selection_config,
                                        selection_episode_seeds, table_episode_seeds)
from darom.experiments.jobs import evaluation_jobs, training_jobs
from darom.experiments.presets import PRESETS, get_preset
from darom.scenario.config import heldout_config, split_buckets

KINDS = ("main", "ablation", "ablation_sc", "delay_profiles")


def _rows(preset: str, tmp_path) -> list[dict]:
    return [e for kind in KINDS for e in evaluation_jobs(kind, preset, tmp_path)]


@pytest.mark.parametrize("preset", list(PRESETS))
def test_every_training_seed_and_method_plays_the_same_table_episodes(preset, tmp_path):
    n = get_preset(preset)["table_episodes"]
    first = [TABLE_SEED_BASE + i for i in range(n)]
    for e in _rows(preset, tmp_path):
        seeds = e["episode_seeds"]
        assert len(seeds) == len(e["seeds"]) and seeds[0] == first, e["method"]  # one set for every method
        if isinstance(e["run"], list):  # one training run per seed: all on the same episodes
            assert all(s == first for s in seeds)
        else:  # re-runs of one model, or a controller: each on episodes of its own, none repeated
            assert len({x for s in seeds for x in s}) == n * len(seeds)


@pytest.mark.parametrize("preset", list(PRESETS))
def test_selection_episodes_are_disjoint_from_the_tables_on_both_roads(preset, tmp_path):
    cfg = get_preset(preset)
    table = {x for e in _rows(preset, tmp_path) for s in e["episode_seeds"] for x in s}
    for kind in KINDS:
        for j in training_jobs([kind], preset):
            selection = set(selection_episode_seeds(j["seed"], cfg["eval_episodes"]))
            assert not selection & table, (preset, j)
    assert max(table) < SELECTION_SEED_BASE
    # the steady road: the warm states a table episode and a selection episode can draw (run_episodes
    # applies heldout_config over what it is given) are disjoint, and neither is training's
    env = {**cfg["env"], "road": "steady"}
    b = 64
    table_split = split_buckets(heldout_config(env)["warm_state_split"], b)
    selection_split = split_buckets(heldout_config(selection_config(env))["warm_state_split"], b)
    train_split = split_buckets(env.get("warm_state_split", "train"), b)
    assert not set(table_split) & set(selection_split)
    assert not set(train_split) & (set(table_split) | set(selection_split))


def test_the_rule_refuses_rows_that_would_reach_the_selection_seeds():
    assert table_episode_seeds(3, 2, independent=True) == [[TABLE_SEED_BASE, TABLE_SEED_BASE + 1]] * 3
    assert table_episode_seeds(2, 2, independent=False) == [[TABLE_SEED_BASE, TABLE_SEED_BASE + 1],
                                                            [TABLE_SEED_BASE + 2, TABLE_SEED_BASE + 3]]
    with pytest.raises(ValueError, match="would reach the selection episodes' seeds"):
        table_episode_seeds(10, 900_000, independent=False)
    with pytest.raises(ValueError, match="eval_episodes must be 0..1000"):
        selection_episode_seeds(0, 1001)


def test_chunks_carry_their_episode_seeds_in_their_identity(tmp_path):
    """The grid's chunks play the row's common episodes and are named by them, so a chunk of the older
    protocol (training seed s on its own episodes) is never taken for one of these."""
    from darom.experiments.archive import identity
    from darom.experiments.plan import plan

    p = plan("main", "laptop", out=tmp_path, chunk_episodes=20)
    for row in p.rows:
        for c in row.chunks:
            k = row.key["seeds"].index(c.job["eval_seed"])
            assert c.job["episode_seeds"] == row.key["episode_seeds"][k][c.job["a"]:c.job["b"]]
            assert identity(c.job, tmp_path)["episode_seeds"] == c.job["episode_seeds"]
    gru = next(r for r in p.rows if r.id == "eval darom-gru/hard/uniform")
    jobs = {c.job["eval_seed"]: c.job for c in gru.chunks if c.job["a"] == 0}
    assert jobs[0]["episode_seeds"] == jobs[2]["episode_seeds"]  # seeds 0 and 2 on the same episodes
    old = {**jobs[2], "episode_seeds": [1_000_003 * 3 + i for i in range(jobs[2]["b"])]}  # the old rule
    assert identity(old, tmp_path) != identity(jobs[2], tmp_path)


@pytest.mark.sumo
def test_evaluate_plays_the_episode_seeds_it_is_given(tmp_path):
    """A controller's two evaluation seeds on the same episode play it identically (the real MPC and SUMO)."""
    from darom.experiments.evaluation import evaluate

    env = {"ego_time_limit_s": 5}
    summary = evaluate("mpc", "easy", episodes=1, seeds=[0, 1], env_config=env, out=tmp_path / "e",
                       episode_seeds=[[TABLE_SEED_BASE], [TABLE_SEED_BASE]])
    episodes = pd.read_csv(tmp_path / "e" / "episodes.csv")
    assert episodes["seed"].tolist() == [TABLE_SEED_BASE] * 2 and episodes["eval_seed"].tolist() == [0, 1]
    played = episodes.drop(columns=["eval_seed"])
    assert played.iloc[0].equals(played.iloc[1])
    assert summary["key"]["episode_seeds"] == [[TABLE_SEED_BASE]] * 2


@pytest.mark.sumo
@pytest.mark.slow
def test_on_the_steady_road_table_and_selection_episodes_restore_different_warm_states(tmp_path):
    """The real env: a table episode and a selection episode restore warm states from their own buckets."""
    warm = {"road": "steady", "warmup_s": 20.0, "settle_max_s": 0.0, "warm_state_buckets": 2,
            "warm_state_dir": str(tmp_path)}
    got = {}
    for name, config, seed in [("table", heldout_config(warm), TABLE_SEED_BASE),
                               ("selection", heldout_config(selection_config(warm)), SELECTION_SEED_BASE)]:
        env = gym.make(darom.ENV_ID, difficulty="easy", config=config)
        try:
            env.reset(seed=seed)
            got[name] = env.unwrapped.warm_bucket
        finally:
            env.close()
    assert got["table"] in range(2, 4) and got["selection"] in range(4, 6)
