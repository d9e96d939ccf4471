"""The fast trainer's gradient step with single options flipped, timed in alternating rounds in one process.

    PYTHONPATH=. OMP_NUM_THREADS=1 python docs/measurements/ab_update.py ENCODER BATCH [OPTION=0|1 ...]

e.g. ``gru 128 fused_gru=0``: the fast trainer as is and with the fused GRU off; per model updates/s of
``train()`` alone (the fastest of ROUNDS rounds of UPD steps, environment variables, default 5 and 10) and
the limit figures of ``darom.bench.train.update_limit``.
"""
import os
import sys

import torch

from darom.bench.train import _model, update_limit, update_seconds

torch.set_num_threads(1)
encoder, batch = sys.argv[1], int(sys.argv[2])
variants = {"fast": None, **{f"fast_{o}": {o.split("=")[0]: o.split("=")[1] == "1"} for o in sys.argv[3:]}}
models = {}
for name, options in variants.items():
    models[name] = _model("fast", encoder, batch, 10_000, batch, 0, "cpu", options)
    models[name].learn(batch + 10)
seconds = update_seconds(models, batch, updates=int(os.environ.get("UPD", 10)), rounds=int(os.environ.get("ROUNDS", 5)))
for name, model in models.items():
    print(name, encoder, batch, f"{1 / seconds[name]:.2f} updates/s", update_limit(model, batch, seconds[name]),
          flush=True)
