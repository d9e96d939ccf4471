#!/usr/bin/env bash
# Run the DAROM test suite: creates or reuses .venv, then runs pytest.
# Extra arguments go to pytest, e.g. ./run_tests.sh -k delay -x
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
bash "$root/scripts/bootstrap.sh"
cd "$root"
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}" MPLBACKEND=Agg PYTHONHASHSEED=0
exec "$root/.venv/bin/python" -m pytest -ra "$@"
