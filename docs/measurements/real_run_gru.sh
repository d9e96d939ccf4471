#!/usr/bin/env bash
# Env steps/s of a real DAROM-GRU training run (Hard, the paper's road, laptop preset: batch 128,
# learning_starts 1000, fast trainer) with the code of a given tree, timed end to end (wall-clock and CPU
# seconds of the process: the CPU time is less disturbed by other jobs on a shared machine).
# Usage: bash docs/measurements/real_run_gru.sh TREE LABEL [TIMESTEPS]
#   TREE: a folder holding the darom package to run (put first on PYTHONPATH), e.g. the repository root
#   LABEL: name of the output folder under ${OUT:-/tmp/real_run_gru}
# Prints one JSON line: label, timesteps, seconds, env_steps_per_s, cpu_seconds, env_steps_per_cpu_s.
set -euo pipefail
tree="$1"; label="$2"; steps="${3:-2500}"
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
python="${PYTHON:-$root/.venv/bin/python}"
out="${OUT:-/tmp/real_run_gru}/$label"
rm -rf "$out"; mkdir -p "$out"
export PYTHONPATH="$tree" OMP_NUM_THREADS=1 MPLBACKEND=Agg
start=$(date +%s.%N)
/usr/bin/time -f "%U %S" -o "$out/cpu.txt" nice "$python" -m darom train --method darom-gru --difficulty hard \
  --seed 0 --preset laptop --timesteps "$steps" --no-progress --out "$out/runs" --json > "$out/train.log" 2>&1
end=$(date +%s.%N)
"$python" - "$label" "$steps" "$start" "$end" "$out" <<'PY'
import json, sys
label, steps, start, end, out = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4]), sys.argv[5]
cpu = sum(float(v) for v in open(f"{out}/cpu.txt").read().split()[-2:])  # user + system CPU seconds
line = json.dumps({"label": label, "timesteps": steps, "seconds": round(end - start, 1),
                   "env_steps_per_s": round(steps / (end - start), 2), "cpu_seconds": round(cpu, 1),
                   "env_steps_per_cpu_s": round(steps / cpu, 2)})
open(f"{out}/speed.json", "w").write(line + "\n")
print(line)
PY
