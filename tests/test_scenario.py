"""Scenario parts: network geometry, demand data and route file, reward and observation functions."""
from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from darom import spec
from darom.scenario import demand as dm
from darom.scenario.network import NET_FILE_NAME, build_network, net_file
from darom.scenario.observation import build_observation, linear_predictor, same_lane_gaps
from darom.scenario.reward import (
    DEFAULT_REWARD_PARAMS, DEFAULT_WEIGHTS, EVENT_PRIORITY, reward_components, select_event, total_reward,
)


# ----------------------------------------------------------------------------- network
def _lanes(path) -> dict[str, tuple[np.ndarray, float]]:
    out = {}
    for lane in ET.parse(path).getroot().iter("lane"):
        pts = np.array([[float(c) for c in p.split(",")] for p in lane.get("shape").split()])
        out[lane.get("id")] = (pts, float(lane.get("length")))
    return out


def _check_geometry(lanes: dict[str, tuple[np.ndarray, float]]) -> None:
    """The geometry contract of darom.spec, lane by lane."""
    for k in range(6):
        pts, length = lanes[f"merge_{k}"]
        np.testing.assert_allclose(pts, [[spec.MERGE_START_X, k * spec.LANE_WIDTH],
                                         [spec.MERGE_END_X, k * spec.LANE_WIDTH]], atol=1e-6)
        assert length == pytest.approx(spec.MERGE_LENGTH)
    for j in range(5):
        pts, length = lanes[f"upstream_{j}"]
        np.testing.assert_allclose(pts[:, 1], (j + 1) * spec.LANE_WIDTH, atol=1e-6)
        np.testing.assert_allclose(pts[[0, -1], 0], [0.0, spec.MERGE_START_X], atol=1e-6)
        pts, length = lanes[f"downstream_{j}"]
        np.testing.assert_allclose(pts[:, 1], (j + 1) * spec.LANE_WIDTH, atol=1e-6)
        np.testing.assert_allclose(pts[[0, -1], 0], [spec.MERGE_END_X, spec.ROAD_END_X], atol=1e-6)
        assert length == pytest.approx(spec.DOWNSTREAM_LENGTH)
    pts, length = lanes["ramp_0"]
    assert length == pytest.approx(spec.RAMP_LENGTH, abs=0.5)
    np.testing.assert_allclose(pts[-1], [spec.MERGE_START_X, spec.ACCEL_LANE_Y], atol=1e-6)
    assert np.all(pts[:, 1] <= spec.ACCEL_LANE_Y + 1e-9)  # the ramp lies below y = 0


def test_shipped_network_matches_geometry_contract() -> None:
    _check_geometry(_lanes(net_file()))


@pytest.mark.sumo
def test_build_network_regenerates_the_same_lanes(tmp_path) -> None:
    out = build_network(out_dir=tmp_path)
    assert out == tmp_path / NET_FILE_NAME and out.is_file()
    rebuilt, shipped = _lanes(out), _lanes(net_file())
    assert rebuilt.keys() == shipped.keys()
    for lane_id, (pts, length) in shipped.items():
        np.testing.assert_allclose(rebuilt[lane_id][0], pts)
        assert rebuilt[lane_id][1] == pytest.approx(length)
    _check_geometry(rebuilt)


def test_connections_make_lane_zero_a_dead_end() -> None:
    root = ET.parse(net_file()).getroot()
    links = {(c.get("from"), int(c.get("fromLane"))): (c.get("to"), int(c.get("toLane")))
             for c in root.iter("connection") if not c.get("from").startswith(":")}
    assert ("merge", 0) not in links  # acceleration lane: no outgoing connection
    assert links[("ramp", 0)] == ("merge", 0)
    for j in range(5):
        assert links[("upstream", j)] == ("merge", j + 1)
        assert links[("merge", j + 1)] == ("downstream", j)


# ----------------------------------------------------------------------------- demand and route file
def test_demand_file_holds_paper_table_and_provenance() -> None:
    data = dm.load_demand_data()
    assert dm.lane_demand("easy", data) == [360.0] * 5
    assert dm.lane_demand("medium", data) == [720.0, 684.0, 684.0, 684.0, 684.0]
    assert dm.lane_demand("hard", data) == [1394.0, 1460.0, 1390.0, 1374.0, 1490.0]
    assert "NGSIM" in data["provenance"]["dataset"] and "cannot be downloaded" in data["provenance"]["note"]
    profiles = dm.driver_profiles(data)
    assert profiles["aggressive"].tau_s == (0.1, 0.7) and profiles["aggressive"].speed_mode == 32
    assert profiles["cooperative"].max_speed_mps == (8.0, 11.0) and profiles["cooperative"].speed_mode is None
    with pytest.raises(ValueError, match="allowed: easy, medium, hard"):
        dm.lane_demand("extreme", data)


def test_route_file_has_one_probability_flow_per_lane() -> None:
    root = ET.fromstring(dm.route_xml([1394, 1460, 1390, 1374, 1490], warmup_s=10.0))
    flows = {f.get("id"): f for f in root.iter("flow")}
    assert sorted(flows) == [f"f_{i}" for i in range(5)]
    assert float(flows["f_1"].get("probability")) == pytest.approx(1460 / 3600, abs=1e-6)
    assert all(f.get("departSpeed") == "8.83" and f.get("departLane") == f.get("id")[2:] for f in flows.values())
    ego = root.find("vehicle")
    assert ego.get("id") == "ego" and float(ego.get("depart")) == 10.0 and float(ego.get("departSpeed")) == 10.0
    assert root.find("route[@id='r_ego']").get("edges") == "ramp merge downstream"
    with pytest.raises(ValueError, match="5 values"):
        dm.route_xml([100, 100], warmup_s=10.0)


def test_route_file_without_ego_keeps_its_type_and_route() -> None:
    root = ET.fromstring(dm.route_xml([360] * 5, warmup_s=None))
    assert root.find("vehicle") is None  # the env adds the ego through TraCI once the road is warm
    assert root.find(f"route[@id='{dm.EGO_ROUTE_ID}']") is not None and root.find("vType[@id='ego']") is not None


def test_profile_sampling_is_seeded_and_in_range() -> None:
    prof = dm.driver_profiles()["aggressive"]
    a = [prof.sample(np.random.default_rng(7)) for _ in range(3)]
    assert a[0] == a[1] == a[2]
    rng = np.random.default_rng(0)
    draws = np.array([prof.sample(rng) for _ in range(500)])
    assert draws[:, 0].min() >= 0.1 and draws[:, 0].max() <= 0.7
    assert draws[:, 1].min() >= 10.0 and draws[:, 1].max() <= 13.0
    assert draws[:, 1].std() > 0.5  # really spread over the range


def test_flow_profiles_validate_lanes() -> None:
    profiles = dm.driver_profiles()
    mapping = dm.flow_profiles({"aggressive": [1], "cooperative": [2, 4]}, profiles)
    assert mapping["f_1"].name == "aggressive" and mapping["f_4"].name == "cooperative" and "f_0" not in mapping
    with pytest.raises(ValueError, match="two profiles"):
        dm.flow_profiles({"aggressive": [1], "cooperative": [1]}, profiles)
    with pytest.raises(ValueError, match="0..4"):
        dm.flow_profiles({"aggressive": [5]}, profiles)
    with pytest.raises(ValueError, match="unknown driver profile"):
        dm.flow_profiles({"reckless": [0]}, profiles)


# ----------------------------------------------------------------------------- reward
P = DEFAULT_REWARD_PARAMS


def test_continuous_reward_components() -> None:
    c = reward_components(progress=2.0, a_lk=1.0, a_lk_prev=-2.0, gap_ahead=math.inf, gap_behind=math.inf,
                          event=None)
    assert c == {"step": -0.3, "progress": 3.0, "comfort": -4.5, "gap": 0.0, "event": 0.0}
    assert total_reward(c) == pytest.approx(0.1 * (-0.3 + 3.0 - 4.5))
    assert total_reward(c, {**DEFAULT_WEIGHTS, "comfort": 0.0}) == pytest.approx(0.1 * 2.7)


def test_gap_penalty_threshold_and_saturation() -> None:
    def gap(ahead: float, behind: float = math.inf) -> float:
        return reward_components(0, 0, 0, ahead, behind, None)["gap"]

    assert gap(20.0) == 0.0 and gap(25.0) == 0.0  # d_safe = 20 m, strict
    assert gap(19.9) == pytest.approx(-10 * math.tanh(1 / (19.9 + 1e-3)))
    assert gap(0.0) == pytest.approx(-10 * math.tanh(1000.0))  # saturates at -10
    assert gap(-2.0) == pytest.approx(-10 * math.tanh(1 / 2.001))  # overlap: |d| is used
    assert gap(5.0, 5.0) == pytest.approx(2 * gap(5.0))  # ahead and behind add up


def test_event_priority_and_values() -> None:
    assert EVENT_PRIORITY[:4] == ("collision", "goal", "emergency_stop", "merge")
    assert select_event({}) is None
    assert select_event({"collision": True, "goal": True, "merge": True}) == "collision"
    assert select_event({"goal": True, "emergency_stop": True}) == "goal"
    assert select_event({"emergency_stop": True, "merge": True}) == "emergency_stop"
    assert select_event({"merge": True, "lane_change": True}) == "merge"
    # the release's quirk is not copied: a lane change at the last step does not mask the timeout
    assert select_event({"lane_change": True, "timeout": True}) == "timeout"
    values = {e: reward_components(0, 0, 0, math.inf, math.inf, e)["event"] for e in EVENT_PRIORITY}
    assert values == {"collision": -1000, "goal": 500, "emergency_stop": -1000, "merge": 500,
                      "timeout": -1000, "lane_change": -5}
    with pytest.raises(ValueError, match="unknown event"):
        select_event({"crash": True})


def test_clean_success_return_is_about_180() -> None:
    """Ego from x = 55 m to 629 m at 20 m/s with one merge: the paper reports about 180."""
    steps = int((spec.ROAD_END_X - 55.0) / 2.0)
    total = sum(total_reward(reward_components(2.0, 0, 0, math.inf, math.inf, None)) for _ in range(steps))
    total += total_reward(reward_components(0, 0, 0, math.inf, math.inf, "merge"))
    total += total_reward(reward_components(0, 0, 0, math.inf, math.inf, "goal"))
    assert 170 < total < 190


# ----------------------------------------------------------------------------- observation
EGO = np.array([200.0, 3.2, 20.0])


def test_observation_ordering_radius_and_padding() -> None:
    pos = np.array([[230.0, 6.4], [190.0, 0.0], [250.0, 3.2], [210.0, 3.2], [170.0, 6.4], [251.0, 3.2],
                    [200.0, 53.2]])
    vel = np.array([25.0, 10.0, 18.0, 21.0, 30.0, 5.0, 0.0])
    obs, rel = build_observation(EGO, pos, vel)
    assert obs.shape == spec.OBS_SHAPE and obs.dtype == np.float32
    np.testing.assert_allclose(obs[0], EGO)
    # within 50 m (inclusive): all but x = 251 (51 m) and the one 50 m to the left (exactly 50: kept)
    expected = np.array([
        [-10.0, -3.2, -10.0],          # relative lane -1
        [10.0, 0.0, 1.0],              # lane 0, rear to front
        [50.0, 0.0, -2.0],
        [-30.0, 3.2, 10.0],            # lane +1
        [30.0, 3.2, 5.0],
        [0.0, 50.0, -20.0],            # lane +16 (far left, exactly on the radius)
    ])
    np.testing.assert_allclose(obs[1:7], expected, atol=1e-5)
    assert not obs[7:].any()  # zero padding
    assert rel.shape == (6, 3)


def test_observation_keeps_the_30_nearest() -> None:
    x = 200.0 + np.arange(-40, 41, 2.0)  # 41 vehicles in the ego lane, 0 m .. 40 m away
    x = x[x != 200.0]
    pos = np.column_stack([x, np.full_like(x, 3.2)])
    obs, rel = build_observation(EGO, pos, np.full_like(x, 20.0))
    assert rel.shape[0] == 40
    dx = obs[1:, 0]
    assert np.all(np.abs(dx) <= 30.0) and len(set(dx.tolist())) == 30  # the 30 nearest: |dx| <= 30
    assert np.all(np.diff(dx) > 0)  # ordered by dx within the lane


def test_same_lane_gaps() -> None:
    rel = np.array([[12.0, 0.0, 0.0], [30.0, 0.0, 0.0], [-8.0, 0.4, 0.0], [-3.0, 3.2, 0.0], [2.0, -3.2, 0.0]])
    assert same_lane_gaps(rel) == (7.0, 3.0)
    assert same_lane_gaps(rel[[3, 4]]) == (math.inf, math.inf)
    assert same_lane_gaps(np.array([[3.0, 0.0, 0.0]]))[0] == -2.0  # overlapping


def test_linear_predictor_moves_real_rows_only() -> None:
    obs, _ = build_observation(EGO, np.array([[210.0, 3.2], [180.0, 6.4]]), np.array([25.0, 10.0]))
    pred = linear_predictor(obs, omega=5)
    np.testing.assert_allclose(pred[0], obs[0])
    np.testing.assert_allclose(pred[1:3, 0], obs[1:3, 0] + obs[1:3, 2] * 5 * spec.DT, atol=1e-6)
    np.testing.assert_allclose(pred[1:3, 1:], obs[1:3, 1:])
    assert not pred[3:].any() and pred is not obs
    batch = linear_predictor(np.stack([obs, obs]), omega=np.array([0, 2]))
    np.testing.assert_allclose(batch[0], obs)
    with pytest.raises(ValueError, match="omega"):
        linear_predictor(obs, omega=-1)
    with pytest.raises(ValueError, match="shape"):
        linear_predictor(obs[:5], omega=1)


def test_data_readme_describes_the_file() -> None:
    text = (dm.DATA_DIR / "README.md").read_text()
    assert "ngsim_us101_demand.json" in text and "provenance" in text
    json.loads(dm.DEMAND_FILE.read_text())
