"""The check that the fast SAC trainer (darom.agents.fast_sac.FastSAC) does SB3's math, shared by
``tests/test_fast_sac.py`` and ``tests/test_fast_sac_gradients.py``.

Two models with equal weights and one replay buffer (:func:`pair`) take equal gradient steps on equal
batches and random draws (:func:`step`). Two comparisons, each reporting what differs (an empty list: equal):

- :func:`gradient_mismatches`: the gradient of every tensor just before each optimizer step (recorded by
  :func:`record_gradients`), per tensor ``||g_fast - g_sb3|| / ||g_sb3|| <= GRAD_RTOL``. This sees the size
  of a gradient, which the parameters after an Adam step cannot (Adam's first step is lr·sign(g));
- :func:`parameter_mismatches`: the parameters after the steps (the optimizer step and the Polyak update),
  elementwise, with a few excusable elements per tensor where Adam amplifies float32 noise.
"""
from __future__ import annotations

import numpy as np
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import DummyVecEnv

from darom import spec
from darom.agents.encoders import policy_kwargs_for
from darom.agents.fast_sac import FastSAC
from darom.bench.train import DummyAugmentedEnv
from darom.delay.layout import AugmentedLayout

LAYOUT = AugmentedLayout(spec.OBS_SHAPE, 2, 20, "full")
BATCH = 64
LOSSES = ("train/critic_loss", "train/actor_loss", "train/ent_coef", "train/ent_coef_loss")
# measured float32 noise of ||g_fast - g_sb3|| / ||g_sb3|| over every encoder and option of
# tests/test_fast_sac_gradients.py: at most 7.5e-7 (2-core CPU, one thread; 3 Adam steps, two envs); 1e-5
# leaves 13x margin, and is 5e4 times under what a 1.5x weight gradient or a halved bias gradient gives (0.5)
GRAD_RTOL = 1e-5
# an element whose reference gradient (root mean square over the steps, from Adam's second moment) is
# under this (1000 x Adam's eps; typical gradients are about 6e-4) follows float32 noise through Adam's
# lr * g / (|g| + eps); at most EXCUSED_PER_TENSOR of a tensor's elements (at least one in a thousand)
EXCUSE_RMS = 1e-5
EXCUSED_PER_TENSOR = 1e-3


def pair(encoder: str, share: bool = False, fast_options: dict | None = None, policy_extra: dict | None = None,
         n_envs: int = 1, **sac_kwargs) -> tuple[SAC, FastSAC]:
    """A stock SAC with a filled buffer and a FastSAC with the same weights and buffer.

    :param encoder: a name of ``darom.agents.encoders.ENCODERS``
    :param share: ``share_features_extractor`` of the policy
    :param fast_options: FastSAC's ``fast_options``
    :param policy_extra: more ``policy_kwargs`` (e.g. the optimizer class)
    :param n_envs: envs feeding the buffer (a ``DummyVecEnv`` when more than one)
    :param sac_kwargs: more keyword arguments of both SACs
    """
    th.set_num_threads(1)
    kwargs = dict(policy_kwargs={**policy_kwargs_for(encoder, LAYOUT), "share_features_extractor": share,
                                 **(policy_extra or {})},
                  batch_size=BATCH, learning_starts=150 * n_envs, buffer_size=500, seed=0, device="cpu",
                  learning_rate=3e-4, **sac_kwargs)

    def env(seed: int = 0):
        if n_envs == 1:
            return DummyAugmentedEnv(LAYOUT, seed=seed)
        return DummyVecEnv([lambda i=i: DummyAugmentedEnv(LAYOUT, seed=seed + i) for i in range(n_envs)])

    stock = SAC("MlpPolicy", env(), **kwargs)
    stock.learn(150 * n_envs)  # fills the replay buffer (ω_t from the real delay process); no update yet
    assert stock._n_updates == 0  # (an update would move log α, which set_parameters does not copy)
    fast = FastSAC("MlpPolicy", env(), fast_options=fast_options, **kwargs)
    fast.set_parameters(stock.get_parameters(), exact_match=True)
    fast.replay_buffer = stock.replay_buffer
    fast.set_logger(configure(None, [""]))
    return stock, fast


def step(model: SAC, gradient_steps: int) -> dict[str, float]:
    """``model.train(gradient_steps)`` from fixed seeds (the same batch indices and actor draws); its logged losses."""
    th.manual_seed(123), np.random.seed(123)
    model.train(gradient_steps, BATCH)
    return {k: model.logger.name_to_value[k] for k in LOSSES if k in model.logger.name_to_value}


def params(model: SAC) -> dict[str, th.Tensor]:
    """A copy of every parameter and buffer of the policy, and log α."""
    out = {k: v.detach().clone() for k, v in model.policy.state_dict().items()}
    if model.log_ent_coef is not None:
        out["log_ent_coef"] = model.log_ent_coef.detach().clone()
    return out


def optimizers(model: SAC) -> dict[str, th.optim.Optimizer]:
    """The model's optimizers by role (FastSAC swaps them for fused ones: read them after construction)."""
    out = {"actor": model.actor.optimizer, "critic": model.critic.optimizer}
    if model.ent_coef_optimizer is not None:
        out["ent_coef"] = model.ent_coef_optimizer
    return out


def record_gradients(model: SAC) -> list[tuple[str, dict[str, th.Tensor | None]]]:
    """From now on, before every optimizer step of ``model``, record (role, {tensor name: gradient}).

    :return: the list the records are appended to, in the order of the steps
    """
    names: dict[th.Tensor, str] = {}
    for name, param in model.policy.named_parameters(remove_duplicate=False):
        names.setdefault(param, name)  # a shared features extractor under the actor's name
    if model.log_ent_coef is not None:
        names[model.log_ent_coef] = "log_ent_coef"
    records: list[tuple[str, dict[str, th.Tensor | None]]] = []
    for role, optimizer in optimizers(model).items():
        def hook(opt, args, kwargs, role=role):
            records.append((role, {names[p]: None if p.grad is None else p.grad.detach().clone()
                                   for group in opt.param_groups for p in group["params"]}))
        optimizer.register_step_pre_hook(hook)
    return records


def gradient_errors(reference: list, got: list) -> dict[tuple[int, str, str], float]:
    """Per (optimizer step, role, tensor): ||g_got - g_ref|| / ||g_ref|| (0 where both are exactly zero,
    inf where only the reference is, or where one has no gradient)."""
    assert [r for r, _ in reference] == [r for r, _ in got], "different optimizer steps"
    errors = {}
    for i, ((role, ref), (_, new)) in enumerate(zip(reference, got)):
        assert ref.keys() == new.keys(), (role, set(ref) ^ set(new))
        for name in ref:
            r, g = ref[name], new[name]
            if r is None or g is None:
                errors[(i, role, name)] = 0.0 if r is g else float("inf")
                continue
            norm, diff = float(r.norm()), float((g - r).norm())
            errors[(i, role, name)] = diff / norm if norm > 0 else (0.0 if diff == 0 else float("inf"))
    return errors


def gradient_mismatches(reference: list, got: list, rtol: float = GRAD_RTOL) -> list[str]:
    """The tensors whose gradient before some optimizer step differs by more than ``rtol`` (relative, per tensor)."""
    return [f"step {i} {role} {name}: relative error {err:.2e} > {rtol:g}"
            for (i, role, name), err in gradient_errors(reference, got).items() if not err <= rtol]


def _rms(model: SAC) -> dict[str, th.Tensor]:
    """Per Adam-trained parameter, the root mean square of its gradients over the steps taken (Adam's
    bias-corrected second moment), and Adam's eps."""
    out = {}
    opts = [o for o in (model.actor.optimizer, model.critic.optimizer) if isinstance(o, th.optim.Adam)]
    for name, param in model.policy.named_parameters(remove_duplicate=False):  # a shared extractor twice
        for optimizer in opts:
            state = optimizer.state.get(param, {})
            if "exp_avg_sq" in state:
                beta2 = optimizer.param_groups[0]["betas"][1]
                out[name] = (state["exp_avg_sq"] / (1 - beta2 ** float(state["step"]))).sqrt()
    return out


def _structurally_zero(key: str, numel: int) -> slice | None:
    """The elements of a parameter whose gradient is zero in exact arithmetic: the attention's key bias
    (rows E..2E of ``in_proj_bias``; softmax is shift-invariant, q·(k + b_k) shifts every key's score alike),
    where float32 leaves noise of about 1e-11 that the folded attention sums in another order."""
    return slice(numel // 3, 2 * numel // 3) if key.endswith("self_attn.in_proj_bias") else None


def parameter_mismatches(reference: SAC, got: SAC, before: dict[str, th.Tensor], gradient_steps: int = 1,
                         lr_slack: float = 1e-3) -> list[str]:
    """The parameters (after ``gradient_steps`` equal steps from ``before``) of ``got`` that differ from
    ``reference``'s.

    An element is equal within 1e-5 of its tensor's scale plus ``lr_slack`` x lr. Beyond that it is excused
    only where Adam turns float32 noise into a step: its reference gradient's rms ρ is in (0, EXCUSE_RMS)
    (an exactly zero reference gradient moves nothing in SB3, so any move is a bug), the difference is at
    most what Adam's lr·g/(|g| + eps) can make of gradients of that size (2·lr·steps·min(1, 2ρ'/(ρ' + eps)),
    ρ' the larger of both models' ρ), and at most a thousandth of the tensor's elements (at least one) are
    excused, or those of a structurally zero slice (:func:`_structurally_zero`). Measured: one element of
    a GRU input weight (ρ = 1.6e-8, 0.011 lr apart), three of a 65536-element actor weight (ρ about 1e-9),
    9 of the 32 key-bias elements (ρ about 1e-11, 0.002 lr apart). Gradient size itself is checked by
    :func:`gradient_mismatches`.
    """
    lr = reference.lr_schedule(1.0)
    rms, rms_got = _rms(reference), _rms(got)
    after_ref, after_got = params(reference), params(got)
    out = []
    for key in after_ref:
        scale = float(after_ref[key].abs().max())
        diff = (after_got[key] - after_ref[key]).abs()
        over = diff > 1e-5 * scale + lr_slack * lr
        if key in rms and over.any():
            eps = 1e-8
            rho = th.maximum(rms[key], rms_got[key])
            adam_bound = 2 * lr * gradient_steps * th.clamp(2 * rho / (rho + eps), max=1.0)
            excused = over & (rms[key] > 0) & (rms[key] < EXCUSE_RMS) & (diff <= adam_bound)
            free = _structurally_zero(key, diff.numel())
            n_capped = int(excused.sum()) - (int(excused.flatten()[free].sum()) if free is not None else 0)
            if n_capped > max(1, int(EXCUSED_PER_TENSOR * diff.numel())):
                out.append(f"{key}: {n_capped} of {diff.numel()} elements with a noise-sized gradient differ")
            over &= ~excused
        if over.any():
            out.append(f"{key}: {int(over.sum())} elements differ, by up to {float(diff[over].max()):.2e} "
                       f"(scale {scale:.2e}, lr {lr:g})")
    moved = [k for k in after_ref if not th.equal(after_ref[k], before[k])]
    if not (any("actor" in k for k in moved) and any(k.startswith("critic.") for k in moved)
            and any(k.startswith("critic_target.") for k in moved)
            and ("log_ent_coef" in moved or "log_ent_coef" not in after_ref)):
        out.append(f"the reference moved only {moved}")
    return out
