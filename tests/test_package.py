"""The package's set-up: SUMO missing fails fast with an install hint; the bootstrap is idempotent."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


# A meta-path finder that makes every SUMO module unimportable, as on a machine without SUMO.
HIDE_SUMO = """
import sys
class _NoSumo:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("libsumo", "traci", "sumo", "sumolib"):
            raise ImportError(f"No module named {name!r} (hidden by the test)")
        return None
sys.meta_path.insert(0, _NoSumo())
"""


def _run_without_sumo(code: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "SUMO_HOME"}
    return subprocess.run([sys.executable, "-c", HIDE_SUMO + code], capture_output=True, text=True,
                          timeout=120, env=env)


def test_sumo_free_layers_import_and_work_without_sumo():
    code = """
import numpy as np
import darom, darom.delay, darom.agents.encoders, darom.agents.mpc, darom.agents.safety
from darom.delay import sample_delays
assert "libsumo" not in sys.modules and "traci" not in sys.modules
d = sample_delays("bursty", 50, max_delay=20, seed=1)
assert d.min() >= 0 and d.max() <= 20
print("ok", darom.ENV_ID)
"""
    proc = _run_without_sumo(code)
    assert proc.returncode == 0, proc.stderr
    assert "ok darom/OnRampMerge-v0" in proc.stdout


@pytest.mark.parametrize("code", ["import darom.scenario.env", "import gymnasium, darom; gymnasium.make(darom.ENV_ID)"])
def test_the_env_without_sumo_fails_fast_with_the_install_hint(code):
    proc = _run_without_sumo(code)
    assert proc.returncode != 0
    assert "SumoNotFoundError" in proc.stderr and "pip install eclipse-sumo==1.28.0" in proc.stderr


def test_bootstrap_reuses_an_up_to_date_venv():
    import hashlib

    venv = Path(sys.prefix)
    if not (venv / ".darom-stamp").exists():
        pytest.skip("not running inside the bootstrapped .venv")
    want = hashlib.sha256((ROOT / "environment.txt").read_bytes() + (ROOT / "pyproject.toml").read_bytes()).hexdigest()
    if (venv / ".darom-stamp").read_text().strip() != want:
        # a venv bootstrapped from another checkout (a shared one): running bootstrap.sh here would reinstall
        # it and point its editable install at this checkout, under everyone else using it
        pytest.skip("the venv was bootstrapped from another checkout's environment.txt/pyproject.toml")
    proc = subprocess.run(["bash", str(ROOT / "scripts" / "bootstrap.sh")], capture_output=True, text=True,
                          timeout=120, env={**os.environ, "DAROM_VENV": str(venv)})
    assert proc.returncode == 0 and "reusing" in proc.stdout


def test_environment_pins_one_sumo_version_and_torch():
    pins = dict(line.split("==") for line in (ROOT / "environment.txt").read_text().splitlines()
                if "==" in line and not line.startswith("#"))
    assert pins["torch"] == "2.13.0"
    assert len({pins[p] for p in ("eclipse-sumo", "libsumo", "sumolib", "traci")}) == 1


@pytest.mark.sumo
def test_a_wheel_installs_without_the_repository_and_runs_an_episode(tmp_path):
    """Build the wheel from a copy of the tracked files (the checkout stays clean), install it
    without -e into a scratch folder and run one episode from a temp dir, with only that folder
    and the venv's site-packages on the path (-S: no .pth, so no editable install sneaks in)."""
    import sysconfig
    import tarfile

    src, target, cwd = tmp_path / "src", tmp_path / "site", tmp_path / "cwd"
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, capture_output=True,
                           text=True, check=True).stdout.split()
    with tarfile.open(tmp_path / "src.tar", "w") as tar:
        for f in files:
            if (ROOT / f).exists() or (ROOT / f).is_symlink():
                tar.add(ROOT / f, arcname=f, recursive=False)
    with tarfile.open(tmp_path / "src.tar") as tar:
        tar.extractall(src, filter="tar")
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.run([*pip, "wheel", "--no-deps", "--no-build-isolation", ".", "-w", str(tmp_path / "dist")],
                   cwd=src, check=True, capture_output=True, timeout=300)
    wheel, = (tmp_path / "dist").glob("darom-*.whl")
    subprocess.run([*pip, "install", "--no-deps", "--target", str(target), str(wheel)], check=True,
                   capture_output=True, timeout=300)
    assert (target / "darom" / "data" / "ngsim_us101_demand.json").is_file()
    assert not (target / "darom" / "data").is_symlink()
    cwd.mkdir()
    code = """
import darom, gymnasium as gym, numpy as np
from darom.results.tables import PAPER_RESULTS
assert darom.__file__.startswith(%r), darom.__file__
assert PAPER_RESULTS.is_file()
env = gym.make(darom.ENV_ID, difficulty="easy", config={"ego_time_limit_s": 10.0})
obs, info = env.reset(seed=0)
done, steps = False, 0
while not done:
    obs, r, terminated, truncated, info = env.step(np.array([1.0, 0.0], dtype=np.float32))
    done, steps = terminated or truncated, steps + 1
print("episode", steps, info["outcome"])
""" % str(target)
    env = {**{k: v for k, v in os.environ.items() if k != "PYTHONPATH"},
           "PYTHONPATH": os.pathsep.join([str(target), sysconfig.get_paths()["purelib"]])}
    proc = subprocess.run([sys.executable, "-S", "-c", code], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    steps, outcome = proc.stdout.split()[-2:]
    assert int(steps) > 50 and outcome in ("success", "collision", "no_merge")
