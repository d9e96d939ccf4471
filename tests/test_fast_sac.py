"""The fast SAC trainer (darom.agents.fast_sac) against stock SB3 SAC: same losses and same
parameters after equal gradient steps from equal weights, batch and random draws,
for every encoder; fast-trained models are plain SB3 models."""
from __future__ import annotations

import numpy as np
import pytest
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.logger import configure

from darom import spec
from darom.bench.train import DummyAugmentedEnv
from darom.delay.layout import AugmentedLayout
from darom.agents.encoders import ENCODERS, policy_kwargs_for
from darom.agents.fast_sac import FAST_OPTIONS, FastSAC, check_trainer, sac_class, twin_q

LAYOUT = AugmentedLayout(spec.OBS_SHAPE, 2, 20, "full")
BATCH = 64
LOSSES = ("train/critic_loss", "train/actor_loss", "train/ent_coef", "train/ent_coef_loss")


def _pair(encoder: str, share: bool = False, fast_options: dict | None = None, policy_extra: dict | None = None,
          **sac_kwargs):
    """A stock SAC with a filled buffer and a FastSAC with the same weights and buffer."""
    th.set_num_threads(1)
    kwargs = dict(policy_kwargs={**policy_kwargs_for(encoder, LAYOUT), "share_features_extractor": share,
                                 **(policy_extra or {})},
                  batch_size=BATCH, learning_starts=150, buffer_size=500, seed=0, device="cpu",
                  learning_rate=3e-4, **sac_kwargs)
    stock = SAC("MlpPolicy", DummyAugmentedEnv(LAYOUT, seed=0), **kwargs)
    stock.learn(150)  # fills the replay buffer (ω_t from the real delay process); no update yet
    fast = FastSAC("MlpPolicy", DummyAugmentedEnv(LAYOUT, seed=0), fast_options=fast_options, **kwargs)
    fast.set_parameters(stock.get_parameters(), exact_match=True)
    fast.replay_buffer = stock.replay_buffer
    fast.set_logger(configure(None, [""]))
    return stock, fast


def _step(model: SAC, gradient_steps: int) -> dict[str, float]:
    th.manual_seed(123), np.random.seed(123)  # the same batch indices and the same actor draws
    model.train(gradient_steps, BATCH)
    return {k: model.logger.name_to_value[k] for k in LOSSES if k in model.logger.name_to_value}


def _params(model: SAC) -> dict[str, th.Tensor]:
    out = {k: v.detach().clone() for k, v in model.policy.state_dict().items()}
    if model.log_ent_coef is not None:
        out["log_ent_coef"] = model.log_ent_coef.detach().clone()
    return out


def _assert_same_step(stock: SAC, fast: SAC, gradient_steps: int = 1, lr_slack: float = 1e-3) -> None:
    before = _params(stock)
    assert all(th.equal(before[k], v) for k, v in _params(fast).items())
    stock_losses, fast_losses = _step(stock, gradient_steps), _step(fast, gradient_steps)
    assert set(stock_losses) == set(fast_losses) and "train/critic_loss" in stock_losses
    for key in stock_losses:
        assert fast_losses[key] == pytest.approx(stock_losses[key], rel=1e-5, abs=1e-7), key
    after_stock, after_fast = _params(stock), _params(fast)
    moved = [k for k in after_stock if not th.equal(after_stock[k], before[k])]
    assert any("actor" in k for k in moved) and any(k.startswith("critic.") for k in moved)
    assert any(k.startswith("critic_target.") for k in moved) and "log_ent_coef" in moved
    lr = stock.lr_schedule(1.0)
    cancelling = _cancelling_gradients(stock)
    n_excused = 0
    for key in after_stock:
        # 1e-5 of the tensor's scale, plus 1e-3 lr: Adam's step lr * g / (|g| + eps) turns float32
        # noise on a gradient that is zero in exact arithmetic (the attention's key bias: softmax
        # is shift-invariant) into steps of up to lr, whatever the summation order
        scale = float(after_stock[key].abs().max())
        diff = (after_fast[key] - after_stock[key]).abs()
        over = diff > 1e-5 * scale + lr_slack * lr
        if key in cancelling:  # there Adam's step is float32 noise over eps: bounded by lr per step
            excused = over & cancelling[key]
            n_excused += int(excused.sum())
            assert float(th.cat([diff[excused], diff.new_zeros(1)]).max()) <= 2 * lr * gradient_steps, key
            over &= ~excused
        assert not over.any(), (key, float(diff.max()), scale)
    assert n_excused <= sum(v.numel() for v in after_stock.values()) // 1000  # a few elements, not the model


def _cancelling_gradients(model: SAC, threshold: float = 1e-5) -> dict[str, th.Tensor]:
    """Per Adam-trained parameter, the elements whose gradient (root mean square over the steps
    taken) is under ``threshold`` (1000 x Adam's eps; typical gradients are about 6e-4): gradients
    that cancel to about zero, where lr * g / (|g| + eps) follows float32 noise (measured: one
    element of a GRU input weight at 1e-8, where the fused GRU sums its weight gradient over all
    steps in one product and the GRUCell loop step by step; the attention's key bias, zero in
    exact arithmetic, as noise of about 1e-6 that the folded attention sums in another order)."""
    out = {}
    optimizers = [o for o in (model.actor.optimizer, model.critic.optimizer) if isinstance(o, th.optim.Adam)]
    for name, param in model.policy.named_parameters(remove_duplicate=False):  # a shared extractor twice
        for optimizer in optimizers:
            state = optimizer.state.get(param, {})
            if "exp_avg_sq" in state:
                beta2 = optimizer.param_groups[0]["betas"][1]
                rms = (state["exp_avg_sq"] / (1 - beta2 ** float(state["step"]))).sqrt()
                out[name] = rms < threshold
    return out


@pytest.mark.parametrize("encoder", ENCODERS)
def test_one_fast_step_equals_one_sb3_step(encoder):
    _assert_same_step(*_pair(encoder))


@pytest.mark.parametrize("encoder", ["none", "gru"])
def test_equal_with_a_shared_features_extractor(encoder):
    _assert_same_step(*_pair(encoder, share=True))


def test_equal_over_several_steps_and_a_sparser_target_update():
    stock, fast = _pair("mlp", target_update_interval=2)
    _assert_same_step(stock, fast, gradient_steps=3)


@pytest.mark.parametrize("option", [o for o in FAST_OPTIONS if FAST_OPTIONS[o]])
def test_each_option_off_keeps_the_math(option):
    _assert_same_step(*_pair("gru", fast_options={option: False}))


@pytest.mark.parametrize("encoder", ["none", "gru"])
def test_critic_ensemble_keeps_the_math(encoder):
    # with SGD the update is lr * gradient, so this compares the gradients themselves; Adam's
    # first step lr * g / (|g| + eps) turns the ensemble's different float32 summation order into
    # visible differences wherever |g| is near eps (measured: 3e-5 of a weight's scale)
    sgd = {"optimizer_class": th.optim.SGD}
    stock, fast = _pair(encoder, fast_options={"critic_ensemble": True}, policy_extra=sgd)
    assert fast._option("critic_ensemble") and not FastSAC._option(stock, "critic_ensemble")
    _assert_same_step(stock, fast, lr_slack=0.0)


@pytest.mark.parametrize("share", [False, True])
def test_fused_gru_gives_sb3s_gradients(share):
    # with SGD the update is lr * gradient: the fused GRU kernel's hand-written backward against
    # autograd of SB3's GRUCell loop, without Adam's amplification of float32 noise near eps
    stock, fast = _pair("gru", share=share, policy_extra={"optimizer_class": th.optim.SGD})
    def kernels(model):
        return {m.gru_kernel for m in model.policy.modules() if hasattr(m, "gru_kernel")}

    assert kernels(fast) == {"fused"} and kernels(stock) == {"cell"}
    _assert_same_step(stock, fast, lr_slack=0.0)


def test_compiled_networks_keep_the_math():
    # torch.compile (off by default) of the actor's and critics' MLPs and the encoder's streams
    stock, fast = _pair("mlp", fast_options={"compile": True})
    compiled = [m for m in fast.policy.modules() if getattr(m, "_compiled_call_impl", None) is not None]
    assert fast.actor.latent_pi in compiled and fast.critic.features_extractor.fusion in compiled
    _assert_same_step(stock, fast)


def test_a_wrong_update_is_caught():
    stock, fast = _pair("none")
    fast.tau = stock.tau * 2  # a different target update must not pass as equal
    _step(stock, 2), _step(fast, 2)
    a, b = _params(stock), _params(fast)
    assert any(float((a[k] - b[k]).abs().max()) > 1e-5 * float(a[k].abs().max()) for k in a
               if k.startswith("critic_target."))


def test_twin_q_matches_sb3_critic():
    stock, _ = _pair("mlp")
    critic = stock.critic
    obs = th.as_tensor(stock.replay_buffer.observations[:32, 0])
    actions = th.rand(32, 2) * 2 - 1
    features = critic.extract_features(obs, critic.features_extractor)
    expected = th.cat(critic(obs, actions), dim=1)
    th.testing.assert_close(twin_q(critic, features, actions), expected, rtol=1e-5, atol=1e-6)
    th.testing.assert_close(twin_q(critic, features, actions, constant_critic=True), expected,
                            rtol=1e-5, atol=1e-6)


def test_fast_model_saves_loads_and_keeps_training(tmp_path):
    _, fast = _pair("gru")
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
