"""Tier 2 of the notebook tests ("it reproduces"), opt-in: ``DAROM_REPRODUCE=<preset>`` (``1``: quick).

After ``./run_all.sh --preset P``, the key numbers the notebooks saved in ``outputs/P/`` must match
the tables of preset P *as committed* (``git show HEAD:figures/...``: the headline preset's tables in
``figures/``, another preset's snapshot in ``figures/<P>/``), within tolerances: the same seeds on
another machine give slightly different floating-point training runs, so rates may move by a few
episodes and returns by a few points. The committed tables are the one record of the results, so there
is no second copy of them to go stale; the run itself may have rewritten ``figures/``, which is why
they are read from git.
"""
import io
import json
import os
import subprocess
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]
RATE_TOL = 20.0  # percentage points (2 of 10 episodes per seed)
RETURN_TOL = 40.0  # DAROM return
NOTEBOOK_TABLES = {"03_main_results": "table_main_results", "04_ablations": "table_ablation",
                   "05_delay_profiles": "table_delay_profiles"}
KEY = ["method", "difficulty", "delay_profile"]
WANTED = os.environ.get("DAROM_REPRODUCE", "")
PRESET = "quick" if WANTED == "1" else WANTED


def committed_table(name: str, preset: str) -> pd.DataFrame:
    """Table ``name`` of ``preset`` as committed at HEAD: ``figures/`` if it holds that preset's, else
    ``figures/<preset>/``."""
    for folder in ("figures", f"figures/{preset}"):
        got = subprocess.run(["git", "show", f"HEAD:{folder}/{name}.csv"], cwd=ROOT, capture_output=True, text=True)
        if got.returncode == 0:
            df = pd.read_csv(io.StringIO(got.stdout))
            if set(df["preset"].dropna()) == {preset}:
                return df
    raise LookupError(f"no committed {name}.csv of preset {preset!r} in figures/ or figures/{preset}/")


@pytest.mark.parametrize("preset, rows", [("quick", 21), ("laptop", 21)])
def test_the_committed_results_of_each_run_preset_are_found(preset, rows):
    """Tier 2 has something to compare with for the presets this package ran (read from git)."""
    main = committed_table("table_main_results", preset)
    assert len(main) == rows and set(main["difficulty"]) == {"easy", "medium", "hard"}
    assert len(committed_table("table_ablation", preset)) == 5
    with pytest.raises(LookupError, match="preset 'paper'"):
        committed_table("table_main_results", "paper")


@pytest.mark.skipif(not PRESET, reason="tier 2: set DAROM_REPRODUCE=<preset> (1: quick) after ./run_all.sh")
@pytest.mark.parametrize("notebook", list(NOTEBOOK_TABLES))
def test_numbers_reproduce(notebook):
    path = ROOT / "outputs" / PRESET / f"{notebook}.json"
    if not path.exists():
        pytest.fail(f"{path} is missing: run ./run_all.sh --preset {PRESET} first")
    got = pd.DataFrame(json.loads(path.read_text())["rows"]).set_index(KEY)
    for _, row in committed_table(NOTEBOOK_TABLES[notebook], PRESET).iterrows():
        key = tuple(row[k] for k in KEY)
        assert key in got.index, f"{key} missing from {path}"
        for metric in ("success_rate", "collision_rate", "no_merge_rate"):
            assert got.loc[key, f"{metric}_mean"] == pytest.approx(row[f"{metric}_mean"], abs=RATE_TOL), (key, metric)
        assert got.loc[key, "avg_return_mean"] == pytest.approx(row["avg_return_mean"], abs=RETURN_TOL), key
