"""The model-selection rules (darom.experiments.selection) on constructed evaluation rows."""
from __future__ import annotations

import numpy as np
import pytest

from darom.experiments import sac_run
from darom.experiments.selection import ADMISSIBLE, DEFAULT_RULE, RULES, rule_key, select


def ev(step: int, success: float, collision: float, ret: float) -> dict:
    return {"env_steps": step, "success_rate": success, "collision_rate": collision,
            "no_merge_rate": 100.0 - success - collision, "avg_return": ret}


# a crash ends the episode at -1000; a stall pays -1000 plus its step costs: the crash has the higher return
CRASH_5K, STALL_10K = ev(5000, 0.0, 100.0, -1000.0), ev(10000, 0.0, 0.0, -1450.0)
STALL_5K, CRASH_10K = ev(5000, 0.0, 0.0, -1450.0), ev(10000, 0.0, 100.0, -1000.0)


@pytest.mark.parametrize("rule", ADMISSIBLE)
def test_no_admissible_rule_keeps_an_early_crash_over_a_later_stall(rule):
    assert select([CRASH_5K, STALL_10K], rule)["env_steps"] == 10000


@pytest.mark.parametrize("rule", [r for r in ADMISSIBLE if r != "final"])
def test_ties_in_success_go_to_fewer_collisions_whatever_the_step(rule):
    assert select([STALL_5K, CRASH_10K], rule)["env_steps"] == 5000
    partial = [ev(5000, 40.0, 60.0, -500.0), ev(10000, 40.0, 10.0, -900.0), ev(15000, 30.0, 0.0, -950.0)]
    assert select(partial, rule)["env_steps"] == 10000  # success first, then collisions, never the return


def test_the_return_rule_is_the_one_that_keeps_the_crash():
    """The bias the study removes (issue 35): recorded, so that "return" stays marked not admissible."""
    assert "return" not in ADMISSIBLE
    assert select([CRASH_5K, STALL_10K], "return")["env_steps"] == 5000


def test_step_tie_breaks_and_the_final_rule():
    equal = [ev(s, 100.0, 0.0, r) for s, r in ((5000, -80.0), (10000, -90.0), (15000, -95.0))]
    assert select(equal, "collisions-later")["env_steps"] == 15000
    assert select(equal, "collisions-earlier")["env_steps"] == 5000
    assert select(equal[::-1], "collisions-earlier")["env_steps"] == 5000  # not the first row of equals
    assert select([ev(20000, 0.0, 100.0, -1000.0), ev(5000, 100.0, 0.0, -50.0)], "final")["env_steps"] == 20000


def test_success_always_decides_first_and_a_missing_value_ranks_last():
    for rule in ("return", "collisions-later", "collisions-earlier"):
        assert select([ev(5000, 10.0, 90.0, -1000.0), ev(10000, 0.0, 0.0, 150.0)], rule)["env_steps"] == 5000
        assert select([ev(5000, 0.0, float("nan"), float("nan")), ev(10000, 0.0, 20.0, -500.0)],
                      rule)["env_steps"] == 10000
    old = {"env_steps": 5000, "success_rate": 0.0, "avg_return": -900.0}  # an evals.csv row without collisions
    assert select([old, ev(10000, 0.0, 50.0, -1000.0)], "collisions-later")["env_steps"] == 10000


def test_admissible_rules_never_prefer_more_collisions_at_equal_success():
    """Random evaluation rows (seeded): at equal success the kept row has the fewest collisions."""
    rng = np.random.default_rng(0)
    for _ in range(200):
        n = int(rng.integers(2, 6))
        rows = [ev(5000 * (i + 1), float(rng.choice([0.0, 10.0])), float(rng.choice([0.0, 30.0, 90.0])),
                   float(rng.uniform(-2000, 0))) for i in range(n)]
        for rule in (r for r in ADMISSIBLE if r != "final"):
            kept = select(rows, rule)
            rivals = [r for r in rows if r["success_rate"] == kept["success_rate"]]
            assert kept["success_rate"] == max(r["success_rate"] for r in rows)
            assert kept["collision_rate"] == min(r["collision_rate"] for r in rivals)


def test_selection_key_is_the_default_rule_and_bad_rules_are_named():
    assert sac_run.selection_key(CRASH_5K) == rule_key(CRASH_5K, DEFAULT_RULE)
    assert DEFAULT_RULE in RULES
    with pytest.raises(ValueError, match="unknown selection rule 'best'; allowed: return, collisions-later"):
        select([CRASH_5K], "best")
    with pytest.raises(ValueError, match="no evaluations"):
        select([], "final")
