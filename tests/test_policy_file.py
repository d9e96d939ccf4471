"""Policy files (darom.agents.policy_file): the shipped actor plays the SB3 model's actions bit for bit,
on real env observations (real SUMO), for the MLP, GRU and Transformer encoders and No Encoder."""
import json
import os

import numpy as np
import pytest
import torch
from stable_baselines3 import SAC

import darom
from darom.agents.policy_file import SPEC_FILE, WEIGHTS_FILE, export_policy, find_policy, load_policy
from darom.agents.stack import make_env
from darom.artifacts import DamagedArtifact
from darom.experiments.episodes import DeterministicActor
from darom.experiments.runs import resolve_config
from darom.experiments.sac_run import _build_model

pytestmark = [pytest.mark.sumo, pytest.mark.slow]


@pytest.fixture(scope="module")
def observations():
    """x_t of a real Hard episode of DAROM-GRU's stack (the same layout for every full-view method),
    played with a seeded random action sequence; the action buffer fills up as it goes."""
    env = make_env("darom-gru", "hard", "uniform", 20, {"road": "paper", "ego_time_limit_s": 30.0},
                   train_reward=False)
    rng = np.random.default_rng(0)
    try:
        obs, _ = env.reset(seed=7)
        seen = [obs]
        for _ in range(60):
            action = rng.uniform(env.action_space.low, env.action_space.high).astype(np.float32)
            obs, _, terminated, truncated, _ = env.step(action)
            seen.append(obs)
            if terminated or truncated:
                obs, _ = env.reset(seed=8)
        return np.asarray(seen, dtype=np.float32)
    finally:
        env.close()


@pytest.mark.parametrize("method", ["darom-gru", "darom-mlp", "darom-transformer", "no-encoder"])
def test_a_policy_file_plays_the_sb3_models_actions_exactly(method, observations, tmp_path):
    config = resolve_config(method, "hard", 0, "smoke")  # the fast trainer, as the presets train
    env = make_env(method, "hard", "uniform", 20, config["env"], train_reward=True)
    try:
        model = _build_model(config, env, "cpu")
    finally:
        env.close()
    torch.manual_seed(1)
    for p in model.policy.actor.parameters():  # weights away from their init, as a trained actor's
        p.data.add_(0.05 * torch.randn_like(p))
    model.save(tmp_path / "model.zip")
    folder = export_policy(model, tmp_path / "policy", method, env_steps=1234)
    assert sorted(os.listdir(folder)) == sorted([SPEC_FILE, WEIGHTS_FILE])
    assert os.path.getsize(folder / WEIGHTS_FILE) < 1_000_000  # at most about 1 MB a run
    shipped = darom.load_policy(folder)  # the public name
    assert shipped.method == method and shipped.env_steps == 1234
    sb3 = SAC.load(tmp_path / "model.zip", device="cpu")  # what the tables' evaluation loads
    fast = DeterministicActor(sb3)
    obs = observations[:, :sb3.observation_space.shape[0]]
    for x in obs:  # one x_t at a time, as play_episode calls it
        want, _ = sb3.predict(x, deterministic=True)
        got, state = shipped.predict(x, state=None, episode_start=None, deterministic=True)
        assert state is None and got.dtype == want.dtype and np.array_equal(got, want)
        assert np.array_equal(fast.predict(x)[0], got)
    assert np.array_equal(shipped.predict(obs)[0], sb3.predict(obs, deterministic=True)[0])  # a batch
    live = model.predict(obs[5], deterministic=True)[0]  # the trainer's own model (fused GRU kernel)
    assert np.array_equal(live, shipped.predict(obs[5])[0])
    spec = json.loads((folder / SPEC_FILE).read_text())
    assert spec["versions"]["stable_baselines3"] and spec["net_arch"] == [256, 256]
    assert spec["encoder"] == config["method"]["encoder"]


def test_a_policy_folder_is_found_checked_and_replaced_whole(observations, tmp_path):
    config = resolve_config("darom-gru", "hard", 0, "smoke")
    env = make_env("darom-gru", "hard", "uniform", 20, config["env"])
    try:
        model = _build_model(config, env, "cpu")
    finally:
        env.close()
    folder = export_policy(model, tmp_path / "run" / "policy", "darom-gru", run={"name": "x", "config": config})
    assert find_policy(tmp_path / "run") == folder and find_policy(folder / SPEC_FILE) == folder
    assert find_policy(tmp_path) is None
    assert not [p for p in folder.parent.iterdir() if p.name.startswith(".")]  # no temp folder left behind
    before = load_policy(tmp_path / "run").predict(observations[10])[0]
    model.policy.actor.mu.bias.data += 1.0
    export_policy(model, folder, "darom-gru")  # over the old one: replaced, nothing of it left
    assert not np.array_equal(load_policy(folder).predict(observations[10])[0], before)
    assert sorted(p.name for p in folder.parent.iterdir()) == ["policy"]
    raw = bytearray((folder / WEIGHTS_FILE).read_bytes())  # one byte of the weights changed
    raw[-1] ^= 1
    (folder / WEIGHTS_FILE).write_bytes(bytes(raw))
    with pytest.raises(DamagedArtifact, match="sha256"):
        load_policy(folder)
    with pytest.raises(FileNotFoundError, match="no policy"):
        load_policy(tmp_path / "nowhere")
