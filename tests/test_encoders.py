"""Delay-Aware Encoders (darom.agents.encoders): shapes per view, gradients, GRU order,
Transformer masking, SB3 SAC training and save/load, bad input."""
from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.torch_layers import FlattenExtractor
from torch import nn

from darom import spec
from darom.delay import RandomDelayWrapper
from darom.delay.layout import VIEWS, AugmentedLayout
from darom.agents.encoders import (ENCODERS, GRUEncoder, MLPEncoder, TransformerEncoder,
                            policy_kwargs_for)
from darom.agents.fast_sac import TRAINERS, sac_class
from fakes import FakeMergeEnv

K = 20
LEARNED = ("mlp", "gru", "transformer")
FEATURES = {"mlp": 256, "gru": 256, "transformer": 128}


def layout(view: str = "full") -> AugmentedLayout:
    return AugmentedLayout(spec.OBS_SHAPE, 2, K, view)


def space(lay: AugmentedLayout) -> gym.spaces.Box:
    return gym.spaces.Box(-np.inf, np.inf, (lay.size,), dtype=np.float32)


def batch(lay: AugmentedLayout, n: int = 16, seed: int = 0) -> th.Tensor:
    """Plausible x_t: n_vehicles real rows then padding, u_t zero for i >= ω_t."""
    g = th.Generator().manual_seed(seed)
    o = th.randn(n, *spec.OBS_SHAPE, generator=g)
    n_veh = th.randint(0, spec.N_NEIGHBOURS + 1, (n,), generator=g)
    o[th.arange(spec.N_ROWS)[None, :] > n_veh[:, None]] = 0.0
    omega = th.randint(0, K + 1, (n,), generator=g)
    omega[0], omega[1] = 0, K  # empty and full buffers
    u = th.randn(n, K, 2, generator=g)
    u[th.arange(K)[None, :] >= omega[:, None]] = 0.0
    u[2, 0] = 0.0  # a real zero action inside the live part
    parts = [o.flatten(1)]
    if lay.has_actions:
        parts.append(u.flatten(1))
    if lay.has_delay:
        parts.append(omega[:, None].float())
    return th.cat(parts, dim=1)


def make(encoder: str, view: str = "full") -> nn.Module:
    lay = layout(view)
    return ENCODERS[encoder](space(lay), **policy_kwargs_for(encoder, lay).get("features_extractor_kwargs", {}))


@pytest.mark.parametrize("view", VIEWS)
@pytest.mark.parametrize("encoder", ENCODERS)
def test_features_dim_matches_output(encoder: str, view: str) -> None:
    enc = make(encoder, view)
    x = batch(layout(view), n=5)
    y = enc(x)
    assert y.shape == (5, enc.features_dim) and th.isfinite(y).all()
    if encoder != "none":
        assert enc.features_dim == FEATURES[encoder] and enc.layout.view == view
    else:
        assert enc.features_dim == layout(view).size


@pytest.mark.parametrize("encoder", LEARNED)
def test_no_buffer_when_max_delay_is_zero(encoder: str) -> None:
    lay = AugmentedLayout(spec.OBS_SHAPE, 2, 0, "full")  # Ω_max = 0: x_t = (o_t, ω_t)
    enc = ENCODERS[encoder](space(lay), max_delay=0)
    assert lay.size == 94 and enc(th.randn(3, 94)).shape == (3, FEATURES[encoder])


def test_streams_follow_the_view() -> None:
    width = {v: make("mlp", v).fusion[0].in_features for v in VIEWS}
    assert width == {"full": 64 + 2 * K + 1, "delayed_only": 64, "delay": 65, "actions": 64 + 2 * K,
                     "linear_predictor": 64}
    gru = {v: make("gru", v) for v in VIEWS}
    assert [v for v in VIEWS if gru[v].gru is not None] == ["full", "actions"]
    assert gru["full"].fusion[0].in_features == 64 + 64 + 1 and gru["delay"].fusion[0].in_features == 65
    tr = make("transformer", "delay")
    assert tr.action_proj is None and tr.delay_proj is not None and tr.out[0].in_features == 64
    assert make("transformer", "full").out[0].in_features == 96


@pytest.mark.parametrize("encoder", LEARNED)
def test_gradients_reach_every_parameter_and_input(encoder: str) -> None:
    th.manual_seed(0)
    enc = make(encoder)
    x = batch(layout(), n=8).requires_grad_(True)
    (enc(x) ** 2).sum().backward()
    for name, p in enc.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name
    lay = layout()
    g = x.grad[1]  # full buffer, ω = K
    assert g[lay.obs_slice][:3].abs().sum() > 0  # ego row
    assert g[lay.actions_slice].abs().sum() > 0 and g[lay.delay_slice].abs().sum() > 0


def _reference_gru(cell: nn.GRUCell) -> nn.GRU:
    ref = nn.GRU(2, 64, num_layers=1, batch_first=True)
    with th.no_grad():
        for a, b in (("weight_ih_l0", "weight_ih"), ("weight_hh_l0", "weight_hh"),
                     ("bias_ih_l0", "bias_ih"), ("bias_hh_l0", "bias_hh")):
            getattr(ref, a).copy_(getattr(cell, b))
    return ref


def test_gru_runs_oldest_to_newest() -> None:
    """The summary is nn.GRU's final state over a_(t-K), ..., a_(t-1), i.e. over u_t flipped."""
    th.manual_seed(1)
    enc = make("gru")
    _, u, _ = enc.layout.split(batch(layout(), n=64, seed=1))
    ref = _reference_gru(enc.gru)
    got = enc.action_summary(u)
    expected = ref(th.flip(u, dims=(1,)))[1][-1]
    assert th.allclose(got, expected, atol=1e-5)
    newest_first = ref(u)[1][-1]  # the other order gives something else
    assert not th.allclose(got[1:], newest_first[1:], atol=1e-3)
    # the newest action a_(t-1) = u[0] changes the summary more than the oldest one (GRU forgets)
    full = u[1:2].clone()
    d_new, d_old = full.clone(), full.clone()
    d_new[0, 0] += 1.0
    d_old[0, -1] += 1.0
    base = enc.action_summary(full)
    assert (enc.action_summary(d_new) - base).norm() > (enc.action_summary(d_old) - base).norm()


def test_gru_zero_skip_is_exact_for_any_zero_pattern() -> None:
    """Skipping the all-zero oldest part needs only exact zeros, not ω_t."""
    th.manual_seed(2)
    enc = make("gru")
    ref = _reference_gru(enc.gru)
    u = th.randn(40, K, 2)
    u[::3] = 0.0
    u[1::4, 5:] = 0.0
    u[2::5, :7] = 0.0  # zeros among the newest, non-zero oldest
    u[3, 2, 1] = 0.0
    assert th.allclose(enc.action_summary(u), ref(th.flip(u, dims=(1,)))[1][-1], atol=1e-5)


@pytest.mark.parametrize("kernel", ["cell", "fused"])
def test_gru_kernels_match_nn_gru_for_any_zero_pattern(kernel: str) -> None:
    """Both kernels of action_summary equal nn.GRU over u_t flipped (values and weight gradients)."""
    th.manual_seed(2)
    enc = make("gru")
    enc.gru_kernel = kernel
    ref = _reference_gru(enc.gru)
    u = th.randn(40, K, 2)
    u[::3] = 0.0
    u[1::4, 5:] = 0.0
    u[2::5, :7] = 0.0
    u[4] = 0.0
    u[5, :-1] = 0.0  # only the oldest action live
    weight = th.randn(40, 64)
    got = enc.action_summary(u)
    (got * weight).sum().backward()
    expected = ref(th.flip(u, dims=(1,)))[1][-1]
    (expected * weight).sum().backward()
    th.testing.assert_close(got, expected, rtol=1e-5, atol=1e-5)
    for a, b in (("weight_ih_l0", "weight_ih"), ("weight_hh_l0", "weight_hh"), ("bias_ih_l0", "bias_ih"),
                 ("bias_hh_l0", "bias_hh")):
        th.testing.assert_close(getattr(enc.gru, b).grad, getattr(ref, a).grad, rtol=1e-4, atol=1e-5)


def test_fused_gru_forward_is_bit_identical_and_its_backward_is_autograds() -> None:
    """The fused kernel's states equal the GRUCell loop's bit for bit; in float64 its hand-written
    backward equals autograd of the GRUCell loop (weights and inputs) to 1e-10."""
    th.manual_seed(4)
    enc = make("gru")
    x = batch(layout(), n=64, seed=3)
    _, u, _ = enc.layout.split(x)
    enc.gru_kernel = "cell"
    reference = enc.action_summary(u)
    enc.gru_kernel = "fused"
    assert th.equal(enc.action_summary(u), reference)
    enc = enc.double()
    u = u.double().requires_grad_(True)
    weight = th.randn(64, 64, dtype=th.float64)
    grads = {}
    for kernel in ("cell", "fused"):
        enc.gru_kernel = kernel
        enc.zero_grad()
        u.grad = None
        (enc.action_summary(u) * weight).sum().backward()
        grads[kernel] = [p.grad.clone() for p in enc.gru.parameters()] + [u.grad.clone()]
    for a, b in zip(grads["cell"], grads["fused"]):
        th.testing.assert_close(b, a, rtol=1e-10, atol=1e-12)
    assert grads["fused"][-1].abs().sum() > 0


def test_gru_packed_gradcheck_and_bad_rows() -> None:
    from darom.agents.fused_gru import gru_packed

    th.manual_seed(5)
    n_rows = (1, 1, 3, 3, 6)  # rows join at steps 2 and 4
    args = [th.randn(sum(n_rows), 2), th.randn(12, 2), th.randn(12, 4) * 0.5, th.randn(12), th.randn(12)]
    args = [a.double().requires_grad_(True) for a in args]
    assert th.autograd.gradcheck(lambda *a: gru_packed(*a, n_rows), args)
    with th.no_grad():
        assert gru_packed(*args, n_rows).shape == (6, 4)
    with pytest.raises(ValueError, match="non-decreasing"):
        gru_packed(*args, (1, 3, 2, 3, 5))
    with pytest.raises(ValueError, match="rows"):
        gru_packed(*args, (1, 1, 3, 3, 5))


@pytest.mark.parametrize("kernel", ["keys", "folded"])
def test_transformer_ego_token_and_padding_mask(kernel: str) -> None:
    th.manual_seed(3)
    enc = make("transformer")
    enc.attention_kernel = kernel
    o, _, _ = enc.layout.split(batch(layout(), n=32, seed=3))
    tokens = th.cat([enc.ego_proj(o[:, :1]), enc.entity_proj(o[:, 1:])], dim=1)
    padding = (o == 0).all(-1)
    padding[:, 0] = False
    full_layer = enc.attention(tokens, src_key_padding_mask=padding)[:, 0]
    assert th.allclose(enc.ego_summary(o), full_layer, atol=1e-5)  # ego-query shortcut is exact
    # padding rows are ignored: dropping them gives the same summary
    one = o[4:5].clone()
    one[0, 1:4] = th.tensor([[10.0, 0.0, 1.0], [-12.0, 3.2, 0.5], [20.0, -3.2, -2.0]])
    one[0, 4:] = 0.0
    assert th.allclose(enc.ego_summary(one), enc.ego_summary(one[:, :4]), atol=1e-5)
    # no positional encoding: the order of the neighbour rows does not matter
    perm = th.cat([th.tensor([0]), 1 + th.randperm(spec.N_NEIGHBOURS)])
    assert th.allclose(enc.ego_summary(o), enc.ego_summary(o[:, perm]), atol=1e-5)
    # ...but the neighbours do
    moved = o.clone()
    moved[:, 1:] = th.where(moved[:, 1:] != 0, moved[:, 1:] + 1.0, moved[:, 1:])
    has_vehicle = ~padding[:, 1:].all(1)
    assert not th.allclose(enc.ego_summary(o)[has_vehicle], enc.ego_summary(moved)[has_vehicle], atol=1e-4)


def test_folded_attention_gives_the_same_gradients() -> None:
    """The folded ego attention against the row-wise keys and values: outputs and every gradient."""
    th.manual_seed(6)
    enc = make("transformer").double()
    x = batch(layout(), n=32, seed=6).double()
    weight = th.randn(32, 128, dtype=th.float64)
    grads = {}
    for kernel in ("keys", "folded"):
        enc.attention_kernel = kernel
        enc.zero_grad()
        y = enc(x)
        (y * weight).sum().backward()
        grads[kernel] = [y.detach()] + [p.grad.clone() for p in enc.parameters()]
    for a, b in zip(grads["keys"], grads["folded"]):
        th.testing.assert_close(b, a, rtol=1e-10, atol=1e-12)


def delayed_env(view: str = "full", seed: int = 0) -> gym.Env:
    env = RandomDelayWrapper(FakeMergeEnv(n_vehicles=4, max_steps=40), "uniform", K, view)
    env.reset(seed=seed)
    return env


@pytest.mark.slow
@pytest.mark.parametrize("trainer", TRAINERS)
@pytest.mark.parametrize("encoder", ENCODERS)
def test_sac_trains_saves_and_loads(encoder: str, trainer: str, tmp_path) -> None:
    th.set_num_threads(1)
    env = delayed_env()
    kwargs = policy_kwargs_for(encoder, layout())
    model = sac_class(trainer)("MlpPolicy", env, batch_size=32, learning_starts=50, buffer_size=1000, seed=0,
                device="cpu", policy_kwargs=kwargs)
    cls = FlattenExtractor if encoder == "none" else ENCODERS[encoder]
    assert type(model.actor.features_extractor) is cls and type(model.critic.features_extractor) is cls
    before = [p.detach().clone() for p in model.actor.features_extractor.parameters()]
    model.learn(250)
    after = list(model.actor.features_extractor.parameters())
    if encoder != "none":
        assert any(not th.equal(b, a) for b, a in zip(before, after))  # the extractor learned
    x, _ = env.reset(seed=1)
    obs = [x]
    for i in range(5):
        obs.append(env.step(np.array([i - 2.0, 1.0], dtype=np.float32))[0])
    obs = np.stack(obs)
    action, _ = model.predict(obs, deterministic=True)
    model.save(tmp_path / "m.zip")
    loaded = SAC.load(tmp_path / "m.zip", device="cpu")
    assert type(loaded.actor.features_extractor) is cls
    assert np.array_equal(loaded.predict(obs, deterministic=True)[0], action)


@pytest.mark.parametrize("view", VIEWS)
def test_ablation_views_build_with_their_encoder(view: str) -> None:
    env = delayed_env(view)
    encoder = "gru"  # the ablation table's encoder (darom.agents.methods)
    lay = AugmentedLayout(spec.OBS_SHAPE, 2, K, view)
    assert env.observation_space.shape == (lay.size,)
    model = SAC("MlpPolicy", env, batch_size=8, learning_starts=0, buffer_size=100, seed=0, device="cpu",
                policy_kwargs=policy_kwargs_for(encoder, lay))
    ext = model.actor.features_extractor
    assert isinstance(ext, GRUEncoder) and ext.layout == lay
    assert (ext.gru is not None) == lay.has_actions
    model.learn(10)


def test_policy_kwargs() -> None:
    assert policy_kwargs_for("none", layout()) == {}
    kw = policy_kwargs_for("transformer", layout("delay"))
    assert kw["features_extractor_class"] is TransformerEncoder
    round_trip = json.loads(json.dumps(kw["features_extractor_kwargs"]))  # obs_shape becomes a list
    assert round_trip == {"view": "delay", "max_delay": K, "obs_shape": [31, 3], "action_dim": 2}
    enc = TransformerEncoder(space(layout("delay")), **round_trip)
    assert enc.layout == layout("delay")
    with pytest.raises(ValueError, match="allowed encoders: mlp, gru, transformer, none"):
        policy_kwargs_for("lstm", layout())


def test_bad_input() -> None:
    lay = layout()
    with pytest.raises(ValueError, match=r"expected a flat Box of shape \(134,\)"):
        MLPEncoder(gym.spaces.Box(-1, 1, (135,), dtype=np.float32))  # the release's K + 1 buffer
    with pytest.raises(ValueError, match=r"\(93,\)"):
        GRUEncoder(space(lay), view="delayed_only")  # view does not match the space
    with pytest.raises(ValueError, match="allowed views"):
        MLPEncoder(space(lay), view="everything")
    with pytest.raises(ValueError, match="max_delay"):
        GRUEncoder(space(lay), max_delay=-1)
    with pytest.raises(ValueError, match="obs_shape"):
        TransformerEncoder(gym.spaces.Box(-1, 1, (93 + 41,), dtype=np.float32), obs_shape=(93,))
    enc = MLPEncoder(space(lay))
    with pytest.raises(ValueError, match="size 134"):
        enc(th.zeros(2, 133))
