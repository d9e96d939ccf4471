"""A trained agent, shown (darom.results.showcase): two policy files play one table episode of Hard
(real SUMO, real SB3 actors) under the same delay draws; the figure marks exactly the safety
controller's overrides and is the same file byte for byte from the same inputs."""
import numpy as np
import pytest
import torch

from darom.agents.policy_file import export_policy
from darom.agents.stack import make_env
from darom.delay.channel import DelayChannel
from darom.delay.specs import sample_delays
from darom.experiments.episodes import table_episode_seeds
from darom.experiments.runs import resolve_config, run_dir_for
from darom.experiments.sac_run import _build_model
from darom.results.showcase import (fig_showcase, gif_showcase, local_policy, override_spans, play_showcase,
                                    shipped_policy, showcase_policies, table_episode)

pytestmark = [pytest.mark.sumo, pytest.mark.slow]
METHODS = {"DAROM-GRU": "darom-gru", "No Encoder": "no-encoder"}
STEPS = 150  # of the smoke preset's 300 (ego_time_limit_s = 30 s)


def _policy(method, folder, scale, seed):
    """A smoke-config actor moved away from its init (as a trained one is), shipped as a policy folder."""
    config = resolve_config(method, "hard", 0, "smoke")
    env = make_env(method, "hard", "uniform", 20, config["env"], train_reward=True)
    try:
        model = _build_model(config, env, "cpu")
    finally:
        env.close()
    torch.manual_seed(seed)
    for p in model.policy.actor.parameters():
        p.data.add_(scale * torch.randn_like(p))
    return export_policy(model, folder, method, run={"name": method, "config_hash": "test", "config": config})


@pytest.fixture(scope="module")
def policies(tmp_path_factory):
    base = tmp_path_factory.mktemp("showcase")
    return {label: _policy(m, base / m / "policy", 0.3, i + 1) for i, (label, m) in enumerate(METHODS.items())}


@pytest.fixture(scope="module")
def played(policies):
    seed = table_episode_seeds(1, 2, independent=True)[0][0]  # E_0, the first table episode
    assert table_episode(0) == seed == 1_000_003 and table_episode(1) == seed + 1
    return seed, play_showcase(policies, seed, render_every=10, max_steps=STEPS)


def _omega_from_seed(seed, n):
    """ω_t of the episode seed's delay draws alone (no env, no policy): d_t through the channel."""
    delays = sample_delays("uniform", n, 20, seed=seed)
    channel = DelayChannel(20)
    channel.reset(np.zeros(1))
    return np.array([t - channel.step(np.zeros(1), int(d)).index for t, d in enumerate(delays, start=1)])


def test_both_agents_see_the_same_delay_draws_on_the_same_episode(played):
    seed, result = played
    gru, plain = result["DAROM-GRU"].steps, result["No Encoder"].steps
    assert result["DAROM-GRU"].method == "darom-gru" and result["No Encoder"].method == "no-encoder"
    n = min(len(gru), len(plain))
    assert n > 50
    assert not np.allclose(gru["speed"][:n], plain["speed"][:n])  # two agents that drive differently ...
    assert np.array_equal(gru["omega"][:n], plain["omega"][:n])  # ... under the same ω_t
    assert np.array_equal(gru["omega"][:n], _omega_from_seed(seed, n))  # ω_t is the episode seed's alone
    assert gru["omega"].max() > 3 and np.allclose(gru["t_s"], np.arange(1, len(gru) + 1) * 0.1)


def test_the_figure_marks_every_override_and_is_deterministic(played, tmp_path):
    _, result = played
    overrides = {label: int(p.steps["safety_override"].sum()) for label, p in result.items()}
    assert sum(overrides.values()) > 0
    marked = fig_showcase(result, [tmp_path / "a.png"], n_frames=3)
    assert marked == overrides
    fig_showcase(result, [tmp_path / "b.png"], n_frames=3)
    assert (tmp_path / "a.png").read_bytes() == (tmp_path / "b.png").read_bytes()
    gif = gif_showcase(result, tmp_path / "a.gif")
    assert gif_showcase(result, tmp_path / "b.gif").read_bytes() == gif.read_bytes()
    import imageio.v2 as imageio

    frames = imageio.mimread(gif)
    assert len(frames) == STEPS // 10 and frames[0].shape[0] == 2 * (result["DAROM-GRU"].frames[0].shape[0] + 14)


def test_override_spans():
    assert override_spans([]) == []
    assert override_spans([True, True, False, True]) == [(0, 2), (3, 4)]
    assert override_spans([False, True, True]) == [(1, 3)]


def test_policies_are_found_in_an_archive_and_here(policies, tmp_path):
    import shutil

    assert shipped_policy("darom-gru", "hard", tmp_path) is None
    for seed in (2, 1):
        shutil.copytree(policies["DAROM-GRU"], tmp_path / "runs" / "darom-gru" / "hard" / f"s{seed}-abc" / "policy")
    (tmp_path / "runs" / "darom-gru" / "hard" / "s0-abc").mkdir()  # a record without a policy
    assert shipped_policy("darom-gru", "hard", tmp_path) == tmp_path / "runs/darom-gru/hard/s1-abc/policy"
    assert local_policy("no-encoder", "hard", "smoke", tmp_path) is None
    run = run_dir_for(resolve_config("no-encoder", "hard", 0, "smoke"), tmp_path)
    shutil.copytree(policies["No Encoder"], run / "policy")
    assert local_policy("no-encoder", "hard", "smoke", tmp_path) == run / "policy"


def test_bad_input_is_refused_before_playing(policies, tmp_path):
    with pytest.raises(ValueError, match="episode_seed"):
        play_showcase(policies, -1)
    with pytest.raises(ValueError, match="at least one"):
        play_showcase({}, 1)
    with pytest.raises(FileNotFoundError, match="no policy"):
        play_showcase({"x": tmp_path}, 1)
    odd = _policy("no-encoder", tmp_path / "odd", 0.0, 0)
    import json

    spec = json.loads((odd / "policy.json").read_text())
    spec["run"]["config"]["env"]["ego_time_limit_s"] = 20.0
    (odd / "policy.json").write_text(json.dumps(spec))
    with pytest.raises(ValueError, match="different env"):
        play_showcase({"a": policies["DAROM-GRU"], "b": odd}, 1)


def test_the_showcase_plays_the_archives_policies_else_the_runs_here_else_none(policies, tmp_path):
    import shutil

    archive, runs = tmp_path / "archive", tmp_path / "runs"
    shown, line = showcase_policies("smoke", runs, archive)
    assert shown == {} and "ships no hard policy of darom-gru / no-encoder" in line and "nothing to show" in line
    for label, method in METHODS.items():  # the runs the smoke grid trains here
        shutil.copytree(policies[label], run_dir_for(resolve_config(method, "hard", 0, "smoke"), runs) / "policy")
    shown, line = showcase_policies("smoke", runs, archive)
    assert set(shown) == set(METHODS) and "playing the smoke preset's runs trained here" in line
    assert showcase_policies("smoke", runs, None)[1].startswith("no archive given: playing")
    shutil.copytree(policies["DAROM-GRU"], archive / "runs" / "darom-gru" / "hard" / "s0-x" / "policy")
    assert "ships no hard policy of no-encoder:" in showcase_policies("smoke", runs, archive)[1]  # one is not enough
    shutil.copytree(policies["No Encoder"], archive / "runs" / "no-encoder" / "hard" / "s0-y" / "policy")
    shown, line = showcase_policies("smoke", runs, archive)
    assert shown["No Encoder"] == archive / "runs/no-encoder/hard/s0-y/policy" and "ships" in line
