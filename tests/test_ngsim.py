"""The NGSIM derivation on a small synthetic trajectory file whose answer is known."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from darom.cli import main
from darom.scenario.ngsim import FT_TO_M, NGSIM_COLUMNS, derive_demand

SPAN_S = 60.0  # s observed
STATION_FT = 500.0
LENGTH_FT = 1000.0  # study area


def _vehicle(vid: int, t_enter: float, speed_fts: float, lanes: list[tuple[float, int]]) -> list[dict]:
    """Rows of one vehicle at 10 Hz: constant speed from Local_Y = 0; ``lanes`` = [(from_y_ft, Lane_ID), ...]."""
    rows = []
    first = int(round(t_enter * 10)) + 1
    for frame in range(first, int(SPAN_S * 10) + 2):
        y = speed_fts * (frame - first) / 10.0
        if y > LENGTH_FT:
            break
        lane = [lid for y0, lid in lanes if y >= y0][-1]
        rows.append({"Vehicle_ID": vid, "Frame_ID": frame, "Global_Time": 1118846980200 + 100 * (frame - 1),
                     "Local_X": 12.0 * lane - 6.0, "Local_Y": y, "Global_X": 6451000.0, "Global_Y": 1873000.0 + y,
                     "v_Length": 15.0, "v_Width": 6.0, "v_Class": 2, "v_Vel": speed_fts, "v_Acc": 0.0,
                     "Lane_ID": lane, "Preceding": 0, "Following": 0, "Space_Headway": 0.0, "Time_Headway": 0.0})
    for r in rows:
        r["Total_Frames"] = len(rows)
    return rows


def _synthetic() -> tuple[pd.DataFrame, dict[int, int], list[float]]:
    rows, vid, speeds = [], 0, []

    def add(t: float, v: float, lanes: list[tuple[float, int]]) -> None:
        nonlocal vid
        vid += 1
        speeds.append(v)
        rows.extend(_vehicle(vid, t, v, lanes))

    for k in range(10):  # lane 1: 10 vehicles at 50 ft/s, all cross 500 ft by t = 55 s
        add(5.0 * k, 50.0 + 0.5 * k, [(0.0, 1)])
    for t in (0, 8, 16, 24, 32, 39):  # lane 2: 6 cross (at 25 ft/s: 20 s to the station)
        add(float(t), 25.0, [(0.0, 2)])
    add(45.0, 25.0, [(0.0, 2)])  # reaches only 375 ft: not counted
    add(0.0, 40.0, [(0.0, 3), (200.0, 2)])  # changes to lane 2 before the station: counted in lane 2
    add(10.0, 40.0, [(0.0, 3)])
    add(20.0, 40.0, [(0.0, 3)])
    counts = {1: 10, 2: 7, 3: 2}
    df = pd.DataFrame(rows)[list(NGSIM_COLUMNS)]
    return df, counts, speeds


@pytest.fixture()
def ngsim_csv(tmp_path):
    df, counts, speeds = _synthetic()
    path = tmp_path / "trajectories.csv"
    df.sample(frac=1.0, random_state=0).to_csv(path, index=False)  # row order must not matter
    return path, counts, speeds


def test_lane_demand_counts_station_crossings(ngsim_csv) -> None:
    path, counts, speeds = ngsim_csv
    res = derive_demand(path, station_ft=STATION_FT)
    assert res["time_span_s"] == pytest.approx(SPAN_S)
    assert res["lane_ids"] == [1, 2, 3]
    for lane, n in counts.items():
        assert res["lanes"][str(lane)]["count"] == n
        assert res["lanes"][str(lane)]["vph"] == pytest.approx(n * 3600.0 / SPAN_S)
    assert res["lane_vph"] == pytest.approx([600.0, 420.0, 120.0])
    assert res["n_vehicles"] == len(speeds)


def test_desired_speed_ranges_in_metres_per_second(ngsim_csv) -> None:
    path, _, speeds = ngsim_csv
    res = derive_demand(path, station_ft=STATION_FT, low_pct=5, high_pct=95)
    ms = np.array(speeds) * FT_TO_M
    assert res["desired_speed_mps"]["low"] == pytest.approx(np.percentile(ms, 5))
    assert res["desired_speed_mps"]["high"] == pytest.approx(np.percentile(ms, 95))
    lane1 = res["lanes"]["1"]["desired_speed_mps"]
    assert lane1["low"] == pytest.approx(np.percentile((50.0 + 0.5 * np.arange(10)) * FT_TO_M, 5))
    assert res["lanes"]["3"]["desired_speed_mps"]["high"] == pytest.approx(40.0 * FT_TO_M)  # 12.19 m/s
    assert res["lanes"]["2"]["desired_speed_mps"]["n"] == 8  # the lane changer counts where it spent most frames


def test_default_station_is_mid_range_and_out_file(ngsim_csv, tmp_path) -> None:
    path, _, _ = ngsim_csv
    out = tmp_path / "derived.json"
    res = derive_demand(path, out=out)
    assert res["station_ft"] == pytest.approx(LENGTH_FT / 2)
    assert json.loads(out.read_text())["lanes"]["1"]["count"] == 10


def test_cli_prints_json(ngsim_csv, capsys) -> None:
    path, _, _ = ngsim_csv
    assert main(["ngsim", str(path), "--json"]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["lanes"]["2"]["count"] == 7


def test_bad_inputs(tmp_path) -> None:
    with pytest.raises(FileNotFoundError):
        derive_demand(tmp_path / "missing.csv")
    bad = tmp_path / "bad.csv"
    pd.DataFrame({"Vehicle_ID": [1], "Frame_ID": [1]}).to_csv(bad, index=False)
    with pytest.raises(ValueError, match="Lane_ID"):
        derive_demand(bad)
    assert main(["ngsim", str(bad)]) == 2
