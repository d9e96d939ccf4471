"""Mainline demand, driver profiles and the SUMO route file of one scenario.

Demand (vehicles per hour per mainline lane) and the driver-profile ranges come
from ``data/ngsim_us101_demand.json`` (the paper's
NGSIM US-101 derived figures, with their provenance). Each mainline lane i gets
one ``probability`` flow ``f_i`` (insertion chance vph / 3600 per second,
departSpeed 8.83 m/s) of the vType ``mainline``; the ego is one vehicle of vType
``ego`` on route ``r_ego``, which the env adds through TraCI once the road is warm. All randomness of SUMO
(insertion, speed factors) comes from its ``--seed``; the driver profiles are
sampled per vehicle at departure from the environment's numpy Generator.

``mainline`` vType (release values): length 5 m, accel 5 m/s², decel 5 m/s²,
sigma 0, maxSpeed 60 m/s (so the 30 m/s speed limit times SUMO's default speed
factor, N(1, 0.1) clipped to [0.2, 2], sets the desired speed of unprofiled
drivers), lcKeepRight 0, lcSpeedGainRight 0, lcOvertakeRight 0.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

import darom
from darom.scenario.network import EGO_ROUTE, MAINLINE_ROUTE
from darom.spec import N_MAINLINE_LANES, VEHICLE_LENGTH
from darom.utils import atomic_write_text
from darom.validation import check_choice

DIFFICULTIES: tuple[str, ...] = ("easy", "medium", "hard")
DATA_DIR: Path = Path(darom.__file__).resolve().parent / "data"  # the package's data (symlink to data/ in a checkout)
DEMAND_FILE: Path = DATA_DIR / "ngsim_us101_demand.json"
EGO_ID: str = "ego"
FLOW_PREFIX: str = "f_"
MAINLINE_TYPE: str = "mainline"
EGO_TYPE: str = "ego"
EGO_ROUTE_ID: str = "r_ego"
FLOW_END_S: float = 36000.0  # s, flows never run out within an episode


def load_demand_data(path: str | os.PathLike | None = None) -> dict[str, Any]:
    """Read the demand data file (default ``data/ngsim_us101_demand.json``).

    :param path: another file with the same keys
    :raises FileNotFoundError: the file does not exist
    """
    p = Path(path) if path is not None else DEMAND_FILE
    if not p.is_file():
        raise FileNotFoundError(f"demand data file {p} not found (expected data/ngsim_us101_demand.json)")
    with open(p, encoding="utf-8") as fh:
        return json.load(fh)


def check_difficulty(difficulty: str) -> str:
    """Return ``difficulty`` (one of :data:`DIFFICULTIES`) or raise ``ValueError`` naming the allowed ones."""
    return check_choice("difficulty", difficulty, DIFFICULTIES)


def lane_demand(difficulty: str, data: Mapping[str, Any] | None = None) -> list[float]:
    """Per-lane mainline demand (vph) of a difficulty, index 0 = rightmost lane (paper lane 1).

    :param difficulty: "easy", "medium" or "hard"
    :param data: the demand data (default: :func:`load_demand_data`)
    """
    check_difficulty(difficulty)
    data = load_demand_data() if data is None else data
    return [float(v) for v in data["demand_vph"][difficulty]]


@dataclass(frozen=True)
class DriverProfile:
    """A driver profile of the paper: tau ~ U(tau_s), maxSpeed ~ U(max_speed_mps).

    :param name: "aggressive" or "cooperative"
    :param tau_s: (low, high) of the minimum time headway tau (s)
    :param max_speed_mps: (low, high) of the maximum speed (m/s)
    :param speed_mode: SUMO speedMode to set (32 = all checks off), or None to keep the default
    """

    name: str
    tau_s: tuple[float, float]
    max_speed_mps: tuple[float, float]
    speed_mode: int | None = None

    def sample(self, rng: np.random.Generator) -> tuple[float, float]:
        """Draw (tau (s), maxSpeed (m/s)) for one vehicle from ``rng``."""
        tau = float(rng.uniform(*self.tau_s))
        max_speed = float(rng.uniform(*self.max_speed_mps))
        return tau, max_speed


def driver_profiles(data: Mapping[str, Any] | None = None) -> dict[str, DriverProfile]:
    """The driver profiles of the data file, by name."""
    data = load_demand_data() if data is None else data
    out = {}
    for name, spec in data["driver_profiles"].items():
        mode = spec.get("speed_mode")
        out[name] = DriverProfile(name, tuple(spec["tau_s"]), tuple(spec["max_speed_mps"]),
                                  None if mode is None else int(mode))
    return out


def flow_profiles(profile_lanes: Mapping[str, Sequence[int]],
                  profiles: Mapping[str, DriverProfile]) -> dict[str, DriverProfile]:
    """Flow id -> profile from a mapping profile name -> mainline lane indices.

    :param profile_lanes: e.g. {"aggressive": [1], "cooperative": [2]} (the release's choice)
    :param profiles: the available profiles by name
    :raises ValueError: unknown profile, lane outside 0..4, or a lane given two profiles
    """
    out: dict[str, DriverProfile] = {}
    for name, lanes in profile_lanes.items():
        check_choice("driver profile", name, tuple(profiles))
        for lane in lanes:
            if not (isinstance(lane, (int, np.integer)) and 0 <= lane < N_MAINLINE_LANES):
                raise ValueError(f"profile lane {lane!r} for {name!r} is not a mainline lane index 0..{N_MAINLINE_LANES - 1}")
            flow = f"{FLOW_PREFIX}{int(lane)}"
            if flow in out:
                raise ValueError(f"mainline lane {lane} is given two profiles ({out[flow].name!r} and {name!r})")
            out[flow] = profiles[name]
    return out


def route_xml(lane_vph: Sequence[float], warmup_s: float | None, depart_speed: float = 8.83,
              ego_depart_speed: float = 10.0, ego_max_speed: float = 32.0,
              ego_accel: float = 5.0) -> str:
    """The SUMO route file: vTypes, the five mainline flows and the ego.

    :param lane_vph: demand of mainline lanes 0..4 (vph)
    :param warmup_s: ego departure time (s); None: no ego vehicle in the file (the env adds it
        through TraCI once the road is warm; its vType and route ``r_ego`` are still defined)
    :param depart_speed: mainline departSpeed (m/s)
    :param ego_depart_speed: ego departSpeed (m/s)
    :param ego_max_speed: ego vType maxSpeed (m/s; the env also caps the commanded speed)
    :param ego_accel: ego accel and decel (m/s²)
    """
    if len(lane_vph) != N_MAINLINE_LANES:
        raise ValueError(f"lane_vph needs {N_MAINLINE_LANES} values (one per mainline lane), got {len(lane_vph)}")
    for v in lane_vph:
        if not (np.isfinite(v) and 0.0 <= v <= 3600.0):
            raise ValueError(f"lane demand {v!r} vph is outside [0, 3600]")
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        "<!-- generated by darom.scenario.demand.route_xml -->",
        "<routes>",
        f'    <vType id="{MAINLINE_TYPE}" length="{VEHICLE_LENGTH}" accel="5" decel="5" sigma="0" maxSpeed="60"'
        ' lcKeepRight="0" lcSpeedGainRight="0" lcOvertakeRight="0"/>',
        f'    <vType id="{EGO_TYPE}" length="{VEHICLE_LENGTH}" accel="{ego_accel}" decel="{ego_accel}" sigma="0"'
        f' maxSpeed="{ego_max_speed}" speedFactor="1" color="1,0,0"/>',
        f'    <route id="r_main" edges="{" ".join(MAINLINE_ROUTE)}"/>',
        f'    <route id="{EGO_ROUTE_ID}" edges="{" ".join(EGO_ROUTE)}"/>',
    ]
    for lane, vph in enumerate(lane_vph):
        if vph <= 0:
            continue
        lines.append(
            f'    <flow id="{FLOW_PREFIX}{lane}" type="{MAINLINE_TYPE}" route="r_main" begin="0" end="{FLOW_END_S}"'
            f' probability="{vph / 3600.0:.6f}" departLane="{lane}" departSpeed="{depart_speed}"/>'
        )
    if warmup_s is not None:
        lines.append(
            f'    <vehicle id="{EGO_ID}" type="{EGO_TYPE}" route="{EGO_ROUTE_ID}" depart="{warmup_s}" departLane="0"'
            f' departSpeed="{ego_depart_speed}"/>'
        )
    lines.append("</routes>")
    return "\n".join(lines) + "\n"


def write_route_file(path: str | os.PathLike, lane_vph: Sequence[float], warmup_s: float, **kwargs: Any) -> Path:
    """Write :func:`route_xml` atomically to ``path``; kwargs as :func:`route_xml`."""
    return atomic_write_text(path, route_xml(lane_vph, warmup_s, **kwargs))
