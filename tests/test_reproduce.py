"""Tier 2 of the notebook tests ("it reproduces"), opt-in: ``DAROM_REPRODUCE=<preset>`` (``1``: quick; hours).

The test itself runs ``./run_all.sh --preset P --no-archive --fresh`` (:func:`reproduce_command`) into fresh
runs and outputs folders: every run is trained and every episode played here, nothing is restored from the
committed archive ``figures/P-episodes/`` or a ``runs/`` cache (comparing the archive with tables made from
the same archive would prove nothing). The key numbers its notebooks save must then match the tables of
preset P *as committed* (``git show HEAD:figures/...``: the headline preset's tables in ``figures/``, another
preset's snapshot in ``figures/<P>/``), within tolerances: the same seeds on another machine give slightly
different floating-point training runs, so rates may move by a few episodes and returns by a few points.
The committed tables are the one record of the results, so there is no second copy of them to go stale;
the run itself rewrites ``figures/`` (and the README's results blocks), which is why they are read from git.
``DAROM_REPRODUCE_JOBS`` sets ``--jobs`` (default 2).
"""
import io
import json
import hashlib
import os
import subprocess
import sys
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
JOBS = os.environ.get("DAROM_REPRODUCE_JOBS", "2")


def reproduce_command(preset: str, runs: Path, outputs: Path, jobs: str = JOBS) -> tuple[list[str], dict[str, str]]:
    """(argv, environment) of tier 2's run: ``run_all.sh --preset <preset> --no-archive --fresh`` with
    ``DAROM_RUNS`` and ``DAROM_OUTPUTS`` pointing at fresh folders (so neither the archive nor a run cache
    stands in for training).

    :param preset: the preset to reproduce
    :param runs: an empty folder for the training runs and evaluations
    :param outputs: an empty folder for the executed notebooks (``outputs/<preset>/``)
    :param jobs: ``--jobs``
    """
    env = {**os.environ, "DAROM_RUNS": str(runs), "DAROM_OUTPUTS": str(outputs)}
    env.pop("DAROM_NOTEBOOKS", None)  # every notebook
    return ["bash", str(ROOT / "run_all.sh"), "--preset", preset, "--no-archive", "--fresh", "--jobs", jobs], env


@pytest.fixture(scope="session")
def reproduced(tmp_path_factory) -> Path:
    """Run tier 2's ``run_all.sh`` once (hours); the folder of its executed notebooks' outputs."""
    base = tmp_path_factory.mktemp("reproduce")
    cmd, env = reproduce_command(PRESET, base / "runs", base / "outputs")
    proc = subprocess.run(cmd, env=env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    if proc.returncode != 0:
        pytest.fail(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stdout[-4000:]}")
    return base / "outputs" / PRESET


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


@pytest.mark.parametrize("preset", ["quick", "laptop"])
def test_the_committed_results_of_each_run_preset_are_found(preset):
    """Tier 2 has something to compare with for the presets this package ran (read from git): every cell of
    the main table, and every ablation variant plus the reference row DAROM-GRU w/o SC (claim 4 compares the
    variants with it; :func:`darom.results.tables.with_reference`)."""
    from darom.experiments.jobs import table_cells

    main = committed_table("table_main_results", preset)
    assert len(main) == len(table_cells("main")) and set(main["difficulty"]) == {"easy", "medium", "hard"}
    ablation = committed_table("table_ablation", preset)
    assert list(ablation["method"]) == [m for m, _ in table_cells("ablation")] + ["darom-gru-nosc"]
    with pytest.raises(LookupError, match="preset 'paper'"):
        committed_table("table_main_results", "paper")


def test_tier_2_trains_everything_itself(tmp_path):
    """A dry run of tier 2's command (a python that records the grid's and papermill's arguments): the grid
    gets no ``--archive`` and the fresh runs folder, no notebook gets ``ARCHIVE_DIR``, outputs go to the fresh
    folder."""
    fake = tmp_path / "venv"
    (fake / "bin").mkdir(parents=True)
    (fake / ".darom-stamp").write_text(hashlib.sha256((ROOT / "environment.txt").read_bytes()
                                                      + (ROOT / "pyproject.toml").read_bytes()).hexdigest() + "\n")
    (fake / "bin" / "python").write_text(f"""#!/usr/bin/env bash
if [ "$1" = -m ] && [ "$2" = darom.results.folders ]; then PYTHONPATH="{ROOT}" exec "{sys.executable}" "$@"; fi
echo "$@" >> "{fake}/calls.txt"
if [ "$2" = darom ] && [ "$3" = grid ]; then echo '{{"failed": 0, "failed_runs": []}}'; fi
if [ "$2" = papermill ]; then touch "$4"; fi
""")
    (fake / "bin" / "python").chmod(0o755)
    cmd, env = reproduce_command("laptop", tmp_path / "runs", tmp_path / "outputs", jobs="1")
    assert cmd[2:] == ["--preset", "laptop", "--no-archive", "--fresh", "--jobs", "1"]
    env = {**env, "DAROM_VENV": str(fake),  # the grid and the notebooks only: no publishing or report
           "DAROM_NOTEBOOKS": "grid 00_formulation 02_training 03_main_results 04_ablations 05_delay_profiles"}
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    calls = [line.split() for line in (fake / "calls.txt").read_text().splitlines()]
    grid = [c for c in calls if c[1:3] == ["darom", "grid"]]
    notebooks = [c for c in calls if c[1] == "papermill"]
    assert len(grid) == 1 and "--archive" not in grid[0] and grid[0][grid[0].index("--out") + 1] == str(tmp_path / "runs")
    assert len(notebooks) == 5 and not any("ARCHIVE_DIR" in c for c in notebooks)
    assert all(c[3].startswith(str(tmp_path / "outputs" / "laptop")) for c in notebooks)


@pytest.mark.skipif(not PRESET, reason="tier 2: set DAROM_REPRODUCE=<preset> (1: quick); trains every run (hours)")
@pytest.mark.timeout(0)  # the fixture's run_all.sh takes hours
@pytest.mark.parametrize("notebook", list(NOTEBOOK_TABLES))
def test_numbers_reproduce(notebook, reproduced):
    path = reproduced / f"{notebook}.json"
    if not path.exists():
        pytest.fail(f"{path} is missing: ./run_all.sh --preset {PRESET} --no-archive did not write it")
    got = pd.DataFrame(json.loads(path.read_text())["rows"]).set_index(KEY)
    for _, row in committed_table(NOTEBOOK_TABLES[notebook], PRESET).iterrows():
        key = tuple(row[k] for k in KEY)
        assert key in got.index, f"{key} missing from {path}"
        for metric in ("success_rate", "collision_rate", "no_merge_rate"):
            assert got.loc[key, f"{metric}_mean"] == pytest.approx(row[f"{metric}_mean"], abs=RATE_TOL), (key, metric)
        assert got.loc[key, "avg_return_mean"] == pytest.approx(row["avg_return_mean"], abs=RETURN_TOL), key
