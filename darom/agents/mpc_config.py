"""Every parameter of the MPC baseline (:mod:`darom.agents.mpc`), with units, checked on construction."""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from darom import spec


@dataclass(frozen=True)
class MPCConfig:
    """Every parameter of the MPC (units in brackets).

    :param horizon: N, planning steps (>= 1)
    :param plan_dt: τ, planning step [s]; a positive multiple of Δt = 0.1 s
    :param v_ref: reference speed [m/s], in (0, v_max]
    :param v_max: ego speed cap [m/s] (the env's 32 m/s)
    :param a_bound: acceleration bound [m/s²], in (0, 5]
    :param w_speed: weight of (v_k - v_ref)² (>= 0)
    :param w_accel: weight of a_k² (>= 0)
    :param w_jerk: weight of (a_k - a_{k-1})² (>= 0)
    :param w_gap: weight of the squared safe-gap violation (>= 0)
    :param w_saturation: weight of the squared requested speed v_k + a_k τ outside [0, v_max],
        which keeps the gradient alive where the speed clips (>= 0)
    :param safe_gap: static part of the minimum safe bumper gap [m] (>= 0)
    :param time_headway: speed-proportional part of the safe gap [s] (>= 0)
    :param merge_steps: planning steps m at which a merge may start (distinct, in [0, N-1])
    :param merge_zone_start_x: pre-merge / merge-zone boundary [m]
    :param dead_end_x: end of the acceleration lane [m] (> merge_zone_start_x)
    :param stop_margin: how far before the dead end the ego must stop [m] (>= 0)
    :param w_dead_end: weight of the squared overshoot past the stop point (>= 0)
    :param merge_bonus: cost of one planning interval in lane 0 in the merge zone (>= 0)
    :param urgency_gain: growth of that cost toward the dead end (>= 0)
    :param max_iter: L-BFGS-B iterations per sequence (>= 1)
    :param pgtol: L-BFGS-B projected-gradient tolerance (> 0)
    :param ego_motion: correct the delayed rows with the ego's own motion since they were
        measured (:func:`darom.delay.compensation.compensate_delay`); False = the paper's rule
    """

    horizon: int = 10
    plan_dt: float = 0.5
    v_ref: float = 30.0
    v_max: float = 32.0
    a_bound: float = spec.MAX_ACCEL
    w_speed: float = 1.0
    w_accel: float = 0.2
    w_jerk: float = 0.2
    w_gap: float = 100.0
    w_saturation: float = 10.0
    safe_gap: float = 4.0
    time_headway: float = 0.6
    merge_steps: tuple[int, ...] = (0, 1, 2, 4, 6)
    merge_zone_start_x: float = 150.0
    dead_end_x: float = spec.MERGE_END_X
    stop_margin: float = 3.0
    w_dead_end: float = 100.0
    merge_bonus: float = 150.0
    urgency_gain: float = 2.0
    max_iter: int = 40
    pgtol: float = 1e-3
    ego_motion: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.ego_motion, bool):
            raise ValueError(f"MPCConfig.ego_motion = {self.ego_motion!r} must be True or False")
        inf = math.inf
        # field: (low, high, low inclusive)
        ranges = {"horizon": (1, 200, True), "plan_dt": (0.0, 5.0, False),
                  "v_ref": (0.0, self.v_max, False), "v_max": (0.0, 100.0, False),
                  "a_bound": (0.0, spec.MAX_ACCEL, False), "max_iter": (1, 10_000, True),
                  "pgtol": (0.0, inf, False)}
        for name in ("w_speed", "w_accel", "w_jerk", "w_gap", "w_saturation", "safe_gap", "time_headway",
                     "stop_margin", "w_dead_end", "merge_bonus", "urgency_gain"):
            ranges[name] = (0.0, inf, True)
        for name, (lo, hi, lo_incl) in ranges.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"MPCConfig.{name} = {value!r} must be a finite number")
            if name in ("horizon", "max_iter") and int(value) != value:
                raise ValueError(f"MPCConfig.{name} = {value!r} must be an integer")
            if not ((value >= lo if lo_incl else value > lo) and value <= hi):
                bracket = "[" if lo_incl else "("
                raise ValueError(f"MPCConfig.{name} = {value!r} out of range; allowed {bracket}{lo}, {hi}]")
        steps = round(self.plan_dt / spec.DT)
        if steps < 1 or abs(steps * spec.DT - self.plan_dt) > 1e-9:
            raise ValueError(f"MPCConfig.plan_dt = {self.plan_dt!r} must be a positive multiple of Δt = {spec.DT} s")
        m = tuple(self.merge_steps) if isinstance(self.merge_steps, (tuple, list)) else None
        if (not m or len(set(m)) != len(m)
                or any(isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k < self.horizon
                       for k in m)):
            raise ValueError(f"MPCConfig.merge_steps = {self.merge_steps!r}: need distinct integers in "
                             f"[0, horizon - 1 = {self.horizon - 1}], at least one")
        object.__setattr__(self, "merge_steps", tuple(sorted(int(k) for k in m)))
        if not self.dead_end_x > self.merge_zone_start_x:
            raise ValueError(f"MPCConfig.dead_end_x = {self.dead_end_x!r} must exceed "
                             f"merge_zone_start_x = {self.merge_zone_start_x!r}")

    @classmethod
    def from_any(cls, config: "MPCConfig | dict[str, Any] | None") -> "MPCConfig":
        """An MPCConfig from None (defaults), a dict of overrides, or an MPCConfig.

        :param config: the configuration; unknown dict keys raise ``ValueError``
        """
        if config is None:
            return cls()
        if isinstance(config, cls):
            return config
        if isinstance(config, dict):
            allowed = [f.name for f in fields(cls)]
            unknown = sorted(set(config) - set(allowed))
            if unknown:
                raise ValueError(f"unknown MPCConfig field(s) {unknown}; allowed: {', '.join(allowed)}")
            return cls(**config)
        raise ValueError(f"config must be an MPCConfig, a dict or None, got {type(config).__name__}")
