"""``pip install darom`` on its own: the wheel declares every runtime dependency (issue 36).

The wheel is built from a copy of the tracked files (the checkout stays clean), then installed into a
fresh ``python -m venv`` that has nothing else (no ``--system-site-packages``, no editable install, no
PYTHONPATH): pip resolves ``pyproject.toml``'s dependencies from the package registries pip is configured
with (pip.conf: its indexes and local wheel folders), with the lock as constraints (``-c environment.txt``,
as ``docs/quickstart.md`` says): a constraint adds no package, so a dependency missing from
``pyproject.toml`` is still missing, but each one comes at its locked version. Unconstrained, pip takes the
newest torch the range allows, a CUDA build that pulls several GB of ``nvidia-*`` wheels (CI at stop 47
ran out of disk doing so). From a folder outside the repository, that venv's
Python imports ``darom``, makes the env with ``gym.make`` on real SUMO and runs one short evaluation of
the MPC through ``darom.evaluate``. Minutes (the install of torch and SUMO dominates), so slow, but it
runs with the rest of the suite in CI: a missing dependency in ``pyproject.toml`` is found here, not
by the first user.
"""
from __future__ import annotations

import os
import subprocess
import sys
import tarfile
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

SCRIPT = """
import json, sys
import gymnasium as gym, darom
assert "site-packages" in darom.__file__, darom.__file__
env = gym.make("darom/OnRampMerge-v0")
obs, info = env.reset(seed=0)
env.close()
summary = darom.evaluate("mpc", "easy", "uniform", episodes=1, seeds=[0], env_config={"ego_time_limit_s": 8.0})
rates = {k: summary[k]["mean"] for k in ("success_rate", "collision_rate", "no_merge_rate")}
print("RESULT", json.dumps({"episodes": summary["n_episodes"], "sim_errors": summary["sim_errors"], **rates}))
"""


def _copy_tracked(dst: Path) -> None:
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, capture_output=True,
                           text=True, check=True).stdout.split()
    tar_path = dst.parent / "src.tar"
    with tarfile.open(tar_path, "w") as tar:
        for f in files:
            if (ROOT / f).exists():
                tar.add(ROOT / f, arcname=f, recursive=False)
    with tarfile.open(tar_path) as tar:
        tar.extractall(dst, filter="tar")


def test_the_runtime_dependencies_are_the_locked_ones_with_bounds():
    """Every runtime dependency is pinned in environment.txt, and its pin satisfies the declared bound."""
    from packaging.requirements import Requirement

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    pins = dict(line.split("#")[0].strip().split("==") for line in (ROOT / "environment.txt").read_text().splitlines()
                if "==" in line.split("#")[0])
    declared = [Requirement(r) for r in project["dependencies"]]
    for extra, reqs in project["optional-dependencies"].items():
        declared += [Requirement(r) for r in reqs if not r.startswith("darom")]
    assert set(project["optional-dependencies"]) >= {"notebooks", "docs", "ray", "tests"}
    for req in declared:
        assert req.name in pins, f"{req.name} is declared in pyproject.toml but not locked in environment.txt"
        assert req.specifier.contains(pins[req.name]), f"{req.name}=={pins[req.name]} outside {req.specifier}"
    assert {r.name for r in declared} == set(pins), "environment.txt locks a package pyproject.toml does not declare"


@pytest.mark.slow
@pytest.mark.sumo
@pytest.mark.timeout(1500)
def test_the_wheel_installs_into_a_fresh_venv_and_runs_an_evaluation(tmp_path):
    src, dist, venv, cwd = tmp_path / "src", tmp_path / "dist", tmp_path / "venv", tmp_path / "cwd"
    _copy_tracked(src)
    pip = ["--disable-pip-version-check", "-q"]
    build = subprocess.run([sys.executable, "-m", "pip", *pip, "wheel", "--no-deps", "--no-build-isolation", ".",
                            "-w", str(dist)], cwd=src, capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stderr[-3000:]
    wheel, = dist.glob("darom-*.whl")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME", "SUMO_HOME")}
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=120, env=env)
    python = str(venv / "bin" / "python")
    install = subprocess.run([python, "-m", "pip", *pip, "install", "--no-compile", str(wheel),
                              "-c", str(ROOT / "environment.txt")],
                             capture_output=True, text=True, timeout=1200, env=env)
    assert install.returncode == 0, install.stderr[-3000:]
    cwd.mkdir()
    proc = subprocess.run([python, "-c", SCRIPT], cwd=cwd, capture_output=True, text=True, timeout=300,
                          env={**env, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"})
    assert proc.returncode == 0, proc.stderr[-3000:]
    import json

    result = json.loads(proc.stdout.split("RESULT", 1)[1])
    assert result["episodes"] == 1 and result["sim_errors"] == 0
    assert result["success_rate"] + result["collision_rate"] + result["no_merge_rate"] == pytest.approx(100.0)
