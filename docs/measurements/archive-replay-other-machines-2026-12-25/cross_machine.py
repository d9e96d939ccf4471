"""The committed laptop archive replayed on a machine kind that played none of it (2026-12-25).

Replays the sample of ``python -m darom archive verify --sample 30 --seed 14`` (verify.txt) through
:func:`darom.experiments.verify.verify_archive`, says which machine kind played each chunk, and replays the
chunks that failed at the default tolerance (floats within 1e-6 relative) again to see what differs: every
non-float field (outcome, steps, safety overrides, ...) compared exactly, and the largest relative
difference of each float field. Run from the repository root (about 20 min on 2 cores):
``.venv/bin/python docs/measurements/archive-replay-other-machines-2026-12-25/cross_machine.py``.
"""
import json
from collections import Counter
from pathlib import Path

from darom.experiments.archive import _read_entry
from darom.experiments.keys import machine
from darom.experiments.played import play_chunk
from darom.experiments.verify import _kind, replay_job, verify_archive

ARCHIVE = Path("figures/laptop-episodes")
result = verify_archive(ARCHIVE, sample=30, seed=14)
failed = [name for name, _ in result.failures]
entries = {name: _read_entry(ARCHIVE / name) for name in [*result.verified, *failed]}
print(f"replayed on: {_kind(machine())}")
kinds = Counter((_kind(entries[name].get("machine")), name in failed) for name in entries)
for (kind, bad), n in sorted(kinds.items()):
    print(f"{n:3d} chunks played on {kind}: {'failed' if bad else 'verified'} at 1e-6")
for name in failed:
    entry = entries[name]
    replayed = json.loads(json.dumps(play_chunk(replay_job(entry["identity"], ARCHIVE, entry.get("env_override")))))
    exact, floats = Counter(), {}
    for old, new in zip(entry["episodes"], replayed):
        for key, a in old.items():
            b = new.get(key)
            if isinstance(a, float) and isinstance(b, float):
                floats[key] = max(floats.get(key, 0.0), 0.0 if a == b else abs(a - b) / max(abs(a), abs(b)))
            else:
                exact[key] += a == b and type(a) is type(b)
    n = len(entry["episodes"])
    same = all(v == n for v in exact.values())
    top = sorted(floats.items(), key=lambda kv: -kv[1])[:4]
    print(f"{name}: {n} episodes; non-float fields ({', '.join(sorted(exact))}) "
          f"{'all equal' if same else 'DIFFER: ' + str({k: n - v for k, v in exact.items() if v != n})}; "
          f"largest float differences: {', '.join(f'{k} {v:.1e}' for k, v in top)}")
