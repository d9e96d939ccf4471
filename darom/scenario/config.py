"""The configuration dict of :class:`darom.scenario.env.OnRampMergeEnv` (highway-env style).

:func:`default_config` lists every key with its unit; :func:`merge_config`
overlays user overrides, recursing into nested dicts (``reward``,
``reward.events``, ``reward_weights``) and replacing ``profile_lanes`` as a
whole. Unknown keys raise ``ValueError`` naming the allowed ones.

Roads (:data:`ROADS`, config key ``road``). A road is the set of keys that say how the traffic
around the ego came about (``warmup_s``, ``settle_max_s``, ``warm_start``); ``road`` picks a named
set, and keys given beside it win over the set:

* ``"paper"`` (the default): the authors' release. Traffic starts at t = 0 on an empty road and
  the ego enters at t = 10 s; every reset replays those 10 s with a SUMO seed drawn from the
  episode seed, so every episode has its own traffic. The paper's tables were computed here.
* ``"steady"``: this package's extension beyond the paper. The ego enters after 120-130 s, when
  the merge section holds its steady-state traffic (``docs/steady_road_study.md``); resets restore
  one of ``warm_state_buckets`` saved warm states (:mod:`darom.scenario.warmstate`), training
  episodes from buckets 0..B-1, table (evaluation) episodes from B..2B-1 and the in-training
  selection episodes from 2B..3B-1 (``warm_state_split``, :func:`split_buckets`): three disjoint sets
  of warm-state realisations.
"""
from __future__ import annotations

import copy
import os
from typing import Any, Mapping

from darom.scenario.reward import DEFAULT_REWARD_PARAMS, DEFAULT_WEIGHTS
from darom.validation import check_bool, check_choice, check_number

COLLISION_ACTIONS: tuple[str, ...] = ("remove", "warn")
BACKENDS: tuple[str, ...] = ("auto", "libsumo", "traci")
RELEASE_WARMUP_S: float = 10.0  # s, the release's warm-up, counted in its 200 s episode limit
WARM_STARTS: tuple[str, ...] = ("replay", "restore")
WARM_STATE_SPLITS: tuple[str, ...] = ("train", "heldout", "selection")  # buckets 0..B-1, B..2B-1, 2B..3B-1
# road -> the keys it sets (see the module docstring); "paper" equals default_config's values
ROADS: dict[str, dict[str, Any]] = {
    "paper": {"warmup_s": RELEASE_WARMUP_S, "settle_max_s": 0.0, "warm_start": "replay"},
    "steady": {"warmup_s": 120.0, "settle_max_s": 10.0, "warm_start": "restore"},
}
_REPLACED_WHOLE = frozenset({"profile_lanes", "demand_vph", "sumo_options"})


def default_config() -> dict[str, Any]:
    """A fresh copy of the default configuration (units in the comments)."""
    return {
        "road": "paper",               # a named set of the next three keys (ROADS): "paper" or "steady"
        "warmup_s": RELEASE_WARMUP_S,  # s, traffic from an empty road before the ego enters (release: 10 s)
        "settle_max_s": 0.0,           # s, extra settling after warmup_s, drawn U{0, Δt, .., settle_max_s} per episode
        "warm_start": "replay",        # "replay": every reset replays the warm-up, SUMO seed from the episode
                                       # seed; "restore": load one of warm_state_buckets saved warm states
        "warm_state_split": "train",   # "restore" only: buckets 0..B-1 ("train"), B..2B-1 ("heldout", the
                                       # tables' episodes: darom.experiments.episodes.run_episodes) or
                                       # 2B..3B-1 ("selection", the in-training model selection's)
        "settle_state_every_s": 2.0,   # s, a saved state every this much settling: a reset replays < this
        "warm_state_buckets": 64,      # distinct warm states per scenario; the episode seed picks one
        "warm_state_cache": True,      # restore warm states from disk (False: replay the warm-up every reset)
        "warm_state_dir": None,        # None: $DAROM_WARM_STATE_DIR or ~/.cache/darom/warm-states
        "ego_time_limit_s": 190.0,     # s the ego may drive from its entry (the release's 200 s counted its 10 s warm-up)
        "speed_limit": 60.0,           # m/s on every lane (the release's network); None: the network file's 30
        "emergency_stop_terminates": True,  # an emergency stop ends the episode ("no_merge"), as the release
        "timeout_terminates": False,   # the time limit as a terminal transition (False: truncated, bootstrapped,
                                       # as SB3 treats the release's truncation)
        "idle_limit_s": 0.0,           # s standing still (v < 0.1 m/s) that ends the episode as a timeout
                                       # ("no_merge", terminal); 0: never (paper). A training-only key: see presets
        "obs_radius": 50.0,            # m, observation radius around the ego's front bumper
        "ego_depart_speed": 10.0,      # m/s, ego speed when it enters the ramp
        "ego_max_speed": 32.0,         # m/s, cap on the ego's commanded speed
        "ego_max_accel": 5.0,          # m/s², |a_lk| clip (and ego accel/decel)
        "lane_change_duration": 0.1,   # s, duration passed to vehicle.changeLane
        "emergency_stop_tolerance": 0.01,  # m/s, speed drop beyond ego_max_accel·Δt that counts as an emergency stop
        "demand_vph": None,            # None: the difficulty's flows; else 5 values, vph per mainline lane 0..4
        "depart_speed": 8.83,          # m/s, mainline departSpeed (release)
        "profile_lanes": {"aggressive": [1], "cooperative": [2]},  # profile -> mainline lane indices
        "collision_action": "remove",  # SUMO --collision.action: "remove" or "warn"
        "data_file": None,             # None: data/ngsim_us101_demand.json; else a JSON file with its keys
        "sumo_options": [],            # extra SUMO command-line options (list of str)
        "backend": "auto",             # "libsumo" (in-process, one per process), "traci" (a SUMO subprocess),
                                       # "auto": libsumo when this process's is free, else TraCI
        "reward": copy.deepcopy(DEFAULT_REWARD_PARAMS),   # constants of darom.scenario.reward
        "reward_weights": dict(DEFAULT_WEIGHTS),          # w_k per component (0.1 = the release's scale)
        "render_px_per_m": 2.0,        # px/m along x in render() frames
        "render_lane_px": 10,          # px per lane width (3.2 m) across
    }


def _merge(base: dict[str, Any], override: Mapping[str, Any], where: str) -> dict[str, Any]:
    for key, value in override.items():
        if key not in base:
            raise ValueError(f"unknown config key {where}{key!r}; allowed: {', '.join(sorted(base))}")
        if isinstance(base[key], dict) and key not in _REPLACED_WHOLE:
            if not isinstance(value, Mapping):
                raise ValueError(f"config key {where}{key!r} must be a dict, got {type(value).__name__}")
            base[key] = _merge(base[key], value, f"{where}{key}.")
        else:
            base[key] = copy.deepcopy(value)
    return base


def _renamed(override: Mapping[str, Any]) -> Mapping[str, Any]:
    """The old key ``episode_limit_s`` (the release's limit, its 10 s warm-up included) as
    ``ego_time_limit_s`` = ``episode_limit_s`` − 10 s: configs and cached runs that name it keep working."""
    if "episode_limit_s" not in override:
        return override
    if "ego_time_limit_s" in override:
        raise ValueError("config keys 'episode_limit_s' (old) and 'ego_time_limit_s' given together: give one")
    old = check_number("config 'episode_limit_s' (the release's limit, its 10 s warm-up included)",
                       override["episode_limit_s"], low=0, low_open=True)
    if not old > RELEASE_WARMUP_S:
        raise ValueError(f"episode_limit_s ({old}) must exceed the release's warm-up ({RELEASE_WARMUP_S} s): "
                         f"the ego gets episode_limit_s - {RELEASE_WARMUP_S} s (ego_time_limit_s)")
    rest = {k: v for k, v in override.items() if k != "episode_limit_s"}
    return {**rest, "ego_time_limit_s": old - RELEASE_WARMUP_S}


def merge_config(override: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """:func:`default_config` with ``override`` merged in and checked.

    :param override: keys to change (nested dicts are merged key by key)
    :raises ValueError: unknown key or a bad value
    """
    cfg = default_config()
    if override:
        if not isinstance(override, Mapping):
            raise ValueError(f"config must be a dict, got {type(override).__name__}")
        override = _renamed(override)
        road = override.get("road", cfg["road"])
        check_choice("road", road, tuple(ROADS))
        cfg.update(ROADS[road])  # the road's set first, then every key the user gave beside it
        cfg = _merge(cfg, override, "")
    _check(cfg)
    return cfg


# Range of every numeric key: keyword arguments of darom.validation.check_number.
NUMBER_KEYS: dict[str, dict[str, Any]] = {
    "warmup_s": dict(low=0, low_open=True),
    "ego_time_limit_s": dict(low=0, low_open=True),
    "obs_radius": dict(low=0, low_open=True),
    "ego_depart_speed": dict(low=0),
    "ego_max_speed": dict(low=0, low_open=True),
    "ego_max_accel": dict(low=0, low_open=True),
    "lane_change_duration": dict(low=0),  # 0: the release's
    "emergency_stop_tolerance": dict(low=0),
    "depart_speed": dict(low=0),
    "render_px_per_m": dict(low=0, low_open=True),
    "render_lane_px": dict(integer=True, low=1),
    "settle_max_s": dict(low=0),
    "settle_state_every_s": dict(low=0, low_open=True),
    "warm_state_buckets": dict(integer=True, low=1),
    "idle_limit_s": dict(low=0),
}
BOOL_KEYS: tuple[str, ...] = ("warm_state_cache", "emergency_stop_terminates", "timeout_terminates")
# Keys checked by their own rule in _check (every key of default_config is in one of the two).
OTHER_KEYS: tuple[str, ...] = ("road", "warm_start", "warm_state_split", "demand_vph", "profile_lanes", "collision_action", "data_file", "sumo_options",
                               "reward", "reward_weights", "backend", "speed_limit", "warm_state_dir")


def _check(cfg: dict[str, Any]) -> None:
    """Types and ranges of every key; ``ValueError`` names the key, the value and what is allowed."""
    for key, limits in NUMBER_KEYS.items():
        check_number(f"config {key!r}", cfg[key], **limits)
    for key in BOOL_KEYS:
        check_bool(f"config {key!r}", cfg[key])
    check_choice("collision_action", cfg["collision_action"], COLLISION_ACTIONS)
    check_choice("backend", cfg["backend"], BACKENDS)
    check_choice("road", cfg["road"], tuple(ROADS))
    check_choice("warm_start", cfg["warm_start"], WARM_STARTS)
    check_choice("warm_state_split", cfg["warm_state_split"], WARM_STATE_SPLITS)
    if cfg["speed_limit"] is not None:
        check_number("config 'speed_limit' (m/s, or None)", cfg["speed_limit"], low=0, low_open=True)
    if cfg["warm_state_dir"] is not None and not isinstance(cfg["warm_state_dir"], (str, os.PathLike)):
        raise ValueError(f"warm_state_dir must be None or a folder path, got {cfg['warm_state_dir']!r}")
    demand = cfg["demand_vph"]
    if demand is not None:
        if not isinstance(demand, (list, tuple)) or len(demand) != 5:
            raise ValueError(f"demand_vph needs 5 values (vph per mainline lane), got {demand!r}")
        for v in demand:
            check_number("config 'demand_vph' entry (vph)", v, low=0, high=3600)
    lanes = cfg["profile_lanes"]
    if not isinstance(lanes, Mapping) or not all(
            isinstance(v, (list, tuple)) and all(isinstance(i, int) and not isinstance(i, bool) for i in v)
            for v in lanes.values()):
        raise ValueError(f"profile_lanes must map a driver profile to a list of lane indices, got {lanes!r}")
    if cfg["data_file"] is not None and not (isinstance(cfg["data_file"], str) and os.path.isfile(cfg["data_file"])):
        raise ValueError(f"data_file must be None or an existing JSON file, got {cfg['data_file']!r}")
    if not isinstance(cfg["sumo_options"], (list, tuple)) or not all(isinstance(o, str) for o in cfg["sumo_options"]):
        raise ValueError(f"sumo_options must be a list of str, got {cfg['sumo_options']!r}")
    for key, value in cfg["reward"].items():
        if key != "events":
            check_number(f"config 'reward.{key}'", value)
    for key, value in cfg["reward"]["events"].items():
        check_number(f"config 'reward.events.{key}'", value)
    for key, value in cfg["reward_weights"].items():
        check_number(f"config 'reward_weights.{key}'", value)


def split_buckets(split: str, buckets: int) -> range:
    """The warm-state buckets of a ``warm_state_split`` (B = ``buckets``): ``"train"`` 0..B-1,
    ``"heldout"`` (the tables' episodes) B..2B-1, ``"selection"`` (the in-training model selection's)
    2B..3B-1; an episode seed picks one of them (:meth:`darom.scenario.env.OnRampMergeEnv.reset`)."""
    check_choice("warm_state_split", split, WARM_STATE_SPLITS)
    first = WARM_STATE_SPLITS.index(split) * int(buckets)
    return range(first, first + int(buckets))


def heldout_config(env_config: Mapping[str, Any] | None) -> dict[str, Any]:
    """``env_config`` for evaluation episodes: on a ``"restore"`` road they come from warm-state buckets
    B..2B-1, never those of training (``warm_state_split`` = ``"heldout"`` unless given).

    :param env_config: env config overrides (``None``: the defaults)
    """
    return {"warm_state_split": "heldout", **(env_config or {})}
