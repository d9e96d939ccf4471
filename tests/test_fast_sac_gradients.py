"""The fast SAC trainer's gradients against SB3's own ``SAC.train``: before every optimizer step, per
tensor, within a relative tolerance (``sac_equivalence.GRAD_RTOL``), for every encoder and every option of
:class:`darom.agents.fast_sac.FastSAC`; and the mutations this must catch (the fused GRU's weight
gradients scaled by 1.5, its bias gradients halved) are caught."""
from __future__ import annotations

import pytest
import torch as th

from darom.agents import fused_gru
from darom.agents.encoders import ENCODERS
from darom.agents.fast_sac import FAST_OPTIONS
from sac_equivalence import gradient_errors, gradient_mismatches, pair, record_gradients, step


def _gradients(stock, fast, gradient_steps: int = 1) -> tuple[list, list]:
    """Both models' recorded gradients over ``gradient_steps`` equal steps."""
    ref, got = record_gradients(stock), record_gradients(fast)
    step(stock, gradient_steps), step(fast, gradient_steps)
    roles = [r for r, _ in ref]
    assert roles.count("critic") == roles.count("actor") == gradient_steps
    return ref, got


def _assert_same_gradients(stock, fast, gradient_steps: int = 1) -> None:
    assert not gradient_mismatches(*_gradients(stock, fast, gradient_steps))


# every encoder, own and shared features extractor (No Encoder is SB3's FlattenExtractor)
@pytest.mark.parametrize("share", [False, True])
@pytest.mark.parametrize("encoder", ENCODERS)
def test_fast_gradients_equal_sb3s_for_every_encoder(encoder, share):
    _assert_same_gradients(*pair(encoder, share=share))


# each option of FAST_OPTIONS switched from its default, on the encoders it concerns
OPTION_CASES = [(option, encoder) for option, default in FAST_OPTIONS.items() if option != "compile"
                for encoder in ({"fused_gru": ["gru"], "folded_attention": ["transformer"]}.get(option)
                                or ["none", "gru", "transformer"])]


@pytest.mark.parametrize("option, encoder", OPTION_CASES)
def test_each_option_switched_keeps_sb3s_gradients(option, encoder):
    value = not (FAST_OPTIONS[option] if FAST_OPTIONS[option] is not None else False)
    stock, fast = pair(encoder, fast_options={option: value})
    assert fast._option(option) is value
    _assert_same_gradients(stock, fast)


def test_compiled_networks_keep_sb3s_gradients():
    stock, fast = pair("gru", fast_options={"compile": True})
    _assert_same_gradients(stock, fast)


@pytest.mark.parametrize("encoder", ["mlp", "gru"])
def test_several_steps_a_sparser_target_update_and_two_envs_keep_sb3s_gradients(encoder):
    # gradient_steps > 1 (the gradients of later steps see the Polyak-updated targets), a target update
    # every second step, and a buffer filled by two envs (train() samples env indices too)
    stock, fast = pair(encoder, target_update_interval=2, n_envs=2)
    _assert_same_gradients(stock, fast, gradient_steps=3)


@pytest.mark.parametrize("ent_coef", ["auto_0.5", 0.05])
def test_entropy_coefficient_learned_or_fixed_keeps_sb3s_gradients(ent_coef):
    stock, fast = pair("gru", ent_coef=ent_coef)
    assert (fast.ent_coef_optimizer is None) == (ent_coef == 0.05)
    _assert_same_gradients(stock, fast, gradient_steps=2)


def test_state_dependent_exploration_keeps_sb3s_gradients():
    _assert_same_gradients(*pair("mlp", use_sde=True))


def test_an_sgd_optimizer_keeps_sb3s_gradients():
    _assert_same_gradients(*pair("gru", policy_extra={"optimizer_class": th.optim.SGD}), gradient_steps=2)


def _mutated_backward(scale_weights: float, scale_biases: float):
    """The fused GRU's backward with its weight (W_ih, W_hh) and bias (b_ih, b_hh) gradients scaled."""
    original = fused_gru._GRUPacked.backward

    def backward(ctx, grad_out):
        grads = list(original(ctx, grad_out))
        for i, factor in ((1, scale_weights), (2, scale_weights), (3, scale_biases), (4, scale_biases)):
            if grads[i] is not None:
                grads[i] = grads[i] * factor
        return tuple(grads)

    return staticmethod(backward)


@pytest.mark.parametrize("share", [False, True])
@pytest.mark.parametrize("mutation, tensors", [((1.5, 1.0), ("gru.weight_ih", "gru.weight_hh")),
                                                ((1.0, 0.5), ("gru.bias_ih", "gru.bias_hh"))])
def test_a_wrong_fused_gru_gradient_fails_the_check(monkeypatch, mutation, tensors, share):
    """The check can fail: weight gradients x1.5 (or bias gradients x0.5) in the fused GRU's backward are
    reported, on exactly the GRU tensors, though both pass the parameter check after Adam's first step
    (lr·sign(g))."""
    stock, fast = pair("gru", share=share)
    monkeypatch.setattr(fused_gru._GRUPacked, "backward", _mutated_backward(*mutation))
    ref, got = _gradients(stock, fast)
    errors = gradient_errors(ref, got)
    wrong = {name for (_, _, name), err in errors.items() if err > 0.1}
    assert wrong and all(name.endswith(tensors) for name in wrong), wrong
    roles = {role for (_, role, name), err in errors.items() if err > 0.1}
    assert roles == ({"actor"} if share else {"actor", "critic"})  # a shared GRU learns through the actor only
    assert any(name.endswith(tensors[0]) for name in wrong) and any(name.endswith(tensors[1]) for name in wrong)
    assert gradient_mismatches(ref, got)
    assert max(errors.values()) == pytest.approx(0.5, rel=1e-3)  # |1.5 - 1| and |0.5 - 1|
