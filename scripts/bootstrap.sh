#!/usr/bin/env bash
# Create or reuse the project's virtual environment (.venv) from environment.txt
# and install darom into it in editable mode. Idempotent: a stamp file records
# the hash of environment.txt and pyproject.toml; nothing is reinstalled while
# both are unchanged. Needs only Python 3.11 with venv and pip.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="${DAROM_VENV:-$root/.venv}"
python="${PYTHON:-python3}"
stamp="$venv/.darom-stamp"
want="$(cat "$root/environment.txt" "$root/pyproject.toml" | sha256sum | cut -d' ' -f1)"

if [ ! -x "$venv/bin/python" ]; then
  echo "[bootstrap] creating $venv with $($python --version 2>&1)"
  "$python" -m venv "$venv"
fi
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  log="$venv/bootstrap.log"
  echo "[bootstrap] installing environment.txt into $venv (first run takes a few minutes; log: $log)"
  if ! {
    "$venv/bin/python" -m pip install --upgrade pip "setuptools>=77" &&
    "$venv/bin/python" -m pip install -r "$root/environment.txt" &&
    "$venv/bin/python" -m pip install --no-deps --no-build-isolation -e "$root" &&
    "$venv/bin/python" -m ipykernel install --sys-prefix --name python3
  } >"$log" 2>&1; then
    echo "[bootstrap] installation failed; the end of $log:" >&2
    tail -n 40 "$log" >&2
    exit 1
  fi
  echo "$want" > "$stamp"
  echo "[bootstrap] done"
else
  echo "[bootstrap] reusing $venv"
fi
