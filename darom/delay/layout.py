"""Where o_t, u_t and ω_t sit in the flat augmented state x_t.

The random-delay wrapper emits ``x_t = concat(o_t.ravel(), u_t.ravel(), [ω_t])``
as one float32 vector, with the action buffer u_t of shape (K, action_dim),
u_t[0] the newest action a_(t-1), and K = Ω_max. Ablation views drop parts:

==================== ===== ===== =====
view                 o_t   u_t   ω_t
==================== ===== ===== =====
``full``             yes   yes   yes
``delayed_only``     yes   no    no
``delay``            yes   no    yes
``actions``          yes   yes   no
``linear_predictor`` ô_t   no    no
==================== ===== ===== =====

Encoders, the safety controller and the MPC read x_t only through
:class:`AugmentedLayout`, never through hard-coded offsets.
"""
from __future__ import annotations

from dataclasses import dataclass
from math import prod
from typing import Any

import numpy as np

VIEWS: tuple[str, ...] = ("full", "delayed_only", "delay", "actions", "linear_predictor")
_HAS_ACTIONS = {"full", "actions"}
_HAS_DELAY = {"full", "delay"}


def check_view(view: str) -> str:
    """Return ``view`` or raise ``ValueError`` naming the allowed views."""
    if view not in VIEWS:
        raise ValueError(f"unknown view {view!r}; allowed views: {', '.join(VIEWS)}")
    return view


@dataclass(frozen=True)
class AugmentedLayout:
    """Layout of the flat augmented state x_t = (o_t, u_t, ω_t).

    :param obs_shape: shape of one (undelayed) observation s_t, e.g. (31, 3)
    :param action_dim: dimension of an action a_t
    :param max_delay: Ω_max in steps, also the buffer length K
    :param view: which parts are present (see module docstring)
    """

    obs_shape: tuple[int, ...]
    action_dim: int
    max_delay: int
    view: str = "full"

    def __post_init__(self) -> None:
        check_view(self.view)
        object.__setattr__(self, "obs_shape", tuple(int(s) for s in self.obs_shape))

    @property
    def has_actions(self) -> bool:
        """Whether the action buffer u_t is part of x_t."""
        return self.view in _HAS_ACTIONS

    @property
    def has_delay(self) -> bool:
        """Whether the delay ω_t is part of x_t."""
        return self.view in _HAS_DELAY

    @property
    def buffer_len(self) -> int:
        """K, the action buffer length (= Ω_max)."""
        return self.max_delay

    @property
    def obs_size(self) -> int:
        return prod(self.obs_shape)

    @property
    def actions_size(self) -> int:
        return self.buffer_len * self.action_dim if self.has_actions else 0

    @property
    def size(self) -> int:
        """Length of the flat vector x_t."""
        return self.obs_size + self.actions_size + int(self.has_delay)

    @property
    def obs_slice(self) -> slice:
        return slice(0, self.obs_size)

    @property
    def actions_slice(self) -> slice:
        return slice(self.obs_size, self.obs_size + self.actions_size)

    @property
    def delay_slice(self) -> slice:
        start = self.obs_size + self.actions_size
        return slice(start, start + int(self.has_delay))

    def split(self, x: Any) -> tuple[Any, Any | None, Any | None]:
        """Split x_t (numpy or torch, any leading batch dims) into (o_t, u_t, ω_t).

        :return: o of shape ``(*batch, *obs_shape)``; u of shape ``(*batch, K, action_dim)``
            or None when the view has no buffer; ω of shape ``(*batch,)`` or None.
        """
        if x.shape[-1] != self.size:
            raise ValueError(f"expected a flat augmented state of size {self.size} for view "
                             f"{self.view!r}, got trailing dimension {x.shape[-1]}")
        batch = tuple(x.shape[:-1])
        o = x[..., self.obs_slice].reshape(*batch, *self.obs_shape)
        u = (x[..., self.actions_slice].reshape(*batch, self.buffer_len, self.action_dim)
             if self.has_actions else None)
        omega = x[..., self.delay_slice.start] if self.has_delay else None
        return o, u, omega

    def join(self, o: np.ndarray, u: np.ndarray | None = None,
             omega: float | None = None) -> np.ndarray:
        """Build the flat float32 x_t of this view from its parts (inverse of :meth:`split`)."""
        parts = [np.asarray(o, dtype=np.float32).reshape(-1)]
        if self.has_actions:
            if u is None:
                raise ValueError(f"view {self.view!r} needs the action buffer u")
            parts.append(np.asarray(u, dtype=np.float32).reshape(-1))
        if self.has_delay:
            if omega is None:
                raise ValueError(f"view {self.view!r} needs the delay ω")
            parts.append(np.asarray([omega], dtype=np.float32))
        x = np.concatenate(parts)
        if x.shape[0] != self.size:
            raise ValueError(f"parts give {x.shape[0]} values, layout expects {self.size}")
        return x
