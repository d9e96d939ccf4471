"""The benchmarks run and print their figures as one JSON line (no timing is asserted)."""
import json
import subprocess
import sys

import pytest

from darom.bench.memory import buffer_bytes


def _bench(*args, timeout=600):
    proc = subprocess.run([sys.executable, "-m", "darom", "bench", *args, "--json"], capture_output=True, text=True,
                          timeout=timeout)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_replay_buffer_bytes_follow_sb3s_arrays():
    n = 1000
    # observations and next observations (134 float32 each), actions (2), reward, done, timeout (float32)
    assert buffer_bytes(n) == n * (2 * 134 + 2 + 3) * 4
    assert buffer_bytes(n, optimize=True) < buffer_bytes(n)


def test_memory_bench_reports_the_paper_buffer():
    out = _bench("memory")
    assert out["transitions"] == 1_000_000
    assert out["replay_buffer_gb"] == pytest.approx(1.092, abs=0.01)


@pytest.mark.sumo
def test_env_bench_reports_env_and_sumo_speed():
    out = _bench("env", "--difficulty", "easy", "--steps", "300", "--episodes", "1")
    assert out["env_steps_per_s"] > 0 and out["sumo_steps_per_s"] > 0
    assert out["ratio"] == pytest.approx(out["env_steps_per_s"] / out["sumo_steps_per_s"], rel=1e-6)
    # reset cost before (replayed 10 s warm-up) and after (restored steady state), and a scripted run
    assert out["reset_ms_before"] > 0 and out["reset_ms_after"] > 0 and out["resets"] == 20
    assert out["reset_ratio"] == pytest.approx(out["reset_ms_after"] / out["reset_ms_before"], rel=1e-6)
    assert out["scripted_episodes"] == 1 and sum(out["scripted_outcomes"].values()) == 1
    assert out["scripted_mean_episode_steps"] > 50  # a real-length episode: ramp, merge, downstream


@pytest.mark.sumo
@pytest.mark.slow
def test_evaluate_bench_compares_one_and_two_workers():
    out = _bench("evaluate", "--difficulty", "easy", "--episodes", "2", "--steps", "100")
    assert out["episodes"] == 4 and out["episode_limit_s"] == pytest.approx(20.0)
    assert out["speedup_2w"] == pytest.approx(out["episodes_per_s_2w"] / out["episodes_per_s_1w"])
