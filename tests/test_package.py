"""The package's set-up: SUMO missing fails fast with an install hint; the bootstrap is idempotent."""
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_import_without_libsumo_says_what_to_install():
    code = "import sys; sys.modules['libsumo'] = None; import darom"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0
    assert "SumoNotFoundError" in proc.stderr and "pip install eclipse-sumo==1.28.0" in proc.stderr


def test_import_without_sumo_home_says_what_to_install():
    code = "import sys; sys.modules['sumo'] = None; import darom"
    env = {k: v for k, v in os.environ.items() if k != "SUMO_HOME"}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=env)
    assert proc.returncode != 0 and "SUMO_HOME not found" in proc.stderr


def test_bootstrap_reuses_an_up_to_date_venv():
    venv = Path(sys.prefix)
    if not (venv / ".darom-stamp").exists():
        import pytest

        pytest.skip("not running inside the bootstrapped .venv")
    proc = subprocess.run(["bash", str(ROOT / "scripts" / "bootstrap.sh")], capture_output=True, text=True,
                          timeout=120, env={**os.environ, "DAROM_VENV": str(venv)})
    assert proc.returncode == 0 and "reusing" in proc.stdout


def test_environment_pins_one_sumo_version_and_torch():
    pins = dict(line.split("==") for line in (ROOT / "environment.txt").read_text().splitlines()
                if "==" in line and not line.startswith("#"))
    assert pins["torch"] == "2.13.0"
    assert len({pins[p] for p in ("eclipse-sumo", "libsumo", "sumolib", "traci")}) == 1
