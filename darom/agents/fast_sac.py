"""A faster ``train()`` for Stable-Baselines3 SAC with the same math (``sac.trainer = "fast"``).

:class:`FastSAC` is a subclass of SB3's :class:`~stable_baselines3.SAC` that
overrides only :meth:`FastSAC.train`: models stay SB3 ``.zip`` files that
``SAC.load`` reads, and ``learn()``, callbacks, the logger, the replay buffer
and the progress bar are SB3's own. One gradient step does what SB3 2.9's
``SAC.train`` does, in the same order (actor sample on s, entropy-coefficient
update, target y from s' under no gradient, critic step, actor step on the
updated critic, Polyak update of the targets every ``target_update_interval``
gradient steps) with the same random draws, so from equal weights and an
equal batch it gives the same losses and parameters up to float32 rounding
(``tests/test_fast_sac.py``; the gradients of every tensor before each optimizer step:
``tests/test_fast_sac_gradients.py``). What it does differently, each measured by
``python -m darom bench train``:

- **twin critics as one ensemble** (on a GPU; on the CPU it measured no faster):
  both Q networks (and both target Q networks) of SB3's ``ContinuousCritic``
  run as one batched matmul per layer (first layer: the two weight matrices
  side by side; deeper layers: ``bmm``);
- **critic features for the actor loss without gradient**: SB3 runs the
  critic's features extractor on s with gradient for the actor loss and
  throws the critic's gradients away (``critic.optimizer.zero_grad()`` comes
  before they are ever used). Here the critic's features, and the critic's
  weights, enter the actor loss as constants; the actor's gradient (through
  Q(s, ã) with respect to ã) is exactly the same and the critic's wasted
  backward (through its GRU or Transformer) is gone. The first layer splits
  into W_f·features (no gradient) + W_a·ã, so only a (B, 2) input gradient is
  formed;
- **one fused target update**: ``torch._foreach_mul_`` + ``torch._foreach_add_``
  (bit-identical to SB3's ``polyak_update`` loop of ``mul_`` + ``add``);
- the next-state actor pass runs without gradient, as it already does in SB3;
- **no host sync per gradient step**: losses and the entropy coefficient stay
  on the device and are read back once per ``train()`` call, as one tensor;
- **fused Adam** (``fused=True`` where torch supports it for the device): one
  kernel per parameter instead of a Python loop of element-wise ops;
- ``torch.compile`` (option ``compile``, off by default) of the networks whose
  shapes never change: the actor's and critics' MLPs and the encoders'
  observation and fusion streams (the GRU's zero-skipping loop and the
  Transformer's masking depend on the data, so they stay eager). On the
  2-core CPU it gained nothing: 0.88-1.05x of the fast trainer without it
  (``python -m darom bench train --steps 90 --ablate``, under load), 0.93-1.0x
  in a direct timing of ``train()`` (``docs/measurements/compile_train_step.py``);
  on a GPU it is unmeasured.

- **the encoders' fast kernels** (options ``fused_gru`` and ``folded_attention``, issue 24): the GRU
  encoder's zero-skipping GRU as one autograd Function with a hand-written backward
  (:mod:`darom.agents.fused_gru`; bit-identical states, so also in ``learn()``'s action choice), and, inside
  :meth:`FastSAC.train` only, the Transformer's ego attention with the query folded into the key and
  value projections (equal up to rounding; actions chosen in ``learn()`` keep the row-wise form, so a
  saved model acts bit-identically when SB3 loads it). Measured in
  ``docs/measurements/sac_update_limit.md``: 1.22x (GRU) at batch 128, 1.62x (Transformer) at 512.

The encoders' own kernels (zero-skipping GRU, ego-query attention) live in
:mod:`darom.agents.encoders`.
"""
from __future__ import annotations

from typing import Any

import torch as th
from darom.validation import check_choice
from stable_baselines3 import SAC
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.utils import polyak_update
from torch import nn
from torch.nn import functional as F

TRAINERS: tuple[str, ...] = ("sb3", "fast")


def check_trainer(trainer: Any) -> str:
    """Return ``trainer`` or raise ``ValueError`` naming the allowed ones.

    :param trainer: ``"sb3"`` (SB3's own ``SAC.train``) or ``"fast"`` (:class:`FastSAC`)
    """
    check_choice("sac.trainer", trainer, tuple(TRAINERS))
    return trainer


def check_device(device: Any, allow_auto: bool = True) -> str:
    """Return a torch device name, or raise ``ValueError`` for an unknown one or for
    ``cuda`` where torch sees no GPU (before anything is built or written).

    :param device: ``"cpu"``, ``"cuda"``, ``"cuda:N"`` or (with ``allow_auto``) ``"auto"``
    :param allow_auto: accept ``"auto"`` (a GPU when there is one)
    """
    allowed = ("auto", "cpu", "cuda") if allow_auto else ("cpu", "cuda")
    text = str(device)
    if text not in allowed and not (text.startswith("cuda:") and text[5:].isdigit()):
        raise ValueError(f"unknown device {device!r}; allowed: {', '.join(allowed)} or cuda:N")
    if text.startswith("cuda") and not th.cuda.is_available():
        raise ValueError(f"device {text!r}: torch sees no CUDA GPU on this machine; use cpu")
    return text


def sac_class(trainer: str) -> type[SAC]:
    """The SB3 algorithm class of a trainer name (``"sb3"`` -> SAC, ``"fast"`` -> FastSAC)."""
    return FastSAC if check_trainer(trainer) == "fast" else SAC


def _layers(critic: ContinuousCritic) -> list[tuple[nn.Module, ...]] | None:
    """Layer i of every Q network, when all are Linear/activation stacks of one shape (else None)."""
    nets = [list(q) for q in critic.q_networks]
    if len({len(n) for n in nets}) != 1:
        return None
    layers = list(zip(*nets))
    for mods in layers:
        if isinstance(mods[0], nn.Linear):
            if not all(isinstance(m, nn.Linear) and m.weight.shape == mods[0].weight.shape
                       and m.bias is not None for m in mods):
                return None
        elif not all(type(m) is type(mods[0]) and not list(m.parameters()) for m in mods):
            return None
    return layers if isinstance(layers[0][0], nn.Linear) else None


def twin_q(critic: ContinuousCritic, features: th.Tensor, actions: th.Tensor,
           constant_critic: bool = False) -> th.Tensor:
    """Q_1..Q_n(s, a) of all of ``critic``'s Q networks as one ensemble.

    Same values as ``th.cat(critic(obs, actions), dim=1)`` given the critic's
    features of s.

    :param critic: SB3 ``ContinuousCritic`` (its ``q_networks``)
    :param features: the critic's features of s, shape (B, F)
    :param actions: a, shape (B, action_dim)
    :param constant_critic: treat the critic's weights (and ``features``) as
        constants: gradients reach ``actions`` only (the actor loss)
    :return: shape (B, n_critics)
    """
    layers = _layers(critic)
    if layers is None:  # an unusual net_arch: SB3's own loop
        return th.cat([q(th.cat([features, actions], dim=1)) for q in critic.q_networks], dim=1)
    n = len(critic.q_networks)
    first = layers[0]
    w = th.cat([m.weight for m in first])  # (n * h, F + A): the n first layers side by side
    b = th.cat([m.bias for m in first])
    if constant_critic:
        n_feat = features.shape[1]
        with th.no_grad():
            w = w.detach()
            x = F.linear(features, w[:, :n_feat], b.detach())
        x = x + F.linear(actions, w[:, n_feat:])
    else:
        x = F.linear(th.cat([features, actions], dim=1), w, b)
    x = x.view(x.shape[0], n, -1).transpose(0, 1)  # (n, B, h)
    for mods in layers[1:]:
        if isinstance(mods[0], nn.Linear):
            w = th.stack([m.weight for m in mods])  # (n, out, in)
            b = th.stack([m.bias for m in mods]).unsqueeze(1)  # (n, 1, out)
            if constant_critic:
                w, b = w.detach(), b.detach()
            x = th.baddbmm(b, x, w.transpose(1, 2))
        else:
            x = mods[0](x)
    return x.squeeze(-1).transpose(0, 1)  # (B, n)


def _fused_adam(optimizer: th.optim.Optimizer) -> th.optim.Optimizer:
    """The same Adam (hyper-parameters and state kept) with ``fused=True``; ``optimizer``
    itself when it is no Adam or torch has no fused Adam for its device."""
    if type(optimizer) is not th.optim.Adam:
        return optimizer
    if not optimizer.defaults.get("fused"):
        groups = [{k: v for k, v in g.items() if k not in ("fused", "foreach")} for g in optimizer.param_groups]
        try:
            fused = th.optim.Adam(groups, fused=True)
        except (RuntimeError, ValueError):
            return optimizer
        fused.load_state_dict(optimizer.state_dict())
        optimizer = fused
    for group in optimizer.param_groups:  # load_state_dict() brings back the saved flags
        group["fused"], group["foreach"] = True, None
    return optimizer


FAST_OPTIONS: dict[str, bool | None] = {
    "critic_ensemble": None,  # twin critics as one batched matmul per layer; None: on a GPU only
    "constant_critic_in_actor_loss": True,  # critic features and weights without gradient in the actor loss
    "fused_adam": True,  # Adam(fused=True)
    "foreach_polyak": True,  # one _foreach Polyak update (off: SB3's polyak_update loop)
    "one_sync": True,  # losses read back once per train() call (off: .item() per gradient step, as SB3)
    "compile": False,  # torch.compile of the fixed-shape networks (measured no faster on the CPU: off)
    "fused_gru": True,  # the GRU encoder's packed kernel with a hand-written backward (off: the GRUCell loop)
    "folded_attention": True,  # the Transformer's ego query folded into the key/value projections
}


class FastSAC(SAC):
    """SB3 SAC whose :meth:`train` is faster with the same math (module docstring).

    Constructor and ``load`` as :class:`stable_baselines3.SAC`, plus:

    :param fast_options: switch single ideas on or off (keys of :data:`FAST_OPTIONS`),
        e.g. ``{"fused_adam": False}``, to measure each one
        (``python -m darom bench train --ablate``). Measured on the 2-core
        CPU the critic ensemble was no faster (slower with the Transformer:
        stacking the weights copies them each call and ``bmm`` ran no faster
        than two ``addmm``), so by default it is on only on a GPU, where it
        saves kernel launches

    A model saved by it is a plain SB3 SAC model.
    """

    def __init__(self, *args: Any, fast_options: dict[str, bool] | None = None, **kwargs: Any) -> None:
        unknown = set(fast_options or {}) - set(FAST_OPTIONS)
        if unknown:
            raise ValueError(f"unknown fast_options {sorted(unknown)}; allowed: {', '.join(FAST_OPTIONS)}")
        self.fast_options = {**FAST_OPTIONS, **(fast_options or {})}
        super().__init__(*args, **kwargs)

    def _setup_model(self) -> None:
        super()._setup_model()
        self._fuse_optimizers()
        self._set_kernels()
        if self._option("compile"):
            self._compile()

    def _set_kernels(self, training: bool = False) -> None:
        """The encoders' fast kernels where their options are on: the fused GRU
        (:mod:`darom.agents.fused_gru`, bit-identical states, so always) and, inside :meth:`train`
        only, the Transformer's folded ego attention
        (:meth:`darom.agents.encoders.TransformerEncoder.ego_summary`, equal up to rounding): actions
        chosen in ``learn()`` stay bit-identical to those of the saved model loaded by SB3.

        :param training: inside :meth:`train`
        """
        for module in self.policy.modules():
            if hasattr(module, "gru_kernel"):
                module.gru_kernel = "fused" if self._option("fused_gru") else "cell"
            if hasattr(module, "attention_kernel"):
                module.attention_kernel = "folded" if training and self._option("folded_attention") else "keys"

    def _compile(self) -> None:
        """``torch.compile`` every fixed-shape network in place (``nn.Module.compile``): the
        actor's latent MLP and heads, each Q network, and an encoder's ``obs_net`` and ``fusion``."""
        modules = [m for m in (self.actor.latent_pi, self.actor.mu, self.actor.log_std) if isinstance(m, nn.Module)]
        for critic in (self.critic, self.critic_target):
            modules += list(critic.q_networks)
        for policy in (self.actor, self.critic, self.critic_target):
            modules += [getattr(policy.features_extractor, name) for name in ("obs_net", "fusion")
                        if isinstance(getattr(policy.features_extractor, name, None), nn.Module)]
        for module in dict.fromkeys(modules):  # a shared extractor once
            module.compile(dynamic=False)

    def _option(self, name: str) -> bool:
        """Whether an idea of :data:`FAST_OPTIONS` is on (``None``: on a GPU only)."""
        value = getattr(self, "fast_options", FAST_OPTIONS).get(name, FAST_OPTIONS[name])
        return self.device.type == "cuda" if value is None else bool(value)

    def _q(self, critic: ContinuousCritic, features: th.Tensor, actions: th.Tensor,
           constant_critic: bool = False) -> th.Tensor:
        """Q values (B, n_critics): :func:`twin_q`, or SB3's per-network loop without the ensemble."""
        if self._option("critic_ensemble"):
            return twin_q(critic, features, actions, constant_critic)
        if not constant_critic:
            return th.cat([q(th.cat([features, actions], dim=1)) for q in critic.q_networks], dim=1)
        params = [p for q in critic.q_networks for p in q.parameters() if p.requires_grad]
        for p in params:  # weights as constants: the graph records no weight gradients
            p.requires_grad_(False)
        try:
            return th.cat([q(th.cat([features.detach(), actions], dim=1)) for q in critic.q_networks], dim=1)
        finally:
            for p in params:
                p.requires_grad_(True)

    def _fuse_optimizers(self) -> None:
        if not self._option("fused_adam"):
            self._polyak_pairs = (list(self.critic.parameters()), list(self.critic_target.parameters()))
            return
        self.actor.optimizer = _fused_adam(self.actor.optimizer)
        self.critic.optimizer = _fused_adam(self.critic.optimizer)
        if self.ent_coef_optimizer is not None:
            self.ent_coef_optimizer = _fused_adam(self.ent_coef_optimizer)
        self._polyak_pairs = (list(self.critic.parameters()), list(self.critic_target.parameters()))

    def set_parameters(self, *args: Any, **kwargs: Any) -> None:
        super().set_parameters(*args, **kwargs)
        self._fuse_optimizers()  # load() restores the optimizers' state after _setup_model

    def _polyak(self) -> None:
        """target <- (1 - τ) target + τ θ for all critic parameters, then BatchNorm stats copied."""
        params, targets = self._polyak_pairs
        if not self._option("foreach_polyak"):
            polyak_update(params, targets, self.tau)
            polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)
            return
        with th.no_grad():
            th._foreach_mul_(targets, 1.0 - self.tau)
            th._foreach_add_(targets, params, alpha=self.tau)
            if self.batch_norm_stats:
                th._foreach_mul_(self.batch_norm_stats_target, 0.0)
                th._foreach_add_(self.batch_norm_stats_target, self.batch_norm_stats, alpha=1.0)

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        """``gradient_steps`` SAC updates on batches of ``batch_size`` (SB3's math; see module docstring).

        :param gradient_steps: number of gradient steps
        :param batch_size: transitions per batch
        """
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers += [self.ent_coef_optimizer]
        self._update_learning_rate(optimizers)
        self._set_kernels(training=True)
        try:
            self._gradient_steps(gradient_steps, batch_size)
        finally:
            self._set_kernels(training=False)

    def _gradient_steps(self, gradient_steps: int, batch_size: int) -> None:
        """The loop of :meth:`train` (kernels set, learning rates updated)."""
        actor, critic, critic_target = self.actor, self.critic, self.critic_target
        logs: list[th.Tensor] = []  # per step: ent_coef, actor loss, critic loss[, ent_coef loss]
        for gradient_step in range(gradient_steps):
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
            discounts = data.discounts if data.discounts is not None else self.gamma
            if self.use_sde:
                actor.reset_noise()
            actions_pi, log_prob = actor.action_log_prob(data.observations)
            log_prob = log_prob.reshape(-1, 1)
            ent_coef_loss = None
            if self.ent_coef_optimizer is not None and self.log_ent_coef is not None:
                ent_coef = th.exp(self.log_ent_coef.detach())
                ent_coef_loss = -(self.log_ent_coef * (log_prob + self.target_entropy).detach()).mean()
                self.ent_coef_optimizer.zero_grad()
                ent_coef_loss.backward()
                self.ent_coef_optimizer.step()
            else:
                ent_coef = self.ent_coef_tensor
            with th.no_grad():
                next_actions, next_log_prob = actor.action_log_prob(data.next_observations)
                next_features = critic_target.extract_features(data.next_observations,
                                                               critic_target.features_extractor)
                next_q = self._q(critic_target, next_features, next_actions).min(dim=1, keepdim=True)[0]
                next_q = next_q - ent_coef * next_log_prob.reshape(-1, 1)
                target_q = data.rewards + (1 - data.dones) * discounts * next_q
            with th.set_grad_enabled(not critic.share_features_extractor):
                features = critic.extract_features(data.observations, critic.features_extractor)
            current_q = self._q(critic, features, data.actions)
            critic_loss = 0.5 * sum(F.mse_loss(q, target_q) for q in current_q.split(1, dim=1))
            critic.optimizer.zero_grad()
            critic_loss.backward()
            critic.optimizer.step()
            if self._option("constant_critic_in_actor_loss"):
                with th.no_grad():  # the updated critic's features of s: constants of the actor loss
                    features = critic.extract_features(data.observations, critic.features_extractor)
                q_pi = self._q(critic, features, actions_pi, constant_critic=True)
            else:  # SB3's way: gradients also reach the critic (and are thrown away)
                with th.set_grad_enabled(not critic.share_features_extractor):
                    features = critic.extract_features(data.observations, critic.features_extractor)
                q_pi = self._q(critic, features, actions_pi)
            actor_loss = (ent_coef * log_prob - q_pi.min(dim=1, keepdim=True)[0]).mean()
            actor.optimizer.zero_grad()
            actor_loss.backward()
            actor.optimizer.step()
            if gradient_step % self.target_update_interval == 0:
                self._polyak()
            step_logs = [ent_coef.reshape(()), actor_loss.detach(), critic_loss.detach()]
            if ent_coef_loss is not None:
                step_logs.append(ent_coef_loss.detach())
            logs.append(th.stack(step_logs))
            if not self._option("one_sync"):
                logs[-1] = th.tensor(logs[-1].tolist())  # a host sync per gradient step, as SB3's .item()
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        if not logs:
            return
        means = th.stack(logs).mean(dim=0).cpu().numpy()  # the one host sync of this call
        self.logger.record("train/ent_coef", float(means[0]))
        self.logger.record("train/actor_loss", float(means[1]))
        self.logger.record("train/critic_loss", float(means[2]))
        if len(means) > 3:
            self.logger.record("train/ent_coef_loss", float(means[3]))


