"""torch.compile of the fixed-shape networks against the eager fast trainer: gradient steps per CPU
second of FastSAC.train() on the bench's dummy augmented states, one torch thread.

Usage: python docs/measurements/compile_train_step.py ENCODER BATCH  (output: compile_train_step.txt)
"""
import sys
import time

import torch
from stable_baselines3.common.logger import configure
from darom.bench.train import _model
torch.set_num_threads(1)
enc, batch = sys.argv[1], int(sys.argv[2])

res = {}
for name in ("fast", "fast+compile"):
    m = _model("fast", enc, batch, 5000, 600, 0, "cpu")
    m.set_logger(configure(None, [""]))
    m.learn(600)
    if name.endswith("compile"):
        m.fast_options["compile"] = True
        m._compile()
    t0 = time.process_time()
    m.train(20, batch)  # warm-up / compile
    print(name, "warmup cpu s", round(time.process_time() - t0, 1), flush=True)
    best = []
    for r in range(3):
        t0 = time.process_time()
        m.train(100, batch)
        best.append(100 / (time.process_time() - t0))
    res[name] = max(best)
    print(name, [round(b, 1) for b in best], flush=True)
print(enc, batch, "speedup of compile over fast:", round(res["fast+compile"] / res["fast"], 3))
