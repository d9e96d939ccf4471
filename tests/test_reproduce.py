"""Tier 2 of the notebook tests ("it reproduces"), opt-in: DAROM_REPRODUCE=1.

After ``./run_all.sh`` (quick preset), the key numbers the notebooks saved in
``outputs/quick/`` must match the quick-preset results committed in
``data/quick_results.json`` within tolerances: the same seeds on another
machine give slightly different floating-point training runs, so rates may
move by a few episodes and returns by a few points.
"""
import json
import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXPECTED = ROOT / "data" / "quick_results.json"
OUTPUTS = ROOT / "outputs" / "quick"
RATE_TOL = 20.0  # percentage points (2 of 10 episodes per seed)
RETURN_TOL = 40.0  # DAROM return

pytestmark = pytest.mark.skipif(os.environ.get("DAROM_REPRODUCE") != "1",
                                reason="tier 2: set DAROM_REPRODUCE=1 after ./run_all.sh (quick preset)")


def _rows(name):
    path = OUTPUTS / f"{name}.json"
    if not path.exists():
        pytest.fail(f"{path} is missing: run ./run_all.sh first")
    return {(r["method"], r["difficulty"], r["delay_profile"]): r for r in json.loads(path.read_text())["rows"]}


@pytest.mark.parametrize("name", ["03_main_results", "04_ablations", "05_delay_profiles"])
def test_quick_numbers_reproduce(name):
    expected = json.loads(EXPECTED.read_text())[name]
    got = _rows(name)
    for row in expected:
        key = (row["method"], row["difficulty"], row["delay_profile"])
        assert key in got, f"{key} missing from {name}"
        for metric in ("success_rate", "collision_rate", "no_merge_rate"):
            assert got[key][f"{metric}_mean"] == pytest.approx(row[f"{metric}_mean"], abs=RATE_TOL), (key, metric)
        assert got[key]["avg_return_mean"] == pytest.approx(row["avg_return_mean"], abs=RETURN_TOL), key
