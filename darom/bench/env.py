"""``python -m darom bench env``: environment speed against bare SUMO on the same road.

Measured in one process (one libsumo at a time), wall clock and process CPU time:

* ``env_steps_per_s``: ``env.step`` calls per second with uniformly random
  actions (drawn up front from a seeded numpy Generator, so the sampler is not
  timed), resetting whenever an episode ends; every reset (SUMO reload, warm-up,
  ego insertion) is inside the timed span.
* ``sumo_steps_per_s``: bare ``libsumo.simulationStep()`` per second on the same
  network and route file (same demand, no ego, no control, no observation),
  continuous from a load of the same steady-state road (a warm state). Half of the bare steps run before
  the env and half after, so drift in machine load hits both sides alike.
* ``ratio = env_steps_per_s / sumo_steps_per_s`` (target >= 0.6), and the same
  from CPU time (``cpu_ratio``), which is steadier on a shared machine.
* ``sumo_same_work_steps_per_s`` and ``same_work_ratio``: bare SUMO replaying the
  env run's structure (per episode one load of a warm state, the mean settling
  after it and the same number of steps, no Python env layer), i.e. what the env
  costs over SUMO doing the same simulated work.
* Warm states met by the timed runs are built in an untimed pass first (the
  same seeds), so the rates are those of a filled cache.
* ``scripted_*``: ``--episodes`` real-length episodes of
  :class:`darom.agents.policies.GapMergePolicy` (merges when the gap is free), only
  ``env.step``/``env.reset`` timed: steps per second, mean episode length, outcomes.
* Reset cost, both in this run, :data:`RESETS` resets each, ms per reset:
  ``reset_ms_before``: the reset as it was before warm states (reload SUMO,
  replay the release's 10 s warm-up from an empty road with the driver
  profiles, insert the ego, subscribe); ``reset_ms_after``: ``env.reset`` of
  the steady-state road (restore the cached warm state, settle 0..10 s, insert
  the ego), the cache filled beforehand (``reset_ms_cold``: the first resets,
  which build the states, reported apart); ``reset_ratio = after / before``,
  and the same from process CPU time (``reset_cpu_*``). ``reset_ms_paper``: ``env.reset`` of the
  paper's road (the default, ``road = "paper"``: a SUMO seed per episode, 10 s replayed from an empty
  road, the ego inserted), timed in the same run; ``reset_paper_ratio = paper / before`` (about 1: the
  paper's reset is the release's).
* Everything else runs on the steady road (``road = "steady"``), whose saved warm states give bare
  SUMO a filled road to step.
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

RESETS = 20  # resets timed per reset variant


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


def _random_run(env: Any, actions: np.ndarray, seed: int, clock: _Clock) -> tuple[Counter, list[int], int]:
    """The random-action run (timed by ``clock``, resets included): outcomes, episode lengths, steps left."""
    outcomes, lengths, n = Counter(), [], 0
    with clock:
        env.reset(seed=seed)
        for a in actions:
            _, _, terminated, truncated, info = env.step(a)
            n += 1
            if terminated or truncated:
                outcomes[info["outcome"]] += 1
                lengths.append(n)
                n = 0
                env.reset()
    return outcomes, lengths, n


def _reset_before(ls: Any, base: Any, route_file: str, seed: int) -> None:
    """The reset as it was before warm states: reload, 10 s warm-up with profiles, ego insertion."""
    from darom.scenario.demand import EGO_ID

    args = [route_file if a == base.route_file else a for a in base.sumo_args(seed)]
    ls.simulation.load(args)
    rng = np.random.default_rng(seed)
    while True:
        ls.simulationStep()
        departed = ls.simulation.getDepartedIDList()
        base._apply_profiles(departed, rng)
        if EGO_ID in departed:
            break
    ls.vehicle.setSpeedMode(EGO_ID, 32)
    ls.vehicle.setLaneChangeMode(EGO_ID, 0)
    ls.vehicle.subscribeContext(EGO_ID, ls.CMD_GET_VEHICLE_VARIABLE, 51.0, [ls.VAR_POSITION, ls.VAR_SPEED])


def _reset_costs(env: Any, keep_dir: str, seed: int) -> dict[str, float]:
    """Milliseconds per reset before (replayed 10 s warm-up) and after (restored steady state)."""
    from darom.scenario import demand as dm

    base = env.unwrapped
    old_route = os.path.join(keep_dir, "release.rou.xml")
    dm.write_route_file(old_route, base.lane_vph, 10.0, depart_speed=base.config["depart_speed"])
    seeds = [seed + 1000 + i for i in range(RESETS)]
    cold = _Clock()
    with cold:
        for s in seeds:  # fills the cache (some buckets may be there already)
            env.reset(seed=s)
    after = _Clock()
    with after:
        for s in seeds:
            env.reset(seed=s)
    before = _Clock()
    with before:
        for s in seeds:
            _reset_before(base._ls, base, old_route, s)
    ms = 1000.0 / RESETS
    return {"reset_ms_before": before.wall * ms, "reset_ms_after": after.wall * ms,
            "reset_ms_cold": cold.wall * ms, "reset_ratio": after.wall / before.wall, "resets": RESETS,
            "reset_cpu_ms_before": before.cpu * ms, "reset_cpu_ms_after": after.cpu * ms,
            "reset_cpu_ratio": after.cpu / before.cpu}


def _paper_reset_cost(difficulty: str, seed: int, before_ms: float) -> dict[str, float]:
    """Milliseconds per ``env.reset`` of the paper's road, against the release's replayed reset (``before_ms``)."""
    import gymnasium as gym

    import darom

    env = gym.make(darom.ENV_ID, difficulty=difficulty, config={"road": "paper"})
    try:
        env.reset(seed=seed)  # untimed: starts SUMO
        clock = _Clock()
        with clock:
            for i in range(RESETS):
                env.reset(seed=seed + 1000 + i)
    finally:
        env.close()
    ms = clock.wall * 1000.0 / RESETS
    return {"reset_ms_paper": ms, "reset_cpu_ms_paper": clock.cpu * 1000.0 / RESETS,
            "reset_paper_ratio": ms / before_ms}


def _scripted(env: Any, episodes: int, seed: int) -> dict[str, Any]:
    """Real-length episodes of GapMergePolicy; only env.reset/env.step are timed."""
    from darom.agents.policies import GapMergePolicy

    policy, clock, steps, outcomes = GapMergePolicy(), _Clock(), [], Counter()
    for k in range(episodes):  # untimed: build the warm states these episodes meet
        env.reset(seed=seed + k)
    for k in range(episodes):
        with clock:
            obs, _ = env.reset(seed=seed + k)
        n = 0
        while True:
            action, _ = policy.predict(obs)
            with clock:
                obs, _, terminated, truncated, info = env.step(action)
            n += 1
            if terminated or truncated:
                break
        steps.append(n)
        outcomes[info["outcome"]] += 1
    return {"scripted_episodes": episodes, "scripted_mean_episode_steps": float(np.mean(steps)),
            "scripted_outcomes": dict(outcomes), "scripted_steps_per_s": sum(steps) / clock.wall}


def bench(args: argparse.Namespace) -> dict[str, Any]:
    """Measure env and bare-SUMO step rates; returns the figures (see module docstring).

    :param args: ``difficulty``, ``steps``, ``seed`` (from ``python -m darom bench``)
    """
    import gymnasium as gym

    import darom
    from darom._sumo import require_libsumo
    from darom.scenario import warmstate as ws

    steps, seed = int(args.steps), int(args.seed)
    if steps <= 0:
        raise ValueError(f"--steps must be > 0, got {steps}")
    ls = require_libsumo()
    actions = np.random.default_rng(seed).uniform(-5.0, 5.0, size=(steps, 2)).astype(np.float32)
    env = gym.make(darom.ENV_ID, difficulty=args.difficulty, config={"road": "steady"})
    base = env.unwrapped
    keep_dir = tempfile.mkdtemp(prefix="darom-bench-")
    try:
        route = shutil.copy(base.route_file, os.path.join(keep_dir, "onramp.rou.xml"))
        # bare SUMO runs on the same steady-state road: bucket 0's warm state
        base.prepare_warm_states(1)
        ls.close()
        state = str(base._warm_cache.path(base.warm_state_key(0)))
        sumo_args = [route if a == base.route_file else a for a in base.sumo_args(ws.bucket_sumo_seed(0))]
        sumo_args += ["--load-state", state]
        bare = _Clock()
        _bare(ls, sumo_args, steps // 2, bare, started=False)
        ls.close()
        _random_run(env, actions, seed, _Clock())  # untimed: builds the warm states the timed run meets
        clock = _Clock()
        outcomes, lengths, n = _random_run(env, actions, seed, clock)
        scripted = _scripted(env, int(args.episodes), seed)
        resets = _reset_costs(env, keep_dir, seed)
        warmup_steps = base._state_every_steps() // 2 + 1  # mean settling after a saved state + insertion
        env.close()
        resets.update(_paper_reset_cost(args.difficulty, seed, resets["reset_ms_before"]))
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
        **scripted, **resets,
    }
