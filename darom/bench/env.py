"""``python -m darom bench env``: environment speed against bare SUMO on the same road.

Measured in one process (one libsumo at a time), wall clock and process CPU time:

* ``env_steps_per_s``: ``env.step`` calls per second with uniformly random
  actions (drawn up front from a seeded numpy Generator, so the sampler is not
  timed), resetting whenever an episode ends; every reset (SUMO reload, warm-up,
  ego insertion) is inside the timed span.
* ``sumo_steps_per_s``: bare ``libsumo.simulationStep()`` per second on the same
  network and route file (same demand, ego included, no control, no
  observation), continuous from a fresh load. Half of the bare steps run before
  the env and half after, so drift in machine load hits both sides alike.
* ``ratio = env_steps_per_s / sumo_steps_per_s`` (target >= 0.6), and the same
  from CPU time (``cpu_ratio``), which is steadier on a shared machine.
* ``sumo_same_work_steps_per_s`` and ``same_work_ratio``: bare SUMO replaying the
  env run's structure (one load, warm-up and the same number of steps per
  episode, no Python env layer), i.e. what the env costs over SUMO doing the
  same simulated work.
"""
from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from collections import Counter
from typing import Any

import numpy as np


class _Clock:
    """Accumulates wall and CPU seconds of timed blocks."""

    def __init__(self) -> None:
        self.wall = 0.0
        self.cpu = 0.0

    def __enter__(self) -> "_Clock":
        self._w, self._c = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.wall += time.perf_counter() - self._w
        self.cpu += time.process_time() - self._c


def _bare(ls: Any, args: list[str], steps: int, clock: _Clock, started: bool) -> None:
    from darom._sumo import sumo_binary

    with clock:
        if started:
            ls.simulation.load(args)
        else:
            ls.start([sumo_binary("sumo"), *args])
        for _ in range(steps):
            ls.simulationStep()


def bench(args: argparse.Namespace) -> dict[str, Any]:
    """Measure env and bare-SUMO step rates; returns the figures (see module docstring).

    :param args: ``difficulty``, ``steps``, ``seed`` (from ``python -m darom bench``)
    """
    import gymnasium as gym

    import darom
    from darom._sumo import require_libsumo

    steps, seed = int(args.steps), int(args.seed)
    if steps <= 0:
        raise ValueError(f"--steps must be > 0, got {steps}")
    ls = require_libsumo()
    actions = np.random.default_rng(seed).uniform(-5.0, 5.0, size=(steps, 2)).astype(np.float32)
    env = gym.make(darom.ENV_ID, difficulty=args.difficulty)
    base = env.unwrapped
    keep_dir = tempfile.mkdtemp(prefix="darom-bench-")
    try:
        route = shutil.copy(base.route_file, os.path.join(keep_dir, "onramp.rou.xml"))
        sumo_args = [route if a == base.route_file else a for a in base.sumo_args(seed)]
        bare = _Clock()
        _bare(ls, sumo_args, steps // 2, bare, started=False)
        ls.close()
        clock, outcomes, lengths, n = _Clock(), Counter(), [], 0
        with clock:
            env.reset(seed=seed)
            for i in range(steps):
                _, _, terminated, truncated, info = env.step(actions[i])
                n += 1
                if terminated or truncated:
                    outcomes[info["outcome"]] += 1
                    lengths.append(n)
                    n = 0
                    env.reset()
        warmup_steps = int(round(base.config["warmup_s"] / 0.1)) + 1
        env.close()
        _bare(ls, sumo_args, steps - steps // 2, bare, started=False)
        same = _Clock()  # bare replay of the env run's episode structure
        for k, length in enumerate(lengths + ([n] if n else [])):
            _bare(ls, sumo_args, warmup_steps + length, same, started=k > 0)
        ls.close()
    finally:
        env.close()
        shutil.rmtree(keep_dir, ignore_errors=True)
    env_rate, sumo_rate = steps / clock.wall, steps / bare.wall
    return {
        "difficulty": args.difficulty, "steps": steps, "seed": seed,
        "episodes": len(lengths), "outcomes": dict(outcomes),
        "mean_episode_steps": float(np.mean(lengths)) if lengths else float(steps),
        "env_steps_per_s": env_rate, "sumo_steps_per_s": sumo_rate, "ratio": env_rate / sumo_rate,
        "env_cpu_steps_per_s": steps / clock.cpu, "sumo_cpu_steps_per_s": steps / bare.cpu,
        "cpu_ratio": bare.cpu / clock.cpu,
        "sumo_same_work_steps_per_s": steps / same.wall, "same_work_ratio": same.wall / clock.wall,
    }
