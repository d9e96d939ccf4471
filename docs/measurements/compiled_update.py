"""Issue 24 experiment: one whole fast-SAC gradient step as one torch.compile program (inductor, CPU).

    PYTHONPATH=. OMP_NUM_THREADS=1 python docs/measurements/compiled_update.py ENCODER BATCH [VARIANT ...]

The step (critic loss, actor loss on the updated critic, entropy-coefficient loss, their gradients by
``torch.func.grad_and_value``, Adam written out on tensors, Polyak update) is one pure function of the
parameters, the batch and the actor's two noise draws (drawn outside, in SB3's order, so the draws equal
SB3's). Variants (default: all that apply):

- ``functional``: that function run eagerly;
- ``compiled``: ``torch.compile(fullgraph=True, dynamic=False)`` of it (one graph: forward, backward,
  optimizer steps); for the GRU encoder its fixed-shape form (below) inside;
- ``gru_full`` (GRU only, implied by ``functional``/``compiled`` there): the GRU run over all K steps on
  all rows (no zero skipping: a row's all-zero oldest entries give h_zero[s] as row 0 of the skipping
  kernel does, so the math is the same, up to rounding) with the input products as one product;
- ``functional_op`` / ``compiled_op`` (GRU only): the same step with the fast trainer's zero-skipping fused
  GRU (``darom.agents.fused_gru``, bit-identical states) wrapped as one opaque ``torch.library.custom_op`` of
  fixed shapes (forward and backward ops; packed buffers padded to B*K + K rows), so inductor compiles
  everything around it and calls the GRU as an extern kernel. Eagerly (``functional_op``) its gradients
  are right; **compiled, the graph drops the GRU's weight gradients** (after one step the GRU weights
  are unmoved, lr away from the functional form: the inputs detached inside ``_GRUSummary.forward``,
  needed because the op's own autograd has no ``setup_context`` for torch.func, hide the dependence
  from dynamo), so its timing leaves out the GRU's two backward passes: an upper bound of its speed;
- ``dynamic`` (GRU only): the eager fast trainer with its three features extractors compiled with
  ``dynamic=True`` (the zero-skipping loop has a data-dependent row count per step).

Each variant is timed against the eager fast trainer (``FastSAC.train``) in alternating rounds in one
process (the fastest round counts) and checked against stock SB3 with the equivalence test of
``tests/test_fast_sac.py`` (``_assert_same_step``: one and three steps). ``fraction_of_limit`` counts the
eager fast step's matrix products at this thread's rate (``darom.bench.limit``) over the variant's time:
the useful work of an update, the same for every variant (the full GRU does more arithmetic, which is not
counted as progress).
"""
from __future__ import annotations

import math
import os
import sys
import time

import numpy as np
import torch
import torch.nn.functional as F
from stable_baselines3.common.logger import configure
from torch.func import functional_call, grad_and_value

from darom.bench.limit import limit_figures, matmul_seconds, record_matmuls
from darom.bench.train import _model
import darom.agents.fused_gru as _fg
from darom.agents.encoders import GRU_HIDDEN, GRUEncoder

torch.set_num_threads(1)
LOG_STD_MIN, LOG_STD_MAX = -20, 2
EPS_SQUASH = 1e-6


def gru_full(self: GRUEncoder, u: torch.Tensor) -> torch.Tensor:
    """Fixed-shape GRU over all K steps and rows (h_0 = 0, oldest first): nn.GRUCell's equations."""
    cell = self.gru
    batch, k, _ = u.shape
    gi = F.linear(u.flip(1), cell.weight_ih, cell.bias_ih)  # (B, K, 3H), one product
    h = u.new_zeros(batch, GRU_HIDDEN)
    hid = GRU_HIDDEN
    for s in range(k):
        gh = F.linear(h, cell.weight_hh, cell.bias_hh)
        g = gi[:, s]
        rz = torch.sigmoid(g[:, : 2 * hid] + gh[:, : 2 * hid])
        r, z = rz[:, :hid], rz[:, hid:]
        n = torch.tanh(g[:, 2 * hid:] + r * gh[:, 2 * hid:])
        h = (h - n) * z + n
    return h


class _Ctx:  # what darom.agents.fused_gru._GRUPacked.backward reads from its ctx
    def __init__(self, saved, n_rows):
        self.saved_tensors, self.n_rows = saved, n_rows
        self.needs_input_grad = (False, True, True, True, True, False)


@torch.library.custom_op("darom_exp::gru_summary", mutates_args=())
def gru_summary(u: torch.Tensor, w_ih: torch.Tensor, w_hh: torch.Tensor, b_ih: torch.Tensor,
                b_hh: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor,
                                             torch.Tensor, torch.Tensor, torch.Tensor]:
    """The fast trainer's zero-skipping fused GRU summary (B, K, A) -> (B, H) as one opaque op of fixed
    shapes: its packed buffers (sum(n_rows) live rows) padded to B*K + K rows, n_rows and the final
    gather's index returned as tensors, so that inductor compiles the rest of the step around it."""
    batch, k, _ = u.shape
    cap = batch * k + k
    order, seq, n_rows = GRUEncoder._live_order(None, u)
    active = torch.arange(seq.shape[0])[None, :] < torch.tensor(n_rows)[:, None]
    x = seq.transpose(0, 1)[active]
    final, saved = _fg._forward(x, w_ih, w_hh, b_ih, b_hh, n_rows, keep=True)
    position = torch.empty_like(order)
    position[order] = torch.arange(1, batch + 1)
    index = torch.where(position < n_rows[-1], position, 0)
    out = final[index]
    _, _, _, h_prev, gh, rz, new = saved
    total = x.shape[0]
    bufs = []
    for t in (x, h_prev, gh, rz, new):
        b = t.new_empty(cap, t.shape[1])  # rows past ``total`` are never read
        b[:total] = t
        bufs.append(b)
    return (out, *bufs, torch.tensor(n_rows, dtype=torch.int64), index)


@gru_summary.register_fake
def _(u, w_ih, w_hh, b_ih, b_hh):
    batch, k, a = u.shape
    cap, hid = batch * k + k, w_hh.shape[1]
    e = lambda n: u.new_empty(cap, n)
    return (u.new_empty(batch, hid), e(a), e(hid), e(3 * hid), e(2 * hid), e(hid),
            u.new_empty(k, dtype=torch.int64), u.new_empty(batch, dtype=torch.int64))


@torch.library.custom_op("darom_exp::gru_summary_backward", mutates_args=())
def gru_summary_backward(grad: torch.Tensor, x: torch.Tensor, h_prev: torch.Tensor, gh: torch.Tensor,
                         rz: torch.Tensor, new: torch.Tensor, n_rows: torch.Tensor, index: torch.Tensor,
                         w_ih: torch.Tensor, w_hh: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor,
                                                                          torch.Tensor]:
    rows = tuple(n_rows.tolist())
    total = sum(rows)
    grad_final = grad.new_zeros(rows[-1], grad.shape[1]).index_add_(0, index, grad)
    saved = (x[:total], w_ih, w_hh, h_prev[:total], gh[:total], rz[:total], new[:total])
    _, d_wih, d_whh, d_bih, d_bhh, _ = _fg._GRUPacked.backward(_Ctx(saved, rows), grad_final)
    return d_wih, d_whh, d_bih, d_bhh


@gru_summary_backward.register_fake
def _(grad, x, h_prev, gh, rz, new, n_rows, index, w_ih, w_hh):
    return (torch.empty_like(w_ih), torch.empty_like(w_hh), w_ih.new_empty(w_ih.shape[0]),
            w_hh.new_empty(w_hh.shape[0]))


class _GRUSummary(torch.autograd.Function):
    """Autograd of the two ops, with ``setup_context`` (what torch.func.grad needs)."""

    @staticmethod
    def forward(u, w_ih, w_hh, b_ih, b_hh):
        with torch.no_grad():  # the op's own (functorch-less) autograd must not see these inputs
            return gru_summary(u.detach(), w_ih.detach(), w_hh.detach(), b_ih.detach(), b_hh.detach())

    @staticmethod
    def setup_context(ctx, inputs, output):
        ctx.save_for_backward(*output[1:], inputs[1], inputs[2])
        ctx.mark_non_differentiable(*output[1:])

    @staticmethod
    def backward(ctx, grad, *_):
        x, h_prev, gh, rz, new, n_rows, index, w_ih, w_hh = ctx.saved_tensors
        with torch.no_grad():  # first-order only: the backward op is not differentiated again
            return None, *gru_summary_backward(grad.detach(), x, h_prev, gh, rz, new, n_rows, index,
                                               w_ih.detach(), w_hh.detach())


@torch.library.custom_op("darom_exp::gru_summary_nograd", mutates_args=())
def gru_summary_nograd(u: torch.Tensor, w_ih: torch.Tensor, w_hh: torch.Tensor, b_ih: torch.Tensor,
                       b_hh: torch.Tensor) -> torch.Tensor:
    """The same summary where no gradient is needed (the fused kernel keeps no buffers)."""
    order, seq, n_rows = GRUEncoder._live_order(None, u)
    active = torch.arange(seq.shape[0])[None, :] < torch.tensor(n_rows)[:, None]
    final = _fg._forward(seq.transpose(0, 1)[active], w_ih, w_hh, b_ih, b_hh, n_rows, keep=False)[0]
    position = torch.empty_like(order)
    position[order] = torch.arange(1, u.shape[0] + 1)
    return final[torch.where(position < n_rows[-1], position, 0)]


@gru_summary_nograd.register_fake
def _(u, w_ih, w_hh, b_ih, b_hh):
    return u.new_empty(u.shape[0], w_hh.shape[1])


def gru_op(self: GRUEncoder, u: torch.Tensor) -> torch.Tensor:
    """The zero-skipping fused GRU as the opaque ops (bit-identical to the fast trainer's)."""
    cell = self.gru
    weights = (cell.weight_ih, cell.weight_hh, cell.bias_ih, cell.bias_hh)
    if NEED_GRAD[0]:  # set by WholeStep._step around each extractor pass
        return _GRUSummary.apply(u, *weights)[0]
    with torch.no_grad():
        return gru_summary_nograd(u.detach(), *(w.detach() for w in weights))


NEED_GRAD = [True]


def _squashed(mean: torch.Tensor, log_std: torch.Tensor, noise: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """SB3's SquashedDiagGaussian rsample + log_prob with the standard-normal draw given."""
    std = torch.ones_like(mean) * log_std.exp()
    gauss = mean + noise * std
    action = torch.tanh(gauss)
    var = std ** 2
    logp = (-((gauss - mean) ** 2) / (2 * var) - std.log() - math.log(math.sqrt(2 * math.pi))).sum(dim=1)
    logp = logp - torch.sum(torch.log(1 - action ** 2 + EPS_SQUASH), dim=1)
    return action, logp


class _DistParams(torch.nn.Module):
    def __init__(self, actor: torch.nn.Module) -> None:
        super().__init__()
        self.actor = actor

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, log_std, _ = self.actor.get_action_dist_params(obs)
        return mean, log_std


def _adam(params, grads, ms, vs, step, lr, beta1=0.9, beta2=0.999, eps=1e-8):
    """torch's Adam (no weight decay) on tensors, in place on params and state."""
    bc1 = 1 - torch.pow(beta1, step)
    bc2_sqrt = torch.sqrt(1 - torch.pow(beta2, step))
    for p, g, m, v in zip(params, grads, ms, vs):
        m.lerp_(g, 1 - beta1)
        v.mul_(beta2).addcmul_(g, g, value=1 - beta2)
        p.sub_(m / ((v.sqrt() / bc2_sqrt) + eps) * (lr / bc1))


class WholeStep:
    """One fast-SAC gradient step as one pure function of tensors (compiled or not)."""

    def __init__(self, model, compiled: bool) -> None:
        self.model = model
        self.dist = _DistParams(model.actor)
        self.actor_names = [n for n, _ in model.actor.named_parameters()]
        self.critic_names = [n for n, _ in model.critic.named_parameters()]
        self.target_names = [n for n, _ in model.critic_target.named_parameters()]
        assert self.critic_names == self.target_names and not model.critic.share_features_extractor
        self.actor_p = [p.detach() for p in model.actor.parameters()]
        self.critic_p = [p.detach() for p in model.critic.parameters()]
        self.target_p = [p.detach() for p in model.critic_target.parameters()]
        self.log_ent = model.log_ent_coef.detach()
        z = lambda ps: [torch.zeros_like(p) for p in ps]
        self.state = [z(self.actor_p), z(self.actor_p), z(self.critic_p), z(self.critic_p), z([self.log_ent]),
                      z([self.log_ent])]
        self.step_t = torch.zeros(())
        self.lr = float(model.lr_schedule(model._current_progress_remaining))
        self.gamma, self.tau, self.target_entropy = float(model.gamma), float(model.tau), float(model.target_entropy)
        fn = self._step
        self.fn = torch.compile(fn, fullgraph=True, dynamic=False) if compiled else fn

    def _step(self, actor_p, critic_p, target_p, log_ent, state, step_t, obs, act, next_obs, rew, done, n1, n2):
        actor_d = {f"actor.{k}": v for k, v in zip(self.actor_names, actor_p)}
        lr, gamma, tau = self.lr, self.gamma, self.tau
        step_t.add_(1)
        ent_coef = torch.exp(log_ent)
        NEED_GRAD[0] = False
        with torch.no_grad():
            mean, log_std = functional_call(self.dist, actor_d, (next_obs,))
            next_a, next_logp = _squashed(mean, torch.clamp(log_std, LOG_STD_MIN, LOG_STD_MAX), n2)
            qs = functional_call(self.model.critic_target, dict(zip(self.target_names, target_p)), (next_obs, next_a))
            next_q = torch.min(torch.cat(qs, dim=1), dim=1, keepdim=True)[0] - ent_coef * next_logp.reshape(-1, 1)
            target_q = rew + (1 - done) * gamma * next_q

        def critic_loss_fn(cp):
            NEED_GRAD[0] = True
            qs = functional_call(self.model.critic, dict(zip(self.critic_names, cp)), (obs, act))
            return 0.5 * sum(F.mse_loss(q, target_q) for q in qs)

        critic_g, critic_loss = grad_and_value(critic_loss_fn)(list(critic_p))
        with torch.no_grad():
            _adam(critic_p, critic_g, state[2], state[3], step_t, lr)
        new_critic = dict(zip(self.critic_names, [p.detach() for p in critic_p]))

        def actor_loss_fn(ap):
            NEED_GRAD[0] = True
            mean, log_std = functional_call(self.dist, {f"actor.{k}": v for k, v in zip(self.actor_names, ap)}, (obs,))
            a, logp = _squashed(mean, torch.clamp(log_std, LOG_STD_MIN, LOG_STD_MAX), n1)
            logp = logp.reshape(-1, 1)
            NEED_GRAD[0] = False  # the updated critic enters as a constant
            q = torch.cat(functional_call(self.model.critic, new_critic, (obs, a)), dim=1)
            NEED_GRAD[0] = True
            return (ent_coef * logp - torch.min(q, dim=1, keepdim=True)[0]).mean(), logp.detach()

        actor_g, (actor_loss, logp) = grad_and_value(actor_loss_fn, has_aux=True)(list(actor_p))
        with torch.no_grad():
            _adam(actor_p, actor_g, state[0], state[1], step_t, lr)
            ent_loss = -(log_ent * (logp + self.target_entropy)).mean()
            ent_g = -(logp + self.target_entropy).mean().reshape(log_ent.shape)
            _adam([log_ent], [ent_g], state[4], state[5], step_t, lr)
            torch._foreach_mul_(target_p, 1.0 - tau)
            torch._foreach_add_(target_p, critic_p, alpha=tau)
        return torch.stack([ent_coef.reshape(()), actor_loss, critic_loss, ent_loss.reshape(())])

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        """Drop-in for ``model.train`` (same batch sampling and noise draws as SB3, logs the losses)."""
        m = self.model
        logs = []
        for _ in range(gradient_steps):
            d = m.replay_buffer.sample(batch_size, env=m._vec_normalize_env)
            n1 = torch.empty(batch_size, 2).normal_()  # SB3's draw order: actor on s, then on s'
            n2 = torch.empty(batch_size, 2).normal_()
            logs.append(self.fn(self.actor_p, self.critic_p, self.target_p, self.log_ent, self.state, self.step_t,
                                d.observations, d.actions, d.next_observations, d.rewards, d.dones, n1, n2))
        m._n_updates += gradient_steps
        means = torch.stack(logs).mean(dim=0).numpy()
        for key, value in zip(("ent_coef", "actor_loss", "critic_loss", "ent_coef_loss"), means):
            m.logger.record(f"train/{key}", float(value))


def _fresh(encoder: str, batch: int):
    model = _model("fast", encoder, batch, 10_000, batch, 0, "cpu")
    model.learn(batch + 10)
    model.set_logger(configure(None, [""]))
    return model


def _kernel(variant: str) -> None:
    """The GRU summary each variant runs (the encoder's own for the eager fast trainer and ``dynamic``)."""
    GRUEncoder.action_summary = {"functional": gru_full, "compiled": gru_full, "functional_op": gru_op,
                                 "compiled_op": gru_op}.get(variant, GRUEncoder._orig_action_summary)


GRUEncoder._orig_action_summary = GRUEncoder.action_summary


def equivalence(encoder: str, variant: str) -> str:
    """The equivalence test of tests/test_fast_sac.py with the variant's train()."""
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "tests"))
    import test_fast_sac as t
    from sac_equivalence import pair

    out = []
    _kernel(variant)
    for steps in (1, 3):
        stock, fast = pair(encoder)
        if variant == "dynamic":
            for pol in (fast.actor, fast.critic, fast.critic_target):
                pol.features_extractor.compile(dynamic=True)
        else:
            fast.train = WholeStep(fast, compiled=variant.startswith("compiled")).train
        try:
            t._assert_same_step(stock, fast, steps)
            out.append(f"{steps} step(s): PASS")
        except AssertionError as exc:
            out.append(f"{steps} step(s): FAIL {str(exc)[:160]}")
    _kernel("eager_fast")
    return "; ".join(out)


def main() -> None:
    encoder, batch = sys.argv[1], int(sys.argv[2])
    variants = sys.argv[3:] or (["functional", "compiled", "compiled_op", "dynamic"] if encoder == "gru"
                                else ["functional", "compiled"])
    rounds, upd = int(os.environ.get("ROUNDS", 5)), int(os.environ.get("UPD", 10))
    print(f"# {time.strftime('%F %T')} torch {torch.__version__} encoder {encoder} batch {batch} "
          f"load {os.getloadavg()[0]:.1f} rounds {rounds} x {upd} updates; variants {variants}", flush=True)
    base = _fresh(encoder, batch)
    record = record_matmuls(lambda: base.train(1, batch))
    limit_s = matmul_seconds(record)
    print(f"eager fast: {record.flops / 1e9:.4f} GFLOP/update, limit {record.flops / 1e9 / limit_s:.1f} GFLOP/s "
          f"({limit_s * 1e3:.2f} ms of matrix products)", flush=True)
    trainers = {"eager_fast": base.train}
    for v in variants:
        m = _fresh(encoder, batch)
        _kernel(v)
        if v == "dynamic":
            for pol in (m.actor, m.critic, m.critic_target):
                pol.features_extractor.compile(dynamic=True)
            trainers[v] = m.train
        else:
            if v.startswith("compiled"):
                step = WholeStep(m, compiled=False)
                try:
                    ex = torch._dynamo.explain(step._step)(step.actor_p, step.critic_p, step.target_p, step.log_ent,
                                                           [[s.clone() for s in g] for g in step.state],
                                                           step.step_t.clone(), *_example(m, batch))
                    print(f"{v} explain: graphs {ex.graph_count}, graph breaks {ex.graph_break_count}, "
                          f"ops {ex.op_count}; {[str(b.reason)[:120] for b in ex.break_reasons][:3]}", flush=True)
                except Exception as exc:  # noqa: BLE001
                    print(f"{v} explain failed:", type(exc).__name__, str(exc)[:300], flush=True)
                torch._dynamo.reset()
            trainers[v] = WholeStep(m, compiled=v.startswith("compiled")).train
        start, c0 = time.perf_counter(), time.process_time()
        try:
            trainers[v](2, batch)  # compile / warm-up
            if v == "dynamic":
                trainers[v](3, batch)
        except Exception as exc:  # noqa: BLE001
            print(f"{v}: FAILED {type(exc).__name__}: {str(exc)[:600]}", flush=True)
            trainers.pop(v)
            continue
        print(f"{v}: first {5 if v == 'dynamic' else 2} steps (compile) {time.perf_counter() - start:.1f} s wall, "
              f"{time.process_time() - c0:.1f} s CPU", flush=True)
    best = dict.fromkeys(trainers, float("inf"))
    for _ in range(rounds):
        for name, train in trainers.items():
            _kernel(name)
            t0 = time.perf_counter()
            train(upd, batch)
            best[name] = min(best[name], (time.perf_counter() - t0) / upd)
    _kernel("eager_fast")
    limit_end = matmul_seconds(record)
    print(f"limit measured again after the rounds: {record.flops / 1e9 / limit_end:.1f} GFLOP/s; "
          f"the faster of the two counts", flush=True)
    limit_s = min(limit_s, limit_end)
    for name in trainers:
        print(f"{name}: {1 / best[name]:.2f} updates/s, x{best['eager_fast'] / best[name]:.3f} of eager fast, "
              f"fraction_of_limit {limit_s / best[name]:.1%}", flush=True)
    if os.environ.get("EQUIV", "1") == "1":
        for v in trainers:
            if v != "eager_fast":
                torch._dynamo.reset()
                print(f"equivalence vs stock SB3 ({v}): {equivalence(encoder, v)}", flush=True)


def _example(m, batch):
    d = m.replay_buffer.sample(batch, env=None)
    return (d.observations, d.actions, d.next_observations, d.rewards, d.dones, torch.randn(batch, 2),
            torch.randn(batch, 2))


if __name__ == "__main__":
    main()
