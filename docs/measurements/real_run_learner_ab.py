"""A real DAROM-GRU training run (Hard, the paper's road, laptop preset: batch 128, learning_starts 1000)
with the fast trainer's issue-24 kernels off ("off": the GRUCell loop, the row-wise attention; the
trainer as before issue 24) or on ("on": the defaults), timing train() (the learner) inside the run.

    PYTHONPATH=. OMP_NUM_THREADS=1 python docs/measurements/real_run_learner_ab.py off [TIMESTEPS]
    PYTHONPATH=. OMP_NUM_THREADS=1 python docs/measurements/real_run_learner_ab.py on [TIMESTEPS]

Prints: label, total seconds, train() calls and their seconds.
"""
import sys
import tempfile
import time

import torch

import darom.agents.fast_sac as fs
from darom.experiments.training import train

torch.set_num_threads(1)
label = sys.argv[1]
if label == "off":
    fs.FAST_OPTIONS.update({"fused_gru": False, "folded_attention": False})
original = fs.FastSAC.train
spent = [0.0, 0]


def timed(self, *args, **kwargs):
    start = time.perf_counter()
    original(self, *args, **kwargs)
    spent[0] += time.perf_counter() - start
    spent[1] += 1


fs.FastSAC.train = timed
start = time.perf_counter()
train("darom-gru", "hard", seed=0, timesteps=int(sys.argv[2]) if len(sys.argv) > 2 else 1300, preset="laptop",
      out=tempfile.mkdtemp(), progress_bar=False)
print(label, "total", round(time.perf_counter() - start, 1), "s; train() calls", spent[1], "seconds",
      round(spent[0], 1), flush=True)
