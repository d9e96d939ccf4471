"""Delay-Aware Encoders: SB3 features extractors over the augmented state x_t = (o_t, u_t, ω_t).

Paper, section "Delay-Aware Encoder Network" and "Network Architectures and
Baselines". Each encoder splits the flat x_t with
:class:`darom.delay.layout.AugmentedLayout` (never hard-coded offsets) into the
received observation o_t (31 x 3), the action buffer u_t (K x 2, u_t[0] the
newest action a_(t-1)) and the delay ω_t (steps), runs one stream per part and
fuses them:

``mlp``
    o_t flattened -> Linear 64, LayerNorm, ReLU, Linear 64, LayerNorm, ReLU;
    concat with flat u_t and ω_t; fusion Linear 128, LayerNorm, Tanh,
    Linear 256, LayerNorm, Tanh. features_dim 256.
``gru``
    the same observation stream; a 1-layer GRU (hidden 64) over u_t as a
    sequence of exactly K 2-vectors (the release feeds K + 1: a bug). The
    sequence runs **oldest to newest** (u_t flipped along time, so the GRU sees
    a_(t-K), ..., a_(t-1)) and the final hidden state, which has seen the
    newest action last, is the summary. Concat with the observation embedding
    and ω_t; fusion as ``mlp``. features_dim 256. The GRU is run as an
    ``nn.GRUCell`` loop that skips the all-zero oldest part of u_t (same
    result as ``nn.GRU``, less work; see :meth:`GRUEncoder.action_summary`).
``transformer``
    entity tokens = the 31 rows of o_t projected to d_model 32 (the ego row,
    absolute [x, y, v], and the neighbour rows, relative [dx, dy, dv], through
    two separate Linear(3, 32): they mean different things); one
    TransformerEncoderLayer (1 head, feed-forward 64, dropout 0, batch_first)
    with the all-zero padding rows masked out of attention; the summary is the
    **ego token's output** (the release takes the last token, usually padding);
    only the ego query is evaluated (same result, less work: see
    :meth:`TransformerEncoder.ego_summary`).
    u_t (flattened) and ω_t through separate Linear projections to 32; concat
    -> Linear 128 + ReLU. features_dim 128.
``none``
    SB3's FlattenExtractor: the raw x_t into SB3's default MLP ("No Encoder").

Views without u_t or ω_t (``delayed_only``, ``linear_predictor``, ``delay``,
``actions``) simply drop that stream. The encoders do no scaling of their
own (the agents' stack divides x_t by fixed scales, which keeps zeros zero).
Two shortcuts rely only on exact zeros, never on ω_t: the GRU skips the
all-zero oldest part of u_t and the Transformer masks all-zero rows; both give
the same result as the plain computation. Dropout is 0 everywhere (noisy
critic targets help nobody; the paper does not say).
"""
from __future__ import annotations

from typing import Any, Sequence

import gymnasium as gym
import torch as th
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, FlattenExtractor
from torch import nn
from torch.nn import functional as F

from darom import spec
from darom.delay.layout import AugmentedLayout, check_view
from darom.agents.fused_gru import gru_packed

OBS_HIDDEN: int = 64  # observation stream width (mlp, gru)
FUSION_HIDDEN: tuple[int, int] = (128, 256)  # fusion widths (mlp, gru)
GRU_HIDDEN: int = 64
D_MODEL: int = 32  # transformer model dimension
N_HEADS: int = 1
FF_DIM: int = 64
TRANSFORMER_OUT: int = 128


def make_layout(observation_space: gym.Space, view: str = "full", max_delay: int = 20,
                obs_shape: Sequence[int] = spec.OBS_SHAPE,
                action_dim: int = 2) -> AugmentedLayout:
    """The layout of x_t for the given kwargs, checked against the observation space.

    :param observation_space: flat Box of the augmented state x_t
    :param view: ablation view (``darom.delay.layout.VIEWS``)
    :param max_delay: Ω_max in steps (= buffer length K)
    :param obs_shape: shape of one observation o_t, e.g. (31, 3)
    :param action_dim: dimension of an action a_t
    :raises ValueError: unknown view, bad sizes, or a space that does not match the layout
    """
    check_view(view)
    if int(max_delay) < 0:
        raise ValueError(f"max_delay (Ω_max) must be >= 0, got {max_delay}")
    if int(action_dim) < 1:
        raise ValueError(f"action_dim must be >= 1, got {action_dim}")
    layout = AugmentedLayout(obs_shape=tuple(obs_shape), action_dim=int(action_dim),
                             max_delay=int(max_delay), view=view)
    shape = getattr(observation_space, "shape", None)
    if not isinstance(observation_space, gym.spaces.Box) or shape != (layout.size,):
        raise ValueError(f"observation space {observation_space} does not match the augmented "
                         f"state of view {view!r}: expected a flat Box of shape ({layout.size},)")
    return layout


def observation_stream(obs_size: int) -> nn.Sequential:
    """o_t (flattened) -> Linear 64, LayerNorm, ReLU, Linear 64, LayerNorm, ReLU.

    :param obs_size: number of values in o_t (93 for 31 x 3)
    """
    return nn.Sequential(
        nn.Linear(obs_size, OBS_HIDDEN), nn.LayerNorm(OBS_HIDDEN), nn.ReLU(),
        nn.Linear(OBS_HIDDEN, OBS_HIDDEN), nn.LayerNorm(OBS_HIDDEN), nn.ReLU(),
    )


def fusion_net(in_dim: int) -> nn.Sequential:
    """Fusion: Linear 128, LayerNorm, Tanh, Linear 256, LayerNorm, Tanh.

    :param in_dim: width of the concatenated stream embeddings
    """
    h1, h2 = FUSION_HIDDEN
    return nn.Sequential(
        nn.Linear(in_dim, h1), nn.LayerNorm(h1), nn.Tanh(),
        nn.Linear(h1, h2), nn.LayerNorm(h2), nn.Tanh(),
    )


class _DelayAwareEncoder(BaseFeaturesExtractor):
    """Common constructor: builds and checks the layout of x_t.

    :param observation_space: flat Box of x_t (size ``layout.size``)
    :param features_dim: width of the output features
    :param view: ablation view
    :param max_delay: Ω_max in steps (= K)
    :param obs_shape: shape of o_t
    :param action_dim: dimension of a_t
    """

    def __init__(self, observation_space: gym.Space, features_dim: int, view: str = "full",
                 max_delay: int = 20, obs_shape: Sequence[int] = spec.OBS_SHAPE,
                 action_dim: int = 2) -> None:
        layout = make_layout(observation_space, view, max_delay, obs_shape, action_dim)
        super().__init__(observation_space, features_dim)
        self.layout = layout


class MLPEncoder(_DelayAwareEncoder):
    """DAROM-MLP: observation MLP, flat u_t and ω_t concatenated, fusion MLP (features 256).

    :param observation_space: flat Box of x_t
    :param view: ablation view; u_t / ω_t streams are dropped when the view lacks them
    :param max_delay: Ω_max in steps (= K)
    :param obs_shape: shape of o_t
    :param action_dim: dimension of a_t
    """

    def __init__(self, observation_space: gym.Space, view: str = "full", max_delay: int = 20,
                 obs_shape: Sequence[int] = spec.OBS_SHAPE, action_dim: int = 2) -> None:
        super().__init__(observation_space, FUSION_HIDDEN[1], view, max_delay, obs_shape, action_dim)
        lay = self.layout
        self.obs_net = observation_stream(lay.obs_size)
        self.fusion = fusion_net(OBS_HIDDEN + lay.actions_size + int(lay.has_delay))

    def forward(self, x: th.Tensor) -> th.Tensor:
        """:param x: batch of x_t, shape (B, layout.size)"""
        o, u, omega = self.layout.split(x)
        parts = [self.obs_net(o.flatten(1))]
        if u is not None:
            parts.append(u.flatten(1))
        if omega is not None:
            parts.append(omega.unsqueeze(-1))
        return self.fusion(th.cat(parts, dim=-1))


class GRUEncoder(_DelayAwareEncoder):
    """DAROM-GRU: observation MLP, GRU summary of u_t (oldest -> newest), ω_t; fusion MLP (256).

    Without u_t in the view the GRU is absent and the encoder reduces to the
    MLP encoder's streams.

    :param observation_space: flat Box of x_t
    :param view: ablation view
    :param max_delay: Ω_max in steps (= K, the GRU sequence length)
    :param obs_shape: shape of o_t
    :param action_dim: dimension of a_t (the GRU input size)
    """

    def __init__(self, observation_space: gym.Space, view: str = "full", max_delay: int = 20,
                 obs_shape: Sequence[int] = spec.OBS_SHAPE, action_dim: int = 2) -> None:
        super().__init__(observation_space, FUSION_HIDDEN[1], view, max_delay, obs_shape, action_dim)
        lay = self.layout
        self.obs_net = observation_stream(lay.obs_size)
        use_gru = lay.has_actions and lay.buffer_len > 0
        self.gru = nn.GRUCell(input_size=lay.action_dim, hidden_size=GRU_HIDDEN) if use_gru else None
        self.fusion = fusion_net(OBS_HIDDEN + (GRU_HIDDEN if use_gru else 0) + int(lay.has_delay))
        self.gru_kernel = "cell"  # or "fused" (set by the fast trainer): see action_summary

    def _live_order(self, u: th.Tensor) -> tuple[th.Tensor, th.Tensor, list[int]]:
        """Rows sorted by live length, the sequences oldest first with the all-zero row 0 in front,
        and the active rows per step (row 0 included)."""
        k = u.shape[1]
        steps = th.arange(1, k + 1, device=u.device)
        # live length L = 1 + index of the oldest non-zero action (0: all zero)
        live_len = ((u != 0).any(dim=-1) * steps).amax(dim=1)
        live_len, order = th.sort(live_len, descending=True)
        # row 0: the all-zero sequence (its state after s steps is h_zero[s]); then the sorted rows
        seq = th.cat([u.new_zeros(1, k, u.shape[-1]), th.flip(u[order], dims=(1,))])  # oldest first
        n_rows = (1 + (live_len[None, :] >= (k - steps + 1)[:, None]).sum(dim=1)).tolist()  # per step
        return order, seq, n_rows

    def action_summary(self, u: th.Tensor) -> th.Tensor:
        """Final hidden state h_K of the GRU run over a_(t-K), ..., a_(t-1) (oldest to newest), h_0 = 0.

        Equal to ``nn.GRU(batch_first=True)(u.flip(1))[1][-1]`` with the same
        weights, computed with less work: rows are sorted by the length of
        their live part (everything newer than the oldest non-zero action) and
        step s runs the cell only on the rows whose live part has started. A
        row's all-zero oldest entries (the i >= ω_t padding) lead to the state
        h_zero[s] of an all-zero sequence, carried as one extra row of zeros.
        The result depends only on where u_t is exactly zero, not on ω_t.
        ``gru_kernel`` picks the implementation: ``"cell"`` (the reference
        ``nn.GRUCell`` loop, :meth:`action_summary_cell`) or ``"fused"``
        (:func:`darom.agents.fused_gru.gru_packed`, same equations, fewer operations
        and a hand-written backward; the fast trainer's).

        :param u: action buffer u_t, shape (B, K, action_dim), index 0 the newest a_(t-1)
        :return: shape (B, 64)
        """
        if self.gru_kernel == "cell":
            return self.action_summary_cell(u)
        assert self.gru is not None
        order, seq, n_rows = self._live_order(u)
        active = th.arange(seq.shape[0], device=u.device)[None, :] < th.tensor(n_rows, device=u.device)[:, None]
        x = seq.transpose(0, 1)[active]  # packed step by step (oldest first)
        cell = self.gru
        final = gru_packed(x, cell.weight_ih, cell.weight_hh, cell.bias_ih, cell.bias_hh, n_rows)
        position = th.empty_like(order)
        position[order] = th.arange(1, u.shape[0] + 1, device=u.device)  # row i's place behind row 0
        return final[th.where(position < n_rows[-1], position, 0)]  # all-zero rows end at h_zero[K]

    def action_summary_cell(self, u: th.Tensor) -> th.Tensor:
        """:meth:`action_summary` as an ``nn.GRUCell`` loop over the growing set of live rows (the reference).

        :param u: action buffer u_t, shape (B, K, action_dim), index 0 the newest a_(t-1)
        :return: shape (B, 64)
        """
        assert self.gru is not None
        batch = u.shape[0]
        order, seq, n_rows = self._live_order(u)
        h = u.new_zeros(1, GRU_HIDDEN)
        for s, n in enumerate(n_rows):
            if n > h.shape[0]:  # rows whose first non-zero action is at step s start from h_zero[s]
                h = th.cat([h, h[:1].expand(n - h.shape[0], -1)])
            h = self.gru(seq[:n, s], h)
        h = th.cat([h[1:], h[:1].expand(batch + 1 - h.shape[0], -1)])  # all-zero rows end at h_zero[K]
        inverse = th.empty_like(order)
        inverse[order] = th.arange(batch, device=u.device)
        return h[inverse]

    def forward(self, x: th.Tensor) -> th.Tensor:
        """:param x: batch of x_t, shape (B, layout.size)"""
        o, u, omega = self.layout.split(x)
        parts = [self.obs_net(o.flatten(1))]
        if self.gru is not None and u is not None:
            parts.append(self.action_summary(u))
        if omega is not None:
            parts.append(omega.unsqueeze(-1))
        return self.fusion(th.cat(parts, dim=-1))


class TransformerEncoder(_DelayAwareEncoder):
    """DAROM-Transformer: self-attention over the 31 entity rows, ego-token summary (features 128).

    Padding rows (all zero) are masked out of the attention; the ego row is
    never masked, so the attention is never empty.

    :param observation_space: flat Box of x_t
    :param view: ablation view
    :param max_delay: Ω_max in steps (= K)
    :param obs_shape: shape of o_t, (rows, features) with row 0 the ego
    :param action_dim: dimension of a_t
    """

    def __init__(self, observation_space: gym.Space, view: str = "full", max_delay: int = 20,
                 obs_shape: Sequence[int] = spec.OBS_SHAPE, action_dim: int = 2) -> None:
        super().__init__(observation_space, TRANSFORMER_OUT, view, max_delay, obs_shape, action_dim)
        assert N_HEADS == 1, "ego_summary implements single-head attention"
        lay = self.layout
        if len(lay.obs_shape) != 2:
            raise ValueError(f"the transformer encoder needs obs_shape (rows, features), got {lay.obs_shape}")
        n_feat = lay.obs_shape[1]
        self.ego_proj = nn.Linear(n_feat, D_MODEL)
        self.entity_proj = nn.Linear(n_feat, D_MODEL)
        self.attention = nn.TransformerEncoderLayer(d_model=D_MODEL, nhead=N_HEADS,
                                                    dim_feedforward=FF_DIM, dropout=0.0,
                                                    batch_first=True)
        self.action_proj = nn.Linear(lay.actions_size, D_MODEL) if lay.actions_size else None
        self.delay_proj = nn.Linear(1, D_MODEL) if lay.has_delay else None
        n_in = D_MODEL * (1 + int(self.action_proj is not None) + int(self.delay_proj is not None))
        self.out = nn.Sequential(nn.Linear(n_in, TRANSFORMER_OUT), nn.ReLU())
        self.attention_kernel = "keys"  # or "folded" (set by the fast trainer): see ego_summary

    def ego_summary(self, o: th.Tensor) -> th.Tensor:
        """Ego token output of the attention layer over the entity rows.

        Identical to ``self.attention(tokens, src_key_padding_mask=padding)[:, 0]``
        with tokens = [ego_proj(row 0), entity_proj(rows 1..)] and padding the
        all-zero rows, but cheaper: only the ego query is evaluated (post-norm,
        1 head), and since the neighbour tokens enter only through their keys
        and values, entity_proj is folded into the key/value projection.
        ``attention_kernel = "folded"`` (the fast trainer's) goes one step further
        and never forms the (B, rows, d) keys and values: the ego query is
        folded into the key projection, q·(A_k row + c_k) = (q A_k)·row + q·c_k,
        and the value projection is applied once to the weighted sum of rows,
        Σ w_r (A_v row_r + c_v) = A_v Σ w_r row_r + (Σ w_r) c_v (same result up
        to float rounding, 1/d of the row-wise products).

        :param o: received observation o_t, shape (B, rows, features)
        :return: shape (B, 32)
        """
        layer, d = self.attention, D_MODEL
        w, b = layer.self_attn.in_proj_weight, layer.self_attn.in_proj_bias  # rows: q, k, v
        ego = self.ego_proj(o[:, 0])  # (B, d)
        (w_q, w_k, w_v), (b_q, b_k, b_v) = w.split(d), b.split(d)
        q, k_ego, v_ego = F.linear(ego, w_q, b_q), F.linear(ego, w_k, b_k), F.linear(ego, w_v, b_v)
        rows, e_w, e_b = o[:, 1:], self.entity_proj.weight, self.entity_proj.bias
        a_k, c_k = w_k @ e_w, F.linear(e_b, w_k, b_k)  # key of a row: a_k · row + c_k
        a_v, c_v = w_v @ e_w, F.linear(e_b, w_v, b_v)
        padding = (rows == 0).all(dim=-1)  # (B, rows - 1), True = no vehicle; the ego is never padding
        if self.attention_kernel == "folded":  # q·(a_k row + c_k) = (q a_k)·row + q·c_k: no (B, rows, d) keys
            scores_rows = th.einsum("bf,brf->br", q @ a_k, rows) + (q @ c_k).unsqueeze(-1)
        else:
            k_rows = F.linear(rows, a_k, c_k)  # (B, rows - 1, d)
            scores_rows = th.einsum("bd,brd->br", q, k_rows)
        scores_rows = scores_rows.masked_fill(padding, float("-inf"))
        scores = th.cat([(q * k_ego).sum(dim=-1, keepdim=True), scores_rows], dim=-1) * d ** -0.5
        weights = th.softmax(scores, dim=-1)
        w_rows = weights[:, 1:]
        if self.attention_kernel == "folded":  # Σ w (a_v row + c_v) = a_v (Σ w row) + (Σ w) c_v
            mixed_rows = F.linear(th.einsum("br,brf->bf", w_rows, rows), a_v) + w_rows.sum(-1, keepdim=True) * c_v
        else:
            mixed_rows = th.einsum("br,brd->bd", w_rows, F.linear(rows, a_v, c_v))
        mixed = weights[:, :1] * v_ego + mixed_rows
        h = layer.norm1(ego + layer.dropout1(layer.self_attn.out_proj(mixed)))
        ff = layer.linear2(layer.dropout(layer.activation(layer.linear1(h))))
        return layer.norm2(h + layer.dropout2(ff))

    def forward(self, x: th.Tensor) -> th.Tensor:
        """:param x: batch of x_t, shape (B, layout.size)"""
        o, u, omega = self.layout.split(x)
        parts = [self.ego_summary(o)]
        if self.action_proj is not None and u is not None:
            parts.append(self.action_proj(u.flatten(1)))
        if self.delay_proj is not None and omega is not None:
            parts.append(self.delay_proj(omega.unsqueeze(-1)))
        return self.out(th.cat(parts, dim=-1))


ENCODERS: dict[str, type[BaseFeaturesExtractor]] = {
    "mlp": MLPEncoder,
    "gru": GRUEncoder,
    "transformer": TransformerEncoder,
    "none": FlattenExtractor,
}


def check_encoder(encoder: str) -> str:
    """Return ``encoder`` or raise ``ValueError`` naming the allowed ones."""
    if encoder not in ENCODERS:
        raise ValueError(f"unknown encoder {encoder!r}; allowed encoders: {', '.join(ENCODERS)}")
    return encoder


def policy_kwargs_for(encoder: str, layout: AugmentedLayout) -> dict[str, Any]:
    """SB3 ``policy_kwargs`` that put ``encoder`` in front of SAC's actor and critics.

    :param encoder: one of ``ENCODERS`` ("none" gives ``{}``, SB3's default FlattenExtractor)
    :param layout: layout of x_t (view, Ω_max, o_t shape, action dim)
    :return: JSON-friendly dict (the extractor class aside)
    :raises ValueError: unknown encoder
    """
    check_encoder(encoder)
    if encoder == "none":
        return {}
    return {
        "features_extractor_class": ENCODERS[encoder],
        "features_extractor_kwargs": {
            "view": layout.view,
            "max_delay": layout.max_delay,
            "obs_shape": tuple(layout.obs_shape),
            "action_dim": layout.action_dim,
        },
    }
