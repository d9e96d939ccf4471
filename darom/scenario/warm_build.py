"""The child process of :func:`darom.scenario.warmstate.build_in_subprocess`:
``python -m darom.scenario.warm_build`` reads one job (JSON on stdin: difficulty, env config,
bucket, paths) and writes that bucket's warm states with a fresh env and its own libsumo.
"""
from __future__ import annotations

import json
import sys

from darom.scenario.env import OnRampMergeEnv


def main() -> None:
    """Read the job from stdin and replay the bucket's warm-up, saving its states."""
    job = json.loads(sys.stdin.read())
    env = OnRampMergeEnv(job["difficulty"], config=job["config"])
    try:
        env._replay_warmup(job["bucket"], save_to=job["paths"])
    finally:
        env.close()


if __name__ == "__main__":
    main()
