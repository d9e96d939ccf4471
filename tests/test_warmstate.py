"""Warm states: a restored steady-state road is the replayed warm-up, vehicle for vehicle (real SUMO)."""
from __future__ import annotations

import os

import gymnasium as gym
import numpy as np
import pytest

import darom
from darom._sumo import require_libsumo
from darom.scenario import warmstate as ws

ls = require_libsumo()
WARM = {"road": "steady", "warmup_s": 30.0, "settle_max_s": 2.0, "warm_state_buckets": 4}


def _snapshot() -> list[tuple]:
    return [(v, ls.vehicle.getPosition(v), ls.vehicle.getSpeed(v), ls.vehicle.getLaneIndex(v), ls.vehicle.getTau(v),
             ls.vehicle.getMaxSpeed(v), ls.vehicle.getSpeedMode(v)) for v in sorted(ls.vehicle.getIDList())]


def _traffic(base, bring, steps: int = 300) -> list[list[tuple]]:
    """Snapshots at the warm state and over the next ``steps`` steps (profiles from a fixed rng)."""
    bring()
    rng = np.random.default_rng(0)
    out = [_snapshot()]
    for _ in range(steps):
        base._traffic_step(rng)
        out.append(_snapshot())
    return out


def test_key_and_cache_file_handling(tmp_path) -> None:
    assert ws.warm_key(a=1, b=[2]) == ws.warm_key(b=[2], a=1) != ws.warm_key(a=1, b=[3])
    assert ws.bucket_sumo_seed(3) == ws.bucket_sumo_seed(3) != ws.bucket_sumo_seed(4)
    cache = ws.WarmStateCache(tmp_path / "c")
    calls = []

    def failing(path: str) -> None:
        open(path, "w").write("<half")
        raise RuntimeError("killed while writing")

    with pytest.raises(RuntimeError):
        cache.get("k", failing)
    assert not any((tmp_path / "c").iterdir())  # no half file left behind, no temp file either
    state = '<?xml version="1.0"?>\n<snapshot>\n</snapshot>\n'  # what SUMO's saveState writes, in short
    path = cache.get("k", lambda p: (calls.append(p), open(p, "w").write(state)))
    assert path.read_text() == state and cache.get("k", lambda p: calls.append(p)) == path
    assert len(calls) == 1 and calls[0].endswith(".xml") and os.path.dirname(calls[0]) == str(path.parent)


@pytest.mark.sumo
def test_restored_state_equals_replayed_warmup(tmp_path) -> None:
    env = gym.make(darom.ENV_ID, difficulty="hard", config={**WARM, "warm_state_dir": str(tmp_path)})
    base = env.unwrapped
    try:
        replayed = _traffic(base, lambda: base._replay_warmup(2), steps=600)
        built = _traffic(base, lambda: base._bring_to_warm_state(2), steps=600)  # cache miss: build, save, load
        assert len(list(tmp_path.glob("warm-*.xml"))) == base.warm_offsets() == 2  # t = 30 s and 32 s
        restored = _traffic(base, lambda: base._bring_to_warm_state(2), steps=600)  # cache hit
        assert built == restored  # a restored state is deterministic
        assert len(replayed[0]) > 20  # a filled road, not an empty one
        assert {mode for *_, mode in replayed[0]} == {31, 32}  # aggressive drivers' speedMode 32 survives
        # ids, positions, speeds, lanes, tau, maxSpeed, speedMode: exact at the restore and for 5 s after
        assert restored[:51] == replayed[:51]
        # later SUMO's unsaved lane-change memory lets single lane changes differ: same traffic statistically
        n_rep, n_res = (np.mean([len(s) for s in run]) for run in (replayed, restored))
        v_rep, v_res = (np.mean([np.mean([v[2] for v in s]) for s in run]) for run in (replayed, restored))
        assert n_res == pytest.approx(n_rep, rel=0.05) and v_res == pytest.approx(v_rep, rel=0.05)
        # the state at offset 1 is the same continuous warm-up 2 s later
        base._start_traffic(ws.bucket_sumo_seed(2))
        rng = ws.bucket_rng(2)
        for _ in range(320):
            base._traffic_step(rng)
        later = _snapshot()
        assert _traffic(base, lambda: base._bring_to_warm_state(2, 1), steps=0)[0] == later != replayed[0]
        other = _traffic(base, lambda: base._bring_to_warm_state(3), steps=0)
        assert other[0] != replayed[0] and base.warm_state_key(2) != base.warm_state_key(3)
    finally:
        env.close()


@pytest.mark.sumo
def test_cache_on_and_off_give_the_same_episode(tmp_path) -> None:
    actions = np.random.default_rng(1).uniform([-1, -1.5], [3, 1.5], size=(120, 2)).astype(np.float32)
    runs = []
    for cached in (False, True, True):
        env = gym.make(darom.ENV_ID, difficulty="medium",
                       config={**WARM, "warm_state_cache": cached, "warm_state_dir": str(tmp_path)})
        try:
            if not cached:  # some SUMO history first: the warm state must not depend on it
                env.reset(seed=3)
            obs, info = env.reset(seed=7)
            seq = [obs]
            for a in actions:
                obs, r, te, tr, _ = env.step(a)
                seq.append(obs)
                if te or tr:
                    break
            runs.append((info["warm_bucket"], info["settle_s"], np.stack(seq)))
        finally:
            env.close()
    for bucket, settle, seq in runs[1:]:
        assert (bucket, settle) == runs[0][:2]
        np.testing.assert_array_equal(seq, runs[0][2])


@pytest.mark.sumo
def test_seeds_of_one_bucket_still_differ(tmp_path) -> None:
    env = gym.make(darom.ENV_ID, difficulty="hard",
                   config={**WARM, "warm_state_buckets": 1, "warm_state_dir": str(tmp_path)})
    try:
        by_settle = {}
        for seed in range(8):
            obs, info = env.reset(seed=seed)
            assert info["warm_bucket"] == 0 and info["entry_time"] == pytest.approx(30.0 + info["settle_s"])
            by_settle.setdefault(info["settle_s"], obs)
        assert len(by_settle) >= 4  # the settling time is drawn from the episode's seed
        firsts = list(by_settle.values())
        assert all(not np.array_equal(a[1:], b[1:]) for i, a in enumerate(firsts) for b in firsts[i + 1:])
    finally:
        env.close()
