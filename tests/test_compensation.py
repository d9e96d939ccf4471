"""The one delay-compensation function (darom.delay.compensation) and its three callers:
the Linear State Predictor view, the safety controller and the MPC."""
from __future__ import annotations

import numpy as np
import pytest

import darom.delay.compensation as compensation
import darom.agents.mpc
import darom.agents.safety
import darom.scenario.observation
from darom import spec
from darom.delay.compensation import compensate_delay
from darom.agents.mpc import MPCConfig, perceive
from darom.agents.safety import SafetyConfig, estimate_neighbours
from darom.scenario.observation import linear_predictor

LANE = spec.LANE_WIDTH
DT = spec.DT


def make_obs(ego, neighbours=()) -> np.ndarray:
    o = np.zeros(spec.OBS_SHAPE, dtype=np.float32)
    o[0] = ego
    for i, row in enumerate(neighbours):
        o[1 + i] = row
    return o


def test_paper_rule_moves_dx_only() -> None:
    o = make_obs([200.0, 0.0, 15.0], [[-40.0, LANE, 10.0], [25.0, 0.0, -3.0]])
    out = compensate_delay(o, 7)
    np.testing.assert_allclose(out[1:3, 0], [-40.0 + 10.0 * 7 * DT, 25.0 - 3.0 * 7 * DT], rtol=1e-6)
    np.testing.assert_array_equal(out[1:3, 1:], o[1:3, 1:])  # dy, dv unchanged
    np.testing.assert_array_equal(out[0], o[0])  # the ego row is current
    assert not out[3:].any()  # padding stays zero
    assert out.dtype == o.dtype and not np.shares_memory(out, o)


def test_ego_motion_after_lane_change_and_speed_change() -> None:
    # measured at t - 10 when the ego was at x = 300 in lane 0 at 20 m/s; now x = 318.5, lane 1, 17 m/s
    past = np.array([300.0, 0.0, 20.0])
    o = make_obs([318.5, LANE, 17.0], [[22.0, LANE, -12.0], [-15.0, 0.0, 0.0]])
    out = compensate_delay(o, 10, ego_past=past)
    lead_x = 300.0 + 22.0 + 8.0 * 10 * DT - 318.5  # absolute then, driven on at 8 m/s, minus ego now
    np.testing.assert_allclose(out[1], [lead_x, 0.0, 8.0 - 17.0], atol=1e-5)
    np.testing.assert_allclose(out[2], [300.0 - 15.0 + 20.0 * 10 * DT - 318.5, -LANE, 3.0], atol=1e-5)
    assert spec.lane_offset(out[1, 1]) == 0  # the former target-lane leader is in the ego's lane now


def test_ego_motion_equals_paper_rule_when_the_ego_kept_lane_and_speed() -> None:
    o = make_obs([320.0, LANE, 20.0], [[30.0, 0.0, -5.0], [-20.0, LANE, 4.0]])
    past = np.array([320.0 - 20.0 * 8 * DT, LANE, 20.0])
    np.testing.assert_allclose(compensate_delay(o, 8, ego_past=past), compensate_delay(o, 8), atol=1e-4)


def test_batched_omega_per_observation() -> None:
    o = np.stack([make_obs([0.0, 0.0, 10.0], [[10.0, 0.0, 2.0]])] * 2)
    out = compensate_delay(o, np.array([0, 5]))
    np.testing.assert_allclose(out[:, 1, 0], [10.0, 10.0 + 2.0 * 5 * DT])


@pytest.mark.parametrize("kwargs, match", [({"omega": -1}, "omega"), ({"omega": np.nan}, "omega"),
                                           ({"omega": 1, "ego_past": [1.0, np.inf, 2.0]}, "ego_past")])
def test_bad_input_is_named(kwargs, match) -> None:
    with pytest.raises(ValueError, match=match):
        compensate_delay(make_obs([0.0, 0.0, 0.0]), **kwargs)
    with pytest.raises(ValueError, match="shape"):
        compensate_delay(np.zeros((5, 3)), 0)


def _spy(monkeypatch, module) -> list[dict]:
    """Replace ``module.compensate_delay`` by a recording wrapper of the real one."""
    calls: list[dict] = []
    real = compensation.compensate_delay

    def spy(o, omega, dt=DT, ego_past=None):
        calls.append({"omega": float(omega) if np.ndim(omega) == 0 else omega, "ego_past": ego_past})
        return real(o, omega, dt, ego_past=ego_past)

    monkeypatch.setattr(module, "compensate_delay", spy)
    return calls


def test_the_three_callers_use_the_one_function(monkeypatch) -> None:
    past = np.array([300.0, 0.0, 20.0])
    o = make_obs([318.5, LANE, 17.0], [[22.0, LANE, -12.0], [-15.0, 0.0, 0.0]])
    for module in (darom.scenario.observation, darom.agents.safety, darom.agents.mpc):
        assert module.compensate_delay is compensation.compensate_delay
    calls = {m.__name__: _spy(monkeypatch, m) for m in (darom.scenario.observation, darom.agents.safety, darom.agents.mpc)}

    expected_paper, expected_ego = compensate_delay(o, 10), compensate_delay(o, 10, ego_past=past)
    np.testing.assert_array_equal(linear_predictor(o, 10), expected_paper)
    _, _, dx, dv, lane = estimate_neighbours(o.astype(np.float64), 10, SafetyConfig(), ego_past=past)
    np.testing.assert_allclose(dx[:2], expected_ego[1:3, 0], atol=1e-4)
    np.testing.assert_allclose(dv[:2], expected_ego[1:3, 2], atol=1e-4)
    assert lane[:2].tolist() == spec.lane_offset(expected_ego[1:3, 1]).tolist() == [0, -1]
    scene = perceive(o, 10, MPCConfig(), ego_past=past)
    np.testing.assert_allclose(scene.rel_x, expected_ego[1:3, 0], atol=1e-4)
    np.testing.assert_allclose(scene.v, 17.0 + expected_ego[1:3, 2], atol=1e-4)
    assert scene.rel_lane.tolist() == [0, -1]

    assert [c["ego_past"] for c in calls["darom.scenario.observation"]] == [None]  # the view: paper rule
    for name in ("darom.agents.safety", "darom.agents.mpc"):
        assert len(calls[name]) == 1 and calls[name][0]["omega"] == 10
        np.testing.assert_array_equal(calls[name][0]["ego_past"], past)


def test_paper_rule_options_skip_the_ego_history(monkeypatch) -> None:
    past = np.array([300.0, 0.0, 20.0])
    o = make_obs([318.5, LANE, 17.0], [[22.0, LANE, -12.0]])
    safety_calls, mpc_calls = _spy(monkeypatch, darom.agents.safety), _spy(monkeypatch, darom.agents.mpc)
    estimate_neighbours(o.astype(np.float64), 10, SafetyConfig(ego_motion=False), ego_past=past)
    perceive(o, 10, MPCConfig(ego_motion=False), ego_past=past)
    assert safety_calls[0]["ego_past"] is None and mpc_calls[0]["ego_past"] is None
    estimate_neighbours(o.astype(np.float64), 10, SafetyConfig(compensate_delay=False), ego_past=past)
    assert len(safety_calls) == 1  # compensation off: o_t as received
