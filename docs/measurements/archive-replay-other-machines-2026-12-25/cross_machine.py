"""The committed laptop archive replayed on a machine kind that played none of it (2026-12-25).

``python -m darom archive verify --sample 30 --seed 14 --json`` (verify.txt) replays 30 chunks at the
default tolerance (floats within 1e-6 relative). This script takes the same sample, says which machine kind
played each chunk, and replays the chunks that failed there to see what differs: every non-float field
(outcome, steps, safety overrides, ...) compared exactly, and the largest relative difference of each float
field. Run from the repository root: ``.venv/bin/python docs/measurements/<this folder>/cross_machine.py``.
"""
import json
import random
from collections import Counter
from pathlib import Path

from darom.experiments.archive import _read_entry
from darom.experiments.evaluation import EVALUATION_FORMAT
from darom.experiments.keys import machine
from darom.experiments.played import play_chunk
from darom.experiments.verify import _kind, replay_job

ARCHIVE, SAMPLE, SEED = Path("figures/laptop-episodes"), 30, 14
FAILED = {"darom-gru_hard_bursty_s1_00000-00034_a60afd7cdfa3.json",  # verify.txt's error: lines
          "darom-transformer_hard_uniform_s0_00000-00034_f617754a26c4.json",
          "darom-transformer_hard_uniform_s1_00000-00034_aaa779f3f0f7.json",
          "drl-ormoc_hard_uniform_s1_00000-00034_7599e4b4fa9b.json"}

candidates = []
for path in sorted(ARCHIVE.glob("*.json")):  # as darom.experiments.verify.verify_archive chooses
    entry = _read_entry(path)
    if entry is None or entry["identity"].get("format") != EVALUATION_FORMAT:
        continue
    job = replay_job(entry["identity"], ARCHIVE, entry.get("env_override"))
    if job is not None:
        candidates.append((path, entry, job))
chosen = sorted(random.Random(SEED).sample(candidates, SAMPLE), key=lambda c: c[0].name)
print(f"replayed on: {_kind(machine())}")
kinds = Counter((_kind(e.get("machine")), p.name in FAILED) for p, e, _ in chosen)
for (kind, failed), n in sorted(kinds.items()):
    print(f"{n:3d} chunks played on {kind}: {'failed' if failed else 'verified'} at 1e-6")
for path, entry, job in chosen:
    if path.name not in FAILED:
        continue
    replayed = json.loads(json.dumps(play_chunk(job)))
    exact, floats = Counter(), {}
    for old, new in zip(entry["episodes"], replayed):
        for key, a in old.items():
            b = new.get(key)
            if isinstance(a, float) and isinstance(b, float):
                rel = 0.0 if a == b else abs(a - b) / max(abs(a), abs(b))
                floats[key] = max(floats.get(key, 0.0), rel)
            else:
                exact[key] += a == b and type(a) is type(b)
    n = len(entry["episodes"])
    same = all(v == n for v in exact.values())
    top = sorted(floats.items(), key=lambda kv: -kv[1])[:4]
    print(f"{path.name}: {n} episodes; non-float fields ({', '.join(sorted(exact))}) "
          f"{'all equal' if same else 'DIFFER: ' + str({k: n - v for k, v in exact.items() if v != n})}; "
          f"largest float differences: {', '.join(f'{k} {v:.1e}' for k, v in top)}")
