"""Derive lane-level demand and desired-speed ranges from an NGSIM trajectory CSV.

The paper takes the mainline demand per lane (vph) and the surrounding drivers'
desired maximum speeds from NGSIM US-101. NGSIM cannot be downloaded here, so
the shipped figures (``data/ngsim_us101_demand.json``) are the paper's; this
module is the derivation itself, for anyone who has the data:

* input: an NGSIM trajectory CSV with its standard columns (Vehicle_ID,
  Frame_ID, Total_Frames, Global_Time, Local_X, Local_Y, ..., v_Vel, v_Acc,
  Lane_ID, ...): feet, ft/s, ms; extra columns are ignored;
* lane demand: vehicles crossing a reference station ``Local_Y = station_ft``
  (between two consecutive frames of one vehicle, Frame_ID step 1, moving
  forward) are counted per Lane_ID (the lane at the frame after the crossing);
  vph = count · 3600 / T, where T is the observed time span
  (max - min Global_Time, s);
* desired speed: each vehicle's maximum v_Vel over its trajectory, ft/s ->
  m/s; reported as the ``low_pct``..``high_pct`` percentiles (default 5th-95th)
  over all vehicles and per lane (the lane a vehicle occupies in most frames).

The default station is the middle of the observed Local_Y range. NGSIM US-101
numbers its lanes from the median (Lane_ID 1 = leftmost; 6 = auxiliary, 7 =
on-ramp, 8 = off-ramp); map them to the paper's lanes explicitly.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

FT_TO_M: float = 0.3048
REQUIRED_COLUMNS: tuple[str, ...] = ("Vehicle_ID", "Frame_ID", "Global_Time", "Local_Y", "v_Vel", "Lane_ID")
NGSIM_COLUMNS: tuple[str, ...] = (
    "Vehicle_ID", "Frame_ID", "Total_Frames", "Global_Time", "Local_X", "Local_Y", "Global_X", "Global_Y",
    "v_Length", "v_Width", "v_Class", "v_Vel", "v_Acc", "Lane_ID", "Preceding", "Following",
    "Space_Headway", "Time_Headway",
)


def _read(csv_path: str | os.PathLike) -> Any:
    import pandas as pd

    path = Path(csv_path)
    if not path.is_file():
        raise FileNotFoundError(f"NGSIM CSV {path} not found")
    try:
        df = pd.read_csv(path, skipinitialspace=True)
    except (ValueError, UnicodeDecodeError) as exc:  # pandas' ParserError is a ValueError
        raise ValueError(f"{path} is not an NGSIM trajectory CSV ({' '.join(str(exc).split())})") from None
    df.columns = [str(c).strip() for c in df.columns]
    missing = [c for c in REQUIRED_COLUMNS if c not in df.columns]
    if missing:
        raise ValueError(f"{path} lacks NGSIM column(s) {missing}; needed: {', '.join(REQUIRED_COLUMNS)}")
    df = df[list(dict.fromkeys([*REQUIRED_COLUMNS, *[c for c in NGSIM_COLUMNS if c in df.columns]]))]
    df = df.dropna(subset=list(REQUIRED_COLUMNS)).drop_duplicates(subset=["Vehicle_ID", "Frame_ID"])
    if df.empty:
        raise ValueError(f"{path} has no complete trajectory rows")
    return df.sort_values(["Vehicle_ID", "Frame_ID"], kind="stable").reset_index(drop=True)


def derive_demand(csv_path: str | os.PathLike, out: str | os.PathLike | None = None,
                  station_ft: float | None = None, low_pct: float = 5.0, high_pct: float = 95.0
                  ) -> dict[str, Any]:
    """Lane demand (vph) and desired-speed ranges (m/s) from an NGSIM trajectory CSV.

    :param csv_path: NGSIM trajectory CSV (standard columns, feet, ft/s, ms)
    :param out: if given, also write the result there as JSON
    :param station_ft: reference station Local_Y (ft); default the middle of the observed range
    :param low_pct: lower percentile of the per-vehicle maximum speed
    :param high_pct: upper percentile
    :returns: dict with ``lanes`` (Lane_ID -> {count, vph, desired_speed_mps}), ``lane_ids``,
        ``lane_vph`` (in Lane_ID order), ``desired_speed_mps`` (all vehicles), ``time_span_s``,
        ``station_ft``, ``n_vehicles``, ``source``
    """
    if not 0.0 <= low_pct < high_pct <= 100.0:
        raise ValueError(f"need 0 <= low_pct < high_pct <= 100, got {low_pct}, {high_pct}")
    df = _read(csv_path)
    t_ms = df["Global_Time"].to_numpy(dtype=np.float64)
    span_s = (t_ms.max() - t_ms.min()) / 1000.0
    if span_s <= 0:
        raise ValueError(f"{csv_path}: the observed time span is zero (one Global_Time only)")
    y = df["Local_Y"].to_numpy(dtype=np.float64)
    station = float(0.5 * (y.min() + y.max())) if station_ft is None else float(station_ft)

    vid = df["Vehicle_ID"].to_numpy()
    frame = df["Frame_ID"].to_numpy(dtype=np.int64)
    lane = df["Lane_ID"].to_numpy(dtype=np.int64)
    consecutive = (vid[1:] == vid[:-1]) & (frame[1:] - frame[:-1] == 1)
    crossing = consecutive & (y[:-1] < station) & (y[1:] >= station)
    crossed_lane = lane[1:][crossing]

    speed = df.groupby("Vehicle_ID", sort=True)["v_Vel"].max() * FT_TO_M
    main_lane = df.groupby("Vehicle_ID", sort=True)["Lane_ID"].agg(lambda s: int(s.value_counts().sort_index().idxmax()))

    def _range(values: np.ndarray) -> dict[str, float]:
        return {"low": float(np.percentile(values, low_pct)), "high": float(np.percentile(values, high_pct)),
                "mean": float(np.mean(values)), "n": int(values.size)}

    lane_ids = sorted(set(int(v) for v in np.unique(lane)))
    lanes: dict[str, Any] = {}
    for lid in lane_ids:
        count = int(np.count_nonzero(crossed_lane == lid))
        speeds = speed[main_lane == lid].to_numpy()
        lanes[str(lid)] = {"count": count, "vph": count * 3600.0 / span_s,
                           "desired_speed_mps": _range(speeds) if speeds.size else None}
    result = {
        "source": str(csv_path), "station_ft": station, "time_span_s": float(span_s),
        "n_vehicles": int(speed.size), "lane_ids": lane_ids,
        "lane_vph": [lanes[str(lid)]["vph"] for lid in lane_ids],
        "lanes": lanes, "desired_speed_mps": _range(speed.to_numpy()),
        "percentiles": [float(low_pct), float(high_pct)],
    }
    if out is not None:
        from darom.utils import atomic_write_json

        atomic_write_json(out, result)
    return result

