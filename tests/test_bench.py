"""The benchmarks run and print their figures as one JSON line (no timing is asserted)."""
import json
import os
import subprocess
import sys

import numpy as np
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


def test_train_bench_reports_stock_and_fast_per_encoder_and_batch():
    import argparse

    import torch

    from darom.bench.train import bench

    threads = torch.get_num_threads()
    out = bench(argparse.Namespace(steps=3, seed=0, encoders=["gru"], batch_sizes=[16, 8],
                                   learning_starts=20, equal_steps=2, device="cpu", ablate=True, updates=2))
    assert out["batch_sizes"] == [16, 8] and out["obs_size"] == 134 and out["device"] == "cpu"
    for batch in (16, 8):
        rows = out[f"batch_{batch}"]
        assert set(rows) == {"gru"}
        for row in rows.values():
            assert row["speedup"] == pytest.approx(row["fast_steps_per_s"] / row["stock_steps_per_s"], rel=0.02)
            assert 0 <= row["max_param_diff"] < 1e-4  # same math: float32 rounding only
            assert 0 <= row["max_param_rel_diff"] < 1e-2
            assert "fast_fused_adam_off_speedup" in row and "fast_critic_ensemble_on_speedup" in row
            assert "fast_compile_on_speedup" in row  # torch.compile, off by default, timed on
            assert "fast_fused_gru_off_update_speedup" in row and "fast_folded_attention_off_updates_per_s" in row
            for trainer in ("stock", "fast"):  # the counted matrix work and the measured limit
                assert row[f"{trainer}_gflop_per_update"] > 0 and row[f"{trainer}_matmuls_per_update"] > 0
                assert row[f"{trainer}_limit_gflops_per_s"] > 0 and row[f"{trainer}_updates_per_s"] > 0
                assert 0 < row[f"{trainer}_fraction_of_limit"] == pytest.approx(
                    row[f"{trainer}_achieved_gflops_per_s"] / row[f"{trainer}_limit_gflops_per_s"], rel=0.02, abs=2e-3)
                assert row[f"{trainer}_achieved_gflops_per_s"] == pytest.approx(
                    row[f"{trainer}_gflop_per_update"] * row[f"{trainer}_updates_per_s"], rel=0.02, abs=0.02)
    assert torch.get_num_threads() == threads  # restored after the one-thread measurement


def test_train_bench_json_carries_the_limit():
    out = _bench("train", "--steps", "2", "--encoders", "none", "--batch-sizes", "8", "--updates", "2")
    row = out["batch_8"]["none"]
    assert row["fast_fraction_of_limit"] > 0 and row["stock_fraction_of_limit"] > 0
    assert row["fast_gflop_per_update"] > 0 and row["fast_limit_gflops_per_s"] > 0 and row["update_speedup"] > 0
    from darom.bench.train import limit_table

    table = limit_table(out).splitlines()  # the table of the measurements page and scripts/gpu_check.sh
    assert len(table) == 3 and table[2].startswith("| 8 | none | ") and "fraction_of_limit" in table[0]


def test_limit_counts_and_records_every_matrix_product():
    import torch

    from darom.bench.limit import limit_figures, matmul_flops, matmul_seconds, record_matmuls

    a, w, b = torch.randn(8, 5, requires_grad=True), torch.randn(7, 5, requires_grad=True), torch.randn(7)
    out = torch.empty(8, 7)
    h = torch.randn(3, 4, 6)

    def step():
        torch.nn.functional.linear(a, w, b).sum().backward()  # addmm, then two mm in the backward
        torch.addmm(b, a.detach(), w.detach().t(), out=out)  # an out= product counts too
        torch.bmm(h, h.transpose(1, 2))

    record = record_matmuls(step)
    assert record.flops == 2 * (4 * 8 * 5 * 7 + 3 * 4 * 6 * 4)  # FlopCounterMode: 2 per multiply-add
    ops = {op.__name__ for op, _, _ in record.calls}
    assert ops == {"addmm.default", "mm.default", "bmm.default"} and len(record.calls) == 5
    replayed = [matmul_flops(op, tuple(torch.empty_strided(s, st) for s, st in t)) for op, t, _ in record.calls]
    assert sum(replayed) == record.flops  # the replay multiplies what was counted
    assert any(st[0] == 1 for _, t, _ in record.calls for _, st in t)  # transposed operands kept
    assert sum(record.shapes.values()) == 5 and "bmm 3×4×6·3×6×4" in record.shapes
    assert matmul_seconds(record, repeats=1) > 0
    figures = limit_figures(record, update_seconds=1.0, repeats=1)
    assert figures["fraction_of_limit"] == pytest.approx(
        figures["achieved_gflops_per_s"] / figures["limit_gflops_per_s"], rel=0.05)


def test_dummy_env_draws_the_real_delay_process():
    from darom import spec
    from darom.bench.train import DummyAugmentedEnv
    from darom.delay.layout import AugmentedLayout

    lay = AugmentedLayout(spec.OBS_SHAPE, 2, 20, "full")
    env = DummyAugmentedEnv(lay, seed=0)
    env.reset(seed=0)
    omegas, live = [], []
    for _ in range(4000):
        x, *_, info = env.step(env.action_space.sample())
        _, u, omega = lay.split(x)
        omegas.append(info["omega"]), live.append(int((u != 0).any(axis=-1).sum()))
        assert omega == info["omega"]
    omegas = np.array(omegas)
    # ω_t = age of the freshest arrived state under d_t ~ U{0..20}: mean ~4.4, not U{0..20}'s 10
    assert 3.9 < omegas.mean() < 4.9 and omegas.max() <= 20 and (omegas >= 10).mean() < 0.08
    assert live == omegas.tolist()  # u_t is non-zero exactly for i < ω_t


def test_bench_train_on_cuda_without_a_gpu_is_one_error_line():
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has a GPU")
    proc = subprocess.run([sys.executable, "-m", "darom", "bench", "train", "--device", "cuda", "--steps", "2"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stderr.startswith("error:") and "no CUDA GPU" in proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.sumo
def test_env_bench_reports_env_and_sumo_speed():
    out = _bench("env", "--difficulty", "easy", "--steps", "300", "--episodes", "1")
    assert out["env_steps_per_s"] > 0 and out["sumo_steps_per_s"] > 0
    assert out["ratio"] == pytest.approx(out["env_steps_per_s"] / out["sumo_steps_per_s"], rel=1e-6)
    # reset cost before (replayed 10 s warm-up) and after (restored steady state), and a scripted run
    assert out["reset_ms_before"] > 0 and out["reset_ms_after"] > 0 and out["resets"] == 20
    assert out["reset_ratio"] == pytest.approx(out["reset_ms_after"] / out["reset_ms_before"], rel=1e-6)
    # the paper's road (the default) resets by replaying the release's 10 s, in the same run
    assert out["reset_ms_paper"] > 0
    assert out["reset_paper_ratio"] == pytest.approx(out["reset_ms_paper"] / out["reset_ms_before"], rel=1e-6)
    assert out["scripted_episodes"] == 1 and sum(out["scripted_outcomes"].values()) == 1
    assert out["scripted_mean_episode_steps"] > 50  # a real-length episode: ramp, merge, downstream


@pytest.mark.sumo
@pytest.mark.slow
def test_evaluate_bench_compares_one_and_two_workers():
    out = _bench("evaluate", "--difficulty", "easy", "--episodes", "2", "--steps", "100")
    assert out["episodes"] == 4 and out["ego_time_limit_s"] == pytest.approx(10.0)
    assert out["speedup_2w"] == pytest.approx(out["episodes_per_s_2w"] / out["episodes_per_s_1w"])
    # each worker's share of the cores (darom.workers), whatever the caller's OMP_NUM_THREADS
    cores = len(os.sched_getaffinity(0))
    assert (out["threads_per_worker_1w"], out["threads_per_worker_2w"]) == (cores, max(1, cores // 2))
