"""Delay compensation of the merge observation: the one place of the paper's rule.

The received observation o_t (layout of :mod:`darom.spec`) has its ego row 0
[x, y, v] current (never delayed) and neighbour rows [dx, dy, dv] measured at
step t - ω_t relative to the ego *as it was then*. The paper moves every
neighbour forward at constant relative speed over the ω_t stale steps:

    x̂ = dx + dv · ω_t · Δt,   dy and dv unchanged            (paper rule)

(Linear State Predictor, MPC and, in the code release, the safety controller).
That is exact only while the ego itself keeps its lane and speed. With the ego
row of step t - ω_t known (``ego_past`` = [x', y', v'], which the safety
controller and the MPC keep), the named option ``ego_motion`` instead takes
each neighbour's absolute state then, drives it on at its measured speed
v' + dv, and expresses it relative to the ego now ([x, y, v] = row 0):

    x̂ = x' + dx + (v' + dv) · ω_t · Δt - x,   ŷ = dy + y' - y,   v̂ = dv + v' - v

Both agree when the ego kept its lane and speed; only the second reads the
lanes right in the ω_t steps after an ego lane change. Padding rows (all zero)
and the ego row are returned unchanged.

Used by :func:`darom.scenario.observation.linear_predictor` (the ablation
view, paper rule), :func:`darom.agents.safety.estimate_neighbours` and
:func:`darom.agents.mpc.perceive`.
"""
from __future__ import annotations

import numpy as np

from darom.spec import COL_V, COL_X, COL_Y, DT, EGO_ROW, N_ROWS


def compensate_delay(o: np.ndarray, omega: int | float | np.ndarray, dt: float = DT,
                     ego_past: np.ndarray | None = None) -> np.ndarray:
    """ô_t: the neighbours' estimated state now, relative to the ego now.

    :param o: received observation(s) o_t of shape (..., N_ROWS, 3)
    :param omega: ω_t, the age of the neighbour rows in steps (>= 0), scalar or one per leading index
    :param dt: Δt (s)
    :param ego_past: the ego row [x', y', v'] at step t - ω_t (shape (..., 3)) for the ego-motion
        correction; None = the paper rule
    :returns: a corrected copy of ``o`` (same dtype)
    :raises ValueError: bad shape, negative or non-finite ω_t or ego_past
    """
    o = np.asarray(o)
    if o.ndim < 2 or o.shape[-2:] != (N_ROWS, 3):
        raise ValueError(f"observation shape {o.shape} is not (..., {N_ROWS}, 3)")
    omega_arr = np.asarray(omega, dtype=np.float64)
    if not np.all(np.isfinite(omega_arr)) or np.any(omega_arr < 0):
        raise ValueError(f"omega (ω_t) must be finite and >= 0, got {omega!r}")
    out = o.copy()
    neigh = out[..., EGO_ROW + 1:, :]
    real = np.any(neigh != 0, axis=-1)
    lag = (omega_arr * dt)[..., None]  # s, one per observation
    dx, dy, dv = (neigh[..., c].astype(np.float64) for c in (COL_X, COL_Y, COL_V))
    if ego_past is None:
        new = (dx + dv * lag, dy, dv)
    else:
        past = np.asarray(ego_past, dtype=np.float64)
        if past.shape[-1:] != (3,) or not np.all(np.isfinite(past)):
            raise ValueError(f"ego_past must be finite ego row(s) [x, y, v], got {ego_past!r}")
        now = out[..., EGO_ROW, :].astype(np.float64)
        shift = past - now  # ego then minus ego now: [x' - x, y' - y, v' - v]
        new = (dx + shift[..., None, 0] + (past[..., None, 2] + dv) * lag,
               dy + shift[..., None, 1], dv + shift[..., None, 2])
    for col, value in zip((COL_X, COL_Y, COL_V), new):
        neigh[..., col] = np.where(real, value, neigh[..., col])
    return out
