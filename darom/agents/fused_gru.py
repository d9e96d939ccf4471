"""A GRU over packed, growing batches with a hand-written backward (the GRU encoder's fast kernel).

:class:`darom.agents.encoders.GRUEncoder` runs its GRU over u_t only where u_t is
live: rows are sorted by the length of their live part and step s runs the
cell on the first ``n_rows[s]`` rows (``n_rows`` never decreases; rows that
join at step s start from row 0's state, the state of an all-zero sequence).
:func:`gru_packed` computes the same final states as that ``nn.GRUCell``
loop (the reference, :meth:`GRUEncoder.action_summary_cell`) with PyTorch's
GRU equations

    r = σ(W_ir x + b_ir + W_hr h + b_hr),  z = σ(W_iz x + b_iz + W_hz h + b_hz),
    n = tanh(W_in x + b_in + r ⊙ (W_hn h + b_hn)),  h' = (1 - z) ⊙ n + z ⊙ h,

but with fewer, larger operations:

- a step is 10 operations, most in place on preallocated packed buffers, recorded
  by no autograd graph (one :class:`torch.autograd.Function` for the sequence).
  They are ATen's CPU GRU cell's, in its order and on products of the same
  sizes (BLAS rounds a small product by its size), so the states are
  bit-identical to the ``nn.GRUCell`` loop's;
- the backward is hand-written: the gradient of the gates with respect to a
  step's output is element-wise in quantities the forward already has, so it
  is formed for all steps at once before the loop; the loop itself is 3-6
  operations per step (one matrix product); the weight gradients are one
  matrix product each over all steps (instead of one per step).
"""
from __future__ import annotations

from typing import Any, Sequence

import torch
from torch import Tensor


def _carry_sizes(n_rows: Sequence[int]) -> list[int]:
    """Row counts that split a packed state buffer into step 0's block, then per later step its
    rows carried from the step before and the rows that join (possibly 0)."""
    sizes = [n_rows[0]]
    for before, now in zip(n_rows, n_rows[1:]):
        sizes += [before, now - before]
    return sizes


def _forward(x: Tensor, w_ih: Tensor, w_hh: Tensor, b_ih: Tensor, b_hh: Tensor,
             n_rows: Sequence[int], keep: bool) -> tuple[Tensor, tuple[Tensor, ...]]:
    """Final states (n_rows[-1], H) and, with ``keep``, the packed buffers the backward needs."""
    hidden = w_hh.shape[1]
    total = sum(n_rows)
    gi = x.new_empty(total, 3 * hidden)  # the input gates of every live (row, step)
    gh = x.new_empty(total, 3 * hidden)
    rz = x.new_empty(total, 2 * hidden)
    new = x.new_empty(total, hidden)
    h_prev = x.new_empty(total, hidden)  # state before step s, packed per step
    # per-step views, each made by one split (a slice per step and buffer costs more than the step)
    xs, gis, ghs, rzs, news, hs = (t.split(n_rows) for t in (x, gi, gh, rz, new, h_prev))
    gi_rz, gi_n = gi[:, : 2 * hidden].split(n_rows), gi[:, 2 * hidden:].split(n_rows)
    gh_rz, gh_n = gh[:, : 2 * hidden].split(n_rows), gh[:, 2 * hidden:].split(n_rows)
    rs, zs = rz[:, :hidden].split(n_rows), rz[:, hidden:].split(n_rows)
    blocks = h_prev.split(_carry_sizes(n_rows))  # step 0, then (carried, joining) per step
    blocks[0].zero_()
    w_ih_t, w_hh_t = w_ih.t(), w_hh.t()
    last = len(n_rows) - 1
    out = h_prev
    for s in range(last + 1):
        h = hs[s]
        # the operations and their order of ATen's CPU GRU cell on products of the step's size
        # (BLAS rounds a small product by its size), so the states are bit-identical to it
        torch.addmm(b_ih, xs[s], w_ih_t, out=gis[s])
        torch.addmm(b_hh, h, w_hh_t, out=ghs[s])
        torch.add(gi_rz[s], gh_rz[s], out=rzs[s]).sigmoid_()
        torch.add(gi_n[s], gh_n[s] * rs[s], out=news[s]).tanh_()
        if s < last:
            torch.sub(h, news[s], out=blocks[2 * s + 1]).mul_(zs[s]).add_(news[s])
            if n_rows[s + 1] > n_rows[s]:  # rows whose live part starts at step s + 1 take row 0's state
                blocks[2 * s + 2].copy_(blocks[2 * s + 1][:1].expand_as(blocks[2 * s + 2]))
        else:
            out = (h - news[s]).mul_(zs[s]).add_(news[s])
    return out, ((x, w_ih, w_hh, h_prev, gh, rz, new) if keep else ())


class _GRUPacked(torch.autograd.Function):
    @staticmethod
    def forward(ctx: Any, x: Tensor, w_ih: Tensor, w_hh: Tensor, b_ih: Tensor, b_hh: Tensor,
                n_rows: tuple[int, ...]) -> Tensor:
        out, saved = _forward(x, w_ih, w_hh, b_ih, b_hh, n_rows, keep=True)
        ctx.save_for_backward(*saved)
        ctx.n_rows = n_rows
        return out

    @staticmethod
    def backward(ctx: Any, grad_out: Tensor) -> tuple[Tensor | None, ...]:
        x, w_ih, w_hh, h_prev, gh, rz, new = ctx.saved_tensors
        n_rows = ctx.n_rows
        hidden = w_hh.shape[1]
        total = h_prev.shape[0]
        r, z, ghn = rz[:, :hidden], rz[:, hidden:], gh[:, 2 * hidden:]
        # d(pre-activation of n)/dh', then per gate block the factor from dh' to d(gh): all steps at once
        a_n = (1 - z) * (1 - new * new)
        factor = torch.empty_like(gh).view(total, 3, hidden)
        torch.mul(a_n * ghn, r * (1 - r), out=factor[:, 0])  # reset gate
        torch.mul((h_prev - new) * z, 1 - z, out=factor[:, 1])  # update gate
        torch.mul(a_n, r, out=factor[:, 2])  # W_hn h + b_hn
        d_gh = torch.empty_like(gh)
        d_h = torch.empty_like(h_prev)  # gradient w.r.t. each step's output, packed like h_prev
        dhs, zs, factors = d_h.split(n_rows), z.split(n_rows), factor.split(n_rows)
        dghs, dgh3s = d_gh.split(n_rows), d_gh.view(total, 3, hidden).split(n_rows)
        last = len(n_rows) - 1
        dhs[last].copy_(grad_out)
        for s in range(last, -1, -1):
            dh = dhs[s]
            torch.mul(dh.unsqueeze(1), factors[s], out=dgh3s[s])
            if s == 0:
                break  # the initial states are zeros: no gradient to pass on
            if n_rows[s - 1] == n_rows[s]:
                torch.addmm(dh * zs[s], dghs[s], w_hh, out=dhs[s - 1])
            else:  # rows that joined at step s took row 0's state: their gradient goes to row 0
                carried, joined = torch.addmm(dh * zs[s], dghs[s], w_hh).split(
                    [n_rows[s - 1], n_rows[s] - n_rows[s - 1]])
                dhs[s - 1].copy_(carried)
                dhs[s - 1][:1].add_(joined.sum(dim=0, keepdim=True))
        d_gi = d_gh.clone()
        d_gi[:, 2 * hidden:] = d_h * a_n
        grads: list[Tensor | None] = [None] * 6
        if ctx.needs_input_grad[0]:
            grads[0] = d_gi @ w_ih
        if ctx.needs_input_grad[1]:
            grads[1] = d_gi.t() @ x
        if ctx.needs_input_grad[2]:
            grads[2] = d_gh.t() @ h_prev
        if ctx.needs_input_grad[3]:
            grads[3] = d_gi.sum(dim=0)
        if ctx.needs_input_grad[4]:
            grads[4] = d_gh.sum(dim=0)
        return tuple(grads)


def gru_packed(x: Tensor, w_ih: Tensor, w_hh: Tensor, b_ih: Tensor, b_hh: Tensor,
               n_rows: Sequence[int]) -> Tensor:
    """Final GRU states of a packed, growing batch, starting from h = 0.

    :param x: inputs packed step by step: the first ``n_rows[0]`` rows are step 0's
        inputs of rows 0..n_rows[0]-1, then step 1's, ...; shape (sum(n_rows), input)
    :param w_ih: ``GRUCell.weight_ih``, shape (3H, input), gates r, z, n
    :param w_hh: ``GRUCell.weight_hh``, shape (3H, H)
    :param b_ih: ``GRUCell.bias_ih`` (3H,)
    :param b_hh: ``GRUCell.bias_hh`` (3H,)
    :param n_rows: active rows per step, non-decreasing, ``n_rows[0] >= 1``; a row that
        joins at step s starts from row 0's state after step s - 1
    :return: the states after the last step, shape (n_rows[-1], H)
    """
    n_rows = tuple(int(n) for n in n_rows)
    if not n_rows or n_rows[0] < 1 or any(b < a for a, b in zip(n_rows, n_rows[1:])):
        raise ValueError(f"n_rows must be non-decreasing and start >= 1, got {n_rows}")
    if x.shape[0] != sum(n_rows):
        raise ValueError(f"x has {x.shape[0]} rows, n_rows sum to {sum(n_rows)}")
    tensors = (x, w_ih, w_hh, b_ih, b_hh)
    if torch.is_grad_enabled() and any(t.requires_grad for t in tensors):
        return _GRUPacked.apply(*tensors, n_rows)
    return _forward(*tensors, n_rows, keep=False)[0]
