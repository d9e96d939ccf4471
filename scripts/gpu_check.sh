#!/usr/bin/env bash
# The GPU figures of issues 10 and 24, as one prepared script for a machine with a CUDA GPU:
#   1. python -m darom bench train --device cuda --ablate (stock vs fast SAC per encoder, batch 512 and 128,
#      and each idea of the fast trainer flipped alone, torch.compile, the fused GRU and the folded attention
#      included), with per trainer the counted matrix GFLOP of one update, the GPU's matrix rate at the update's
#      own products and fraction_of_limit, printed as the same table as on the CPU (bench_train_table.md);
#   2. a DAROM-GRU training of 50,000 env steps on Hard with the fast trainer on the GPU
#      (batch 512, the paper preset's SAC settings), timed end to end.
# Output: $OUT (default ./outputs/gpu_check) holds bench_train.json, bench_train_table.md, train.json,
# nvidia-smi.txt.
# Usage: bash scripts/gpu_check.sh [STEPS]   (STEPS: bench steps, default 300)
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
out="${OUT:-$root/outputs/gpu_check}"
python="${PYTHON:-$root/.venv/bin/python}"
steps="${1:-300}"
mkdir -p "$out"
cd "$root"
export PYTHONPATH="$root${PYTHONPATH:+:$PYTHONPATH}" OMP_NUM_THREADS=1 MPLBACKEND=Agg
nvidia-smi > "$out/nvidia-smi.txt" 2>&1 || true
"$python" -m darom bench train --device cuda --steps "$steps" --ablate --json | tail -n 1 > "$out/bench_train.json"
"$python" -c "import json, sys; from darom.bench.train import limit_table; print(limit_table(json.load(open(sys.argv[1]))))" \
  "$out/bench_train.json" | tee "$out/bench_train_table.md"
start=$(date +%s)
"$python" -m darom train --method darom-gru --difficulty hard --seed 0 --preset paper --timesteps 50000 \
  --set eval_freq=0 --set checkpoint_freq=25000 --device cuda --no-progress --out "$out/runs" --json \
  | tail -n 1 > "$out/train_result.json"
end=$(date +%s)
"$python" - "$out" "$start" "$end" <<'PY'
import json, sys, torch
out, start, end = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
seconds = end - start
json.dump({"gpu": torch.cuda.get_device_name(0), "env_steps": 50000, "seconds": seconds,
           "env_steps_per_s": round(50000 / seconds, 1)}, open(f"{out}/train.json", "w"))
print(open(f"{out}/train.json").read())
PY
