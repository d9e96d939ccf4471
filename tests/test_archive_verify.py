"""``python -m darom archive verify`` (darom.experiments.verify) on a smoke grid archived into a tmp
folder, with real SUMO and real SB3: the archived chunks replay equal from the shipped policy (and the
MPC's without one), and a one-line change of the reward in a copy of the package makes it fail,
naming the chunk and the field."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from darom.experiments.grid import run_grid
from darom.experiments.verify import first_difference, verify_archive

pytestmark = [pytest.mark.sumo, pytest.mark.slow]
ROOT = Path(__file__).resolve().parents[1]
CUT = {"timesteps": 150, "checkpoint_freq": 50, "env.ego_time_limit_s": 10.0}


def _darom(*args, pythonpath=ROOT, timeout=600):
    """``python -m darom`` with the package at ``pythonpath`` (also its cwd: ``-m`` puts the cwd first on sys.path)."""
    env = {**os.environ, "PYTHONPATH": str(pythonpath)}
    return subprocess.run([sys.executable, "-m", "darom", *args], capture_output=True, text=True, env=env,
                          cwd=pythonpath, timeout=timeout)


@pytest.fixture(scope="module")
def archive(tmp_path_factory):
    """DAROM-GRU Hard (one training seed, its uniform row) and the MPC's three main rows, archived."""
    base = tmp_path_factory.mktemp("verify")
    archive = base / "archive"
    run_grid("profiles", "smoke", [0], out=base / "runs", overrides=CUT, jobs=1,
             profiles={"delay_profiles": ["uniform"]}, archive=archive)
    run_grid("main", "smoke", [0], out=base / "runs", overrides=CUT, jobs=1, methods="mpc", archive=archive)
    return archive


def test_the_archive_ships_the_played_policy_and_no_model(archive, tmp_path):
    from darom.experiments.archive import store_run

    (record,) = archive.glob("runs/darom-gru/hard/s0-*")
    assert sorted(p.name for p in (record / "policy").iterdir()) == ["actor.safetensors", "policy.json"]
    assert not list(archive.rglob("*.zip")) and not (record / "policies").exists()  # the played one only
    assert len(list(archive.glob("*.json"))) == 4
    # a run trained before policies were kept: archiving it writes its policy from its model zip first
    run = archive.parent / "runs" / "darom-gru" / "hard" / record.name
    old = tmp_path / "runs" / "darom-gru" / "hard" / record.name
    shutil.copytree(run, old, ignore=shutil.ignore_patterns("policy", "policies", "checkpoint"))
    entry = store_run(old, tmp_path / "runs", tmp_path / "archive")
    assert (entry / "policy" / "actor.safetensors").read_bytes() == (record / "policy" / "actor.safetensors").read_bytes()


def test_archive_verify_replays_equal_from_the_shipped_policies(archive):
    proc = _darom("archive", "verify", "--sample", "2", "--archive", str(archive), "--json")
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["sampled"] == 2 and result["verified"] == 2 and result["failed"] == 0
    assert result["chunks"] == 4 and result["replayable"] == 4
    full = verify_archive(archive, sample=None, exact=True)  # every chunk, bit for bit, on this machine
    assert len(full.verified) == 4 and not full.failures and full.deviation == 0.0
    assert any(name.startswith("darom-gru_") for name in full.verified)  # the learned chunk from its policy


def test_a_chunk_without_a_shipped_policy_is_unverifiable_and_said(archive, tmp_path):
    bare = tmp_path / "bare"
    shutil.copytree(archive, bare)
    shutil.rmtree(next(bare.glob("runs/darom-gru/hard/s0-*")) / "policy")
    result = verify_archive(bare, sample=None)
    assert len(result.unverifiable) == 1 and result.unverifiable[0].startswith("darom-gru_")
    assert result.summary()["unverifiable (no shipped policy)"] == 1 and len(result.verified) == 3
    for f in bare.glob("mpc_*.json"):
        f.unlink()
    proc = _darom("archive", "verify", "--archive", str(bare))
    assert proc.returncode == 2 and proc.stderr.strip().splitlines()[-1].startswith("error: --archive")
    assert "1 without a shipped policy" in proc.stderr


def test_a_chunk_of_an_older_format_is_superseded_never_sampled(archive, tmp_path):
    """A chunk keyed before complete keys (format 2) is no table's, so no sample may draw it (and fail)."""
    old = tmp_path / "old"
    shutil.copytree(archive, old)
    mpc = sorted(old.glob("mpc_*.json"))[0]
    entry = json.loads(mpc.read_text())
    entry["identity"]["format"] = 2
    mpc.write_text(json.dumps(entry))
    result = verify_archive(old, sample=None)
    assert result.superseded == [mpc.name] and mpc.name not in result.verified
    assert not result.failures and len(result.verified) == 3
    assert result.summary()["superseded (older format, not sampled)"] == 1


def test_a_chunk_played_on_another_machine_kind_is_said_and_left_out_with_same_machine(archive, tmp_path):
    """Float kernels differ across CPUs (docs/decisions.md section 12): each entry keeps where it was played,
    ``--same-machine`` samples only this kind, and otherwise a difference names both machines."""
    from darom.experiments.keys import machine

    assert all(json.loads(f.read_text())["machine"] == machine() for f in archive.glob("*.json"))
    moved = tmp_path / "moved"
    shutil.copytree(archive, moved)
    mpc = sorted(moved.glob("mpc_*.json"))[0]
    entry = json.loads(mpc.read_text())
    entry["machine"] = {"arch": "aarch64", "torch_cpu_capability": "NO AVX", "cpu_model": "Neoverse", "cpu_flags": "0"}
    entry["episodes"][0]["return"] += 1.0  # as another CPU's floats might have made it
    mpc.write_text(json.dumps(entry))
    here = verify_archive(moved, sample=None, same_machine=True)
    assert here.elsewhere == [mpc.name] and mpc.name not in here.verified and not here.failures
    assert here.summary()["not sampled: another machine kind (--same-machine)"] == 1
    anywhere = verify_archive(moved, sample=None)
    assert anywhere.other_machine == [mpc.name] and [n for n, _ in anywhere.failures] == [mpc.name]
    assert "played on aarch64/NO AVX/Neoverse/0, replayed on " in anywhere.failures[0][1]


@pytest.mark.parametrize("preset", ["laptop"])
def test_a_sample_of_the_committed_archive_replays_equal_on_its_machine_kind(preset):
    """Issue 34: every run of the suite replays a chunk of the committed archive with today's code, from its
    shipped policy (or the MPC), on the machine kind that played it; a code change that moves a result fails
    here. The chunk changes with the commit (seeded by its hash), so successive commits cover the archive."""
    from darom.experiments.keys import git_commit

    seed = int(git_commit() or "0", 16) % 10_000
    try:
        result = verify_archive(ROOT / "figures" / f"{preset}-episodes", sample=1, seed=seed, same_machine=True)
    except ValueError as e:
        if "none of its" not in str(e):
            raise
        pytest.skip(f"no chunk of the committed {preset} archive was played on this machine kind: {e}")
    assert not result.failures, result.failures
    assert len(result.verified) == 1


def test_archive_verify_fails_naming_the_chunk_after_a_one_line_reward_change(archive, tmp_path):
    pkg = tmp_path / "pkg"
    shutil.copytree(ROOT / "darom", pkg / "darom", ignore=shutil.ignore_patterns("__pycache__"))
    reward = pkg / "darom" / "scenario" / "reward.py"
    text = reward.read_text()
    assert '"step_cost": 0.3,' in text
    reward.write_text(text.replace('"step_cost": 0.3,', '"step_cost": 0.31,'))  # c_exist 0.3 -> 0.31
    check = subprocess.run([sys.executable, "-c", "import darom; print(darom.__file__)"], capture_output=True,
                           text=True, env={**os.environ, "PYTHONPATH": str(pkg)}, cwd=pkg)
    assert check.stdout.strip() == str(pkg / "darom" / "__init__.py")  # the copy is what runs
    proc = _darom("archive", "verify", "--sample", "0", "--archive", str(archive), "--json", pythonpath=pkg)
    assert proc.returncode == 1, proc.stderr[-3000:]
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    names = sorted(p.name for p in archive.glob("*.json"))
    assert len(errors) == 4  # one line per chunk: each names it and the first field that differs
    for line, name in zip(sorted(errors), names):
        assert line.startswith(f"error: chunk {name}: episode 0 ") and "field 'return' archived" in line
    assert json.loads(proc.stdout.strip().splitlines()[-1])["failed"] == 4


def test_first_difference_compares_every_field():
    row = {"seed": 1, "outcome": "success", "return": 12.5, "velocity": 20.0, "jerk": float("nan"),
           "safety_overrides": 3, "steps": 40}
    assert first_difference([row], [dict(row)]) is None
    assert "field 'safety_overrides'" in first_difference([row], [{**row, "safety_overrides": 4}])
    assert "field 'outcome'" in first_difference([row], [{**row, "outcome": "collision"}])
    assert "field 'steps'" in first_difference([row], [{**row, "steps": 40.0}])  # an int is not a float
    assert "field 'velocity'" in first_difference([row], [{**row, "velocity": 20.0 + 1e-3}])
    assert first_difference([row], [{**row, "velocity": 20.0 + 1e-12}]) is None  # within 1e-6 relative
    assert "field 'velocity'" in first_difference([row], [{**row, "velocity": 20.0 + 1e-12}], 0.0, 0.0)
    assert "field 'jerk'" in first_difference([row], [{**row, "jerk": 0.0}])
    assert "not replayed" in first_difference([row], [{k: v for k, v in row.items() if k != "steps"}])
    assert "not archived" in first_difference([row], [{**row, "extra": 1}])
    assert "1 episodes replayed, 2 archived" in first_difference([row, row], [row])
