"""Issue 34's first "done when": a reward constant (or the safety controller's gap rule) edited in a copy
of the repository makes the smoke grid retrain instead of restoring, with one line naming the change.

It drives the grid call ``run_all.sh --preset smoke`` makes (``python -m darom grid --preset smoke``), cut
to one run (DAROM-GRU, Hard, the ablation table's row) and 120 steps: run_all itself would also run
every notebook, which takes longer than the suite allows. Real SUMO, real SB3, in a copy of the files git
tracks (the code the key fingerprints is the copy's)."""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.sumo, pytest.mark.slow]
ROOT = Path(__file__).resolve().parents[1]
CUT = ["--set", "timesteps=120", "--set", "checkpoint_freq=60", "--set", "env.ego_time_limit_s=10.0"]


def _copy_repository(dst: Path) -> Path:
    files = subprocess.run(["git", "ls-files", "-z", "darom", "data", "pyproject.toml"], cwd=ROOT,
                           capture_output=True, text=True, check=True).stdout.split("\0")
    for name in filter(None, files):
        src, out = ROOT / name, dst / name
        out.parent.mkdir(parents=True, exist_ok=True)
        if src.is_symlink():
            os.symlink(os.readlink(src), out)
        elif src.is_file():
            shutil.copy2(src, out)
    return dst


def _grid(repo: Path, out: str, archive: str | None = "archive") -> tuple[dict, str]:
    env = {**os.environ, "PYTHONPATH": str(repo), "OMP_NUM_THREADS": "1", "PYTHONHASHSEED": "0"}
    env.pop("DAROM_ACCEPT_ARCHIVED", None)
    cmd = [sys.executable, "-m", "darom", "grid", "--preset", "smoke", "--tables", "ablation", "--methods",
           "darom-gru", "--jobs", "1", "--out", out, *CUT, "--json", *(["--archive", archive] if archive else [])]
    done = subprocess.run(cmd, cwd=repo, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1]), done.stderr


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert text.count(old) == 1, f"{old!r} is not once in {path}"
    path.write_text(text.replace(old, new))


def test_an_edited_reward_constant_or_gap_rule_retrains_instead_of_restoring(tmp_path):
    repo = _copy_repository(tmp_path / "repo")
    first, _ = _grid(repo, "runs")
    assert first["training"]["done"] == 1 and first["failed"] == 0
    assert len(list((repo / "archive").glob("darom-gru_hard_uniform_s0_*.json"))) == 1

    # control: a fresh machine with today's code restores everything from the archive and trains nothing
    again, log = _grid(repo, "fresh")
    assert again["training"] == {"total": 1, "done": 0, "cached": 0, "failed": 0, "archived": 1}, log
    assert "retraining" not in log and "refused" not in log

    # a reward constant changed (in the code): the archive refuses, naming it, and the run trains
    _edit(repo / "darom" / "scenario" / "reward.py", '"step_cost": 0.3,', '"step_cost": 0.31,')
    edited, log = _grid(repo, "fresh2")
    assert edited["training"]["done"] == 1 and edited["training"]["archived"] == 0, log
    (line,) = [ln for ln in log.splitlines() if "retraining" in ln]
    assert re.search(r"run darom-gru/hard/s0-\w+: archived record refused, config differs in env\.reward\.step_cost "
                     r"\(0\.3 -> 0\.31\); code differs in darom/scenario/reward\.py; retraining$", line), line
    assert any("darom-gru/hard/uniform: archived episodes refused, config differs in env_config.reward.step_cost"
               in ln for ln in log.splitlines()), log

    # the safety controller's gap rule changed: the finished run here keeps its folder (same config) and
    # is trained again, named by its module
    _edit(repo / "darom" / "agents" / "safety.py", "gap < d_stop + cfg.g_min", "gap < d_stop + 2 * cfg.g_min")
    gap, log = _grid(repo, "fresh2")
    assert gap["training"]["done"] == 1 and gap["training"]["cached"] == 0, log
    (line,) = [ln for ln in log.splitlines() if "retraining" in ln]
    assert re.search(r"run darom-gru/hard/s0-\w+: code differs in darom/agents/safety\.py; retraining$", line), line
    (run,) = (repo / "fresh2").glob("darom-gru/hard/s0-*")
    import hashlib

    done = json.loads((run / "done.json").read_text())  # the record holds the key it was trained under
    edited_sha = hashlib.sha256((repo / "darom" / "agents" / "safety.py").read_bytes()).hexdigest()
    assert done["key"]["code"]["darom/agents/safety.py"] == edited_sha and done["format"] == 2
