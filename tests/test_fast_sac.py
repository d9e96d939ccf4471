"""The fast SAC trainer (darom.agents.fast_sac) against stock SB3 SAC: same losses and same
parameters after equal gradient steps from equal weights, batch and random draws,
for every encoder; fast-trained models are plain SB3 models."""
from __future__ import annotations

import numpy as np
import pytest
import torch as th
from stable_baselines3 import SAC

from darom.agents.encoders import ENCODERS
from darom.agents.fast_sac import FAST_OPTIONS, FastSAC, check_trainer, sac_class, twin_q
from darom.bench.train import DummyAugmentedEnv
from sac_equivalence import LAYOUT, pair, parameter_mismatches, params, step


def _assert_same_step(stock: SAC, fast: SAC, gradient_steps: int = 1, lr_slack: float = 1e-3) -> None:
    """Equal losses, and equal parameters after the steps (``sac_equivalence.parameter_mismatches``;
    the gradients themselves: ``tests/test_fast_sac_gradients.py``)."""
    before = params(stock)
    assert all(th.equal(before[k], v) for k, v in params(fast).items())
    stock_losses, fast_losses = step(stock, gradient_steps), step(fast, gradient_steps)
    assert set(stock_losses) == set(fast_losses) and "train/critic_loss" in stock_losses
    for key in stock_losses:
        assert fast_losses[key] == pytest.approx(stock_losses[key], rel=1e-5, abs=1e-7), key
    assert not parameter_mismatches(stock, fast, before, gradient_steps, lr_slack)


@pytest.mark.parametrize("encoder", ENCODERS)
def test_one_fast_step_equals_one_sb3_step(encoder):
    _assert_same_step(*pair(encoder))


@pytest.mark.parametrize("encoder", ["none", "gru"])
def test_equal_with_a_shared_features_extractor(encoder):
    _assert_same_step(*pair(encoder, share=True))


def test_equal_over_several_steps_and_a_sparser_target_update():
    stock, fast = pair("mlp", target_update_interval=2)
    _assert_same_step(stock, fast, gradient_steps=3)


@pytest.mark.parametrize("option", [o for o in FAST_OPTIONS if FAST_OPTIONS[o]])
def test_each_option_off_keeps_the_math(option):
    _assert_same_step(*pair("gru", fast_options={option: False}))


@pytest.mark.parametrize("encoder", ["none", "gru"])
def test_critic_ensemble_keeps_the_math(encoder):
    # with SGD the update is lr * gradient, so this compares the gradients themselves; Adam's
    # first step lr * g / (|g| + eps) turns the ensemble's different float32 summation order into
    # visible differences wherever |g| is near eps (measured: 3e-5 of a weight's scale)
    sgd = {"optimizer_class": th.optim.SGD}
    stock, fast = pair(encoder, fast_options={"critic_ensemble": True}, policy_extra=sgd)
    assert fast._option("critic_ensemble") and not FastSAC._option(stock, "critic_ensemble")
    _assert_same_step(stock, fast, lr_slack=0.0)


@pytest.mark.parametrize("share", [False, True])
def test_fused_gru_gives_sb3s_gradients(share):
    # with SGD the update is lr * gradient: the fused GRU kernel's hand-written backward against
    # autograd of SB3's GRUCell loop, without Adam's amplification of float32 noise near eps
    stock, fast = pair("gru", share=share, policy_extra={"optimizer_class": th.optim.SGD})
    def kernels(model):
        return {m.gru_kernel for m in model.policy.modules() if hasattr(m, "gru_kernel")}

    assert kernels(fast) == {"fused"} and kernels(stock) == {"cell"}
    _assert_same_step(stock, fast, lr_slack=0.0)


def test_compiled_networks_keep_the_math():
    # torch.compile (off by default) of the actor's and critics' MLPs and the encoder's streams
    stock, fast = pair("mlp", fast_options={"compile": True})
    compiled = [m for m in fast.policy.modules() if getattr(m, "_compiled_call_impl", None) is not None]
    assert fast.actor.latent_pi in compiled and fast.critic.features_extractor.fusion in compiled
    _assert_same_step(stock, fast)


def test_a_wrong_update_is_caught():
    stock, fast = pair("none")
    before = params(stock)
    fast.tau = stock.tau * 2  # a different target update must not pass as equal
    step(stock, 2), step(fast, 2)
    wrong = parameter_mismatches(stock, fast, before, gradient_steps=2)
    assert wrong and all(w.startswith("critic_target.") for w in wrong), wrong


def _set_rms(model: SAC, name: str, index: tuple, rms: float) -> None:
    """Make Adam's record of parameter ``name``'s gradient rms at ``index`` read ``rms`` (after one step)."""
    param = dict(model.policy.named_parameters())[name]
    optimizer = model.actor.optimizer if name.startswith("actor.") else model.critic.optimizer
    beta2 = optimizer.param_groups[0]["betas"][1]
    optimizer.state[param]["exp_avg_sq"][index] = rms ** 2 * (1 - beta2)


def test_the_parameter_check_excuses_only_noise_sized_moves():
    """What the old check excused is reported now: a move where the reference gradient is exactly zero,
    a move larger than Adam can make of a noise-sized gradient, and more than one excused element of a
    small tensor (the cap is per tensor)."""
    stock, fast = pair("gru")
    before = params(stock)
    step(stock, 1), step(fast, 1)
    assert not parameter_mismatches(stock, fast, before)
    lr = stock.lr_schedule(1.0)
    bias, weight = "actor.mu.bias", "actor.mu.weight"

    def moved(name: str, index: tuple, by: float) -> list[str]:
        param = dict(fast.policy.named_parameters())[name]
        with th.no_grad():
            param[index] += by
        try:
            return parameter_mismatches(stock, fast, before)
        finally:
            with th.no_grad():
                param[index] -= by

    _set_rms(stock, weight, (0, 0), 0.0)  # an exactly zero reference gradient: nothing may move
    assert moved(weight, (0, 0), 0.01 * lr) == [f"{weight}: 1 elements differ, by up to {0.01 * lr:.2e} "
                                                f"(scale {float(params(stock)[weight].abs().max()):.2e}, lr {lr:g})"]
    for model in (stock, fast):  # gradients of 1e-11 (<< eps): Adam moves by about 1e-3 lr, not 0.5 lr
        _set_rms(model, weight, (0, 1), 1e-11)
    assert not moved(weight, (0, 1), 0.002 * lr) and moved(weight, (0, 1), 0.5 * lr)
    _set_rms(stock, bias, (0,), 1e-7), _set_rms(stock, bias, (1,), 1e-7)  # a 2-element tensor: one excused
    assert not moved(bias, (0,), 0.5 * lr)
    assert moved(bias, (slice(None),), 0.5 * lr) == [f"{bias}: 2 of 2 elements with a noise-sized gradient differ"]


def test_twin_q_matches_sb3_critic():
    stock, _ = pair("mlp")
    critic = stock.critic
    obs = th.as_tensor(stock.replay_buffer.observations[:32, 0])
    actions = th.rand(32, 2) * 2 - 1
    features = critic.extract_features(obs, critic.features_extractor)
    expected = th.cat(critic(obs, actions), dim=1)
    th.testing.assert_close(twin_q(critic, features, actions), expected, rtol=1e-5, atol=1e-6)
    th.testing.assert_close(twin_q(critic, features, actions, constant_critic=True), expected,
                            rtol=1e-5, atol=1e-6)


def test_fast_model_saves_loads_and_keeps_training(tmp_path):
    _, fast = pair("gru")
    fast.learn(20, reset_num_timesteps=False)  # real learn(): callbacks, logger, buffer
    fast.save(tmp_path / "m.zip")
    obs = fast.replay_buffer.observations[:5, 0]
    loaded = SAC.load(tmp_path / "m.zip", device="cpu")
    assert type(loaded) is SAC
    assert np.array_equal(loaded.predict(obs, deterministic=True)[0], fast.predict(obs, deterministic=True)[0])
    again = FastSAC.load(tmp_path / "m.zip", env=DummyAugmentedEnv(LAYOUT), device="cpu")
    assert again.actor.optimizer.param_groups[0]["fused"] is True
    assert again.actor.optimizer.state_dict()["state"].keys() == fast.actor.optimizer.state_dict()["state"].keys()
    again.learn(5, reset_num_timesteps=False)
    assert again.num_timesteps == fast.num_timesteps + 5


def test_trainer_names():
    assert sac_class("sb3") is SAC and sac_class("fast") is FastSAC and check_trainer("fast") == "fast"
    with pytest.raises(ValueError, match="allowed: sb3, fast"):
        check_trainer("jax")
    with pytest.raises(ValueError, match="allowed: critic_ensemble"):
        FastSAC("MlpPolicy", DummyAugmentedEnv(LAYOUT), fast_options={"warp": True})


def test_fast_trainer_keeps_sb3s_replay_buffer():
    # the paper preset's buffer stays what `bench memory` reports for SB3 (1.09 GB at 1M transitions)
    from stable_baselines3.common.buffers import ReplayBuffer

    from darom.bench.memory import buffer_bytes

    fast = FastSAC("MlpPolicy", DummyAugmentedEnv(LAYOUT), buffer_size=300, device="cpu")
    buf = fast.replay_buffer
    assert type(buf) is ReplayBuffer
    arrays = [buf.observations, buf.next_observations, buf.actions, buf.rewards, buf.dones, buf.timeouts]
    assert sum(a.nbytes for a in arrays) == buffer_bytes(300)
