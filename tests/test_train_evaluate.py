"""Training and evaluation against real SUMO and real SB3 at the smoke preset."""
import json
import shutil
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from stable_baselines3 import SAC

import darom
from darom.experiments import sac_run as _sac
from darom.experiments.compute import compute_table, read_sessions, run_compute
from darom.experiments.evaluation import OUTCOMES, evaluate
from darom.experiments.presets import get_preset
from darom.experiments.training import train
from darom.experiments.runs import resolve_config, run_dir_for

pytestmark = [pytest.mark.sumo, pytest.mark.slow]
SMOKE_ENV = {"ego_time_limit_s": 30.0}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    return tmp_path_factory.mktemp("runs")


@pytest.mark.parametrize("method", ["darom-gru", "darom-mlp", "darom-transformer", "no-encoder"])
def test_smoke_training_saves_a_reloadable_model_and_curves(method, runs):
    run_dir = train(method, "easy", seed=0, preset="smoke", out=runs, progress_bar=False)
    config = json.loads((run_dir / "config.json").read_text())
    assert config["method"]["name"] == method and config["timesteps"] == 300
    assert config["sac"]["learning_rate"] == 3e-4
    model = SAC.load(run_dir / "model.zip")
    assert model.num_timesteps == 300
    obs = np.zeros(model.observation_space.shape, dtype=np.float32)
    assert model.action_space.contains(model.predict(obs, deterministic=True)[0])
    curves = pd.read_csv(run_dir / "curves.csv")
    assert list(curves.columns) == _sac.CURVE_COLUMNS
    assert len(curves) >= 1 and curves["env_steps"].is_monotonic_increasing
    assert (_sac.latest_checkpoint(run_dir) / "replay_buffer.pkl").exists()
    assert (run_dir / "logs" / "log.txt").exists()
    shipped = darom.load_policy(run_dir)  # no in-training evaluation: the final model is the played one
    assert shipped.env_steps == 300 and shipped.spec["run"]["config"] == config
    assert np.array_equal(shipped.predict(obs)[0], model.predict(obs, deterministic=True)[0])


def test_smoke_training_uses_the_fast_trainer_one_update_per_env_step(runs):
    run_dir = train("darom-gru", "easy", seed=0, preset="smoke", out=runs, progress_bar=False)
    config = json.loads((run_dir / "config.json").read_text())
    assert config["sac"]["trainer"] == "fast" and config["n_envs"] == 1
    model = SAC.load(run_dir / "model.zip")
    assert model.gradient_steps == 1 and model.num_timesteps == 300
    assert model._n_updates == 300 - config["sac"]["learning_starts"]
    sb3 = resolve_config("darom-gru", "easy", 0, "smoke", overrides={"sac.trainer": "sb3"})
    assert run_dir_for(sb3, runs) != run_dir  # the trainer is part of the run's hash


def test_parallel_collection_keeps_updates_per_env_step(runs, monkeypatch):
    saves = []
    original = _sac.save_checkpoint
    monkeypatch.setattr(_sac, "save_checkpoint", lambda m, d, c: (saves.append(m.num_timesteps), original(m, d, c)))
    run_dir = train("darom-mlp", "easy", seed=1, preset="smoke", out=runs, progress_bar=False,
                    overrides={"n_envs": 2, "env": {"ego_time_limit_s": 10.0}})
    model = SAC.load(run_dir / "model.zip")
    assert model.n_envs == 2 and model.gradient_steps == 2
    learning_starts = json.loads((run_dir / "config.json").read_text())["sac"]["learning_starts"]
    # SB3 adds 2 env steps per collection step; each update call does 2 gradient steps
    assert abs(model._n_updates - (model.num_timesteps - learning_starts)) <= 2
    assert saves == [200]  # one checkpoint (and one replay-buffer write) per checkpoint_freq
    curves = pd.read_csv(run_dir / "curves.csv")
    assert len(curves) >= 2 and curves["env_steps"].is_monotonic_increasing


def test_cuda_without_a_gpu_fails_before_writing(runs):
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has a GPU")
    proc = subprocess.run([sys.executable, "-m", "darom", "train", "--method", "darom-gru", "--preset", "smoke",
                           "--difficulty", "easy", "--seed", "7", "--device", "cuda", "--out", str(runs)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.startswith("error:") and "no CUDA GPU" in proc.stderr
    assert not list((runs / "darom-gru" / "easy").glob("s7-*"))  # nothing written


def test_asking_again_reuses_the_run(runs):
    first = train("darom-gru", "easy", seed=0, preset="smoke", out=runs, progress_bar=False)
    stamp = (first / "model.zip").stat().st_mtime_ns
    again = train("darom-gru", "easy", seed=0, preset="smoke", out=runs, progress_bar=False)
    assert again == first and (again / "model.zip").stat().st_mtime_ns == stamp
    other = run_dir_for(resolve_config("darom-gru", "easy", 1, "smoke"), runs)
    assert other != first  # the seed is part of the run's name


def test_a_run_equal_but_for_the_preset_name_is_reused_not_retrained(runs, monkeypatch):
    import copy

    from darom.experiments import presets

    from darom.experiments import training

    first = train("no-encoder", "easy", seed=7, preset="smoke", out=runs, progress_bar=False)
    monkeypatch.setitem(presets.PRESETS, "smoke-copy", copy.deepcopy(presets.PRESETS["smoke"]))

    def no_training(*args, **kwargs):
        raise AssertionError("an equivalent finished run must be reused, not trained again")

    monkeypatch.setattr(_sac, "run_training", no_training)
    again = train("no-encoder", "easy", seed=7, preset="smoke-copy", out=runs, progress_bar=False)
    assert again != first and json.loads((again / "config.json").read_text())["preset"] == "smoke-copy"
    assert json.loads((again / "done.json").read_text())["reused_from"] == str(first)
    pd.testing.assert_frame_equal(pd.read_csv(again / "curves.csv"), pd.read_csv(first / "curves.csv"))
    assert (again / "model.zip").read_bytes() == (first / "model.zip").read_bytes()
    SAC.load(again / "model.zip")
    # a real difference (a SAC setting, the budget) is a different run
    for overrides in ({"sac.learning_rate": 1e-4}, {"timesteps": 400}):
        other = resolve_config("no-encoder", "easy", 7, "smoke-copy", overrides=overrides)
        assert training.equivalent_run(other, runs) is None


def test_extend_grows_a_finished_run_from_its_final_checkpoint(runs):
    SHORT = {"env.ego_time_limit_s": 8.0}  # the ego drives at most 8 s (80 steps): each part ends episodes
    short = train("no-encoder", "easy", seed=8, timesteps=200, preset="smoke", out=runs, progress_bar=False,
                  overrides=SHORT)
    fresh = train("no-encoder", "easy", seed=8, timesteps=300, preset="smoke", out=runs, progress_bar=False,
                  overrides=SHORT)
    assert json.loads((fresh / "done.json").read_text())["resumed_from"] == 0  # off by default
    shutil.rmtree(fresh)
    grown = train("no-encoder", "easy", seed=8, timesteps=300, preset="smoke", out=runs, progress_bar=False,
                  overrides=SHORT, extend=True)
    done = json.loads((grown / "done.json").read_text())
    assert done["resumed_from"] == 200 and done["num_timesteps"] == 300 and done["extended_from"] == str(short)
    assert json.loads((grown / "extended_from.json").read_text())["num_timesteps"] == 200
    before, after = pd.read_csv(short / "curves.csv"), pd.read_csv(grown / "curves.csv")
    assert len(after) > len(before)
    pd.testing.assert_frame_equal(after.iloc[:len(before)], before)  # the short run's episodes, then more
    assert (short / "done.json").exists() and _sac.latest_checkpoint(short) is not None  # source untouched
    # the grown run carries the short run's sitting, then its own; the short run's record is unchanged
    assert [(s["steps_from"], s["steps_to"]) for s in read_sessions(grown)] == [(0, 200), (200, 300)]
    assert [(s["steps_from"], s["steps_to"]) for s in read_sessions(short)] == [(0, 200)]
    assert run_compute(grown, 300)["complete"] and not run_compute(fresh.parent / "none", 300)["complete"]
    # nothing shorter to grow from: an ordinary fresh run
    other = train("no-encoder", "easy", seed=9, timesteps=200, preset="smoke", out=runs, progress_bar=False,
                  overrides=SHORT, extend=True)
    assert json.loads((other / "done.json").read_text())["resumed_from"] == 0


def test_an_interrupted_run_resumes_from_its_checkpoint(runs, monkeypatch):
    original = _sac.save_checkpoint

    def save_then_crash(model, run_dir, curves):
        original(model, run_dir, curves)
        raise KeyboardInterrupt("simulated crash after the first checkpoint")

    monkeypatch.setattr(_sac, "save_checkpoint", save_then_crash)
    kwargs = dict(method="no-encoder", difficulty="easy", seed=3, preset="smoke", out=runs, progress_bar=False)
    with pytest.raises(KeyboardInterrupt):
        train(**kwargs)
    run_dir = run_dir_for(resolve_config("no-encoder", "easy", 3, "smoke"), runs)
    assert not (run_dir / "done.json").exists() and not (run_dir / "model.zip").exists()
    assert json.loads((_sac.latest_checkpoint(run_dir) / "checkpoint.json").read_text())["num_timesteps"] == 200
    first = read_sessions(run_dir)  # the interrupted sitting's compute is kept, up to its checkpoint
    assert [(s["steps_from"], s["steps_to"], s["outcome"]) for s in first] == [(0, 200, "interrupted")]
    assert first[0]["wall_s"] > 0 and first[0]["cpu_s"] > 0
    monkeypatch.setattr(_sac, "save_checkpoint", original)
    train(**kwargs)
    done = json.loads((run_dir / "done.json").read_text())
    assert done["resumed_from"] == 200 and done["num_timesteps"] == 300
    sessions = read_sessions(run_dir)
    assert [(s["steps_from"], s["steps_to"], s["outcome"]) for s in sessions] == [
        (0, 200, "interrupted"), (200, 300, "finished")]
    total = run_compute(run_dir, 300)
    assert total["complete"] and total["sittings"] == 2
    assert total["wall_s"] == pytest.approx(sum(s["wall_s"] for s in sessions), abs=0.11)
    table = compute_table(runs, road="paper")  # one row per finished run, this one with both sittings
    row = table[table["run"] == str(run_dir)]
    assert len(row) == 1 and row["env_steps"].item() == 300 and row["sittings"].item() == 2
    assert compute_table(runs, road="steady").empty  # every run here drives the paper's road


def test_a_run_killed_between_checkpoint_and_evaluation_evaluates_that_step_on_resume(runs, monkeypatch):
    original = _sac.save_checkpoint

    def save_then_crash(model, run_dir, curves):  # the 200-step checkpoint is written, its evaluation not
        original(model, run_dir, curves)
        raise KeyboardInterrupt("killed before the evaluation of the same step")

    monkeypatch.setattr(_sac, "save_checkpoint", save_then_crash)
    kwargs = dict(method="no-encoder", difficulty="easy", seed=4, preset="smoke", out=runs, progress_bar=False,
                  overrides={"eval_freq": 200, "eval_episodes": 1})
    with pytest.raises(KeyboardInterrupt):
        train(**kwargs)
    monkeypatch.setattr(_sac, "save_checkpoint", original)
    run_dir = train(**kwargs)
    assert json.loads((run_dir / "done.json").read_text())["resumed_from"] == 200
    assert pd.read_csv(run_dir / "evals.csv")["env_steps"].tolist() == [200]


def test_a_failed_run_is_marked_and_a_rerun_retries_it_cleanly(runs, monkeypatch):
    original = _sac.save_checkpoint

    def save_then_fail(model, run_dir, curves):
        original(model, run_dir, curves)
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(_sac, "save_checkpoint", save_then_fail)
    kwargs = dict(method="no-encoder", difficulty="easy", seed=4, preset="smoke", out=runs, progress_bar=False)
    with pytest.raises(RuntimeError, match="disk on fire"):
        train(**kwargs)
    run_dir = run_dir_for(resolve_config("no-encoder", "easy", 4, "smoke"), runs)
    failed = json.loads((run_dir / "failed.json").read_text())
    assert failed["error"] == "RuntimeError: disk on fire" and not (run_dir / "done.json").exists()
    assert _sac.latest_checkpoint(run_dir) is not None  # what the failed attempt left behind
    monkeypatch.setattr(_sac, "save_checkpoint", original)
    train(**kwargs)
    done = json.loads((run_dir / "done.json").read_text())
    assert done["resumed_from"] == 0 and done["num_timesteps"] == 300  # from scratch, not from its checkpoint
    assert not (run_dir / "failed.json").exists()


def test_evaluate_reads_the_runs_env_config_max_delay_and_delay_profile(runs, tmp_path):
    run_dir = train("darom-mlp", "easy", seed=6, preset="smoke", out=runs, progress_bar=False, max_delay=8,
                    delay_profile=[0, 2, 8, 1], overrides={"env.ego_time_limit_s": 20.0})
    summary = evaluate("darom-mlp", "easy", episodes=1, seeds=[0], run=run_dir)
    assert summary["max_delay"] == 8 and summary["delay_profile"] == [0, 2, 8, 1]
    smoke_env = get_preset("smoke")["env"]
    held = {"warm_state_split": "heldout"}  # evaluation episodes are held out (darom.scenario.config.heldout_config)
    from darom.experiments.runs import resolved_env  # the key holds every env default (complete keys)

    assert summary["key"]["env_config"] == {**held, **resolved_env({**smoke_env, "ego_time_limit_s": 20.0})[0]}
    assert summary["key"]["env_config"]["reward"]["step_cost"] == 0.3
    told = evaluate("darom-mlp", "easy", "bursty", episodes=1, seeds=[0], run=run_dir, env_config={"warmup_s": 5.0})
    assert told["delay_profile"] == "bursty"
    assert told["key"]["env_config"] == {**held, **resolved_env({**smoke_env, "ego_time_limit_s": 20.0,
                                                                 "warmup_s": 5.0})[0]}
    with pytest.raises(ValueError, match="trained with Ω_max = 8 steps"):
        evaluate("darom-mlp", "easy", episodes=1, seeds=[0], run=run_dir, max_delay=20)
    csv = tmp_path / "latency.csv"
    csv.write_text("latency_ms\n120\n40\n310\n")
    for profile in (str(csv), [3, 1, 0]):
        result = evaluate("darom-mlp", "easy", profile, episodes=1, seeds=[0], run=run_dir, out=tmp_path / "e")
        assert result["delay_profile"] == (str(csv) if isinstance(profile, str) else profile)
    cli = subprocess.run([sys.executable, "-m", "darom", "evaluate", "--method", "darom-mlp", "--difficulty", "easy",
                          "--episodes", "1", "--seeds", "0", "--run", str(run_dir), "--delay-profile", "[4, 0]",
                          "--json"], capture_output=True, text=True, timeout=300)
    assert cli.returncode == 0, cli.stderr
    printed = json.loads(cli.stdout.strip().splitlines()[-1])
    assert printed["max_delay"] == 8 and printed["delay_profile"] == [4, 0]


def _kill_sumo_at(monkeypatch, steps: set[int]) -> None:
    """SIGKILL the TraCI SUMO process right before the env's n-th step (counted over all envs)."""
    import os
    import signal

    from darom.scenario.env import OnRampMergeEnv

    original, count = OnRampMergeEnv._step, [0]

    def step(self, a_lk, a_lc):
        count[0] += 1
        if count[0] in steps:
            os.kill(self.sumo_process.pid, signal.SIGKILL)
            self.sumo_process.wait(timeout=10)
        return original(self, a_lk, a_lc)

    monkeypatch.setattr(OnRampMergeEnv, "_step", step)


def test_evaluation_counts_sim_errors_separately(monkeypatch, tmp_path):
    _kill_sumo_at(monkeypatch, {30})
    summary = evaluate("mpc", "easy", episodes=3, seeds=[0], env_config={**SMOKE_ENV, "backend": "traci",
                                                                          "ego_time_limit_s": 10.0},
                       out=tmp_path)
    episodes = pd.read_csv(tmp_path / "episodes.csv")
    assert len(episodes) == 3 and episodes["outcome"].tolist()[0] == "sim_error"
    assert "FatalTraCIError" in episodes["sim_error"][0] and episodes["steps"][0] == 30
    assert summary["sim_errors"] == 1 and summary["sim_error_rate"]["mean"] == pytest.approx(100 / 3)
    assert sum(summary[f"{o}_rate"]["mean"] for o in OUTCOMES) == pytest.approx(100.0)
    finished = episodes[episodes["outcome"] != "sim_error"]
    assert summary["avg_return"]["mean"] == pytest.approx(finished["return"].mean())  # faults left out of means


def test_training_survives_a_sumo_crash(runs, monkeypatch):
    _kill_sumo_at(monkeypatch, {150})
    run_dir = train("no-encoder", "easy", seed=8, preset="smoke", out=runs, progress_bar=False,
                    overrides={"env.backend": "traci"})
    done = json.loads((run_dir / "done.json").read_text())
    curves = pd.read_csv(run_dir / "curves.csv")
    assert curves["outcome"].tolist()[0] == "sim_error" and curves["env_steps"][0] == 150
    assert done["num_timesteps"] == 300  # the next episodes ran on a fresh SUMO


def test_evaluation_rates_add_up_and_are_deterministic(runs, tmp_path):
    run_dir = train("darom-gru", "easy", seed=0, preset="smoke", out=runs, progress_bar=False)
    kwargs = dict(method="darom-gru", difficulty="easy", episodes=2, seeds=[0, 1], run=run_dir, env_config=SMOKE_ENV)
    first = evaluate(**kwargs, out=tmp_path / "eval")
    rates = sum(first[f"{o}_rate"]["mean"] for o in OUTCOMES)
    assert rates == pytest.approx(100.0)
    episodes = pd.read_csv(tmp_path / "eval" / "episodes.csv")
    assert len(episodes) == 4 and set(episodes["outcome"]) <= set(OUTCOMES)
    assert {"return", "velocity", "jerk", "abs_jerk", "merge_time", "safety_overrides"} <= set(episodes.columns)
    second = evaluate(**kwargs)
    for key in ("success_rate", "avg_return", "avg_velocity", "avg_jerk"):
        assert second[key]["mean"] == pytest.approx(first[key]["mean"])
    assert first["protocol"] == "re-runs of one model"


def test_two_workers_play_the_same_episodes_as_one(runs):
    run_dir = train("darom-mlp", "easy", seed=0, preset="smoke", out=runs, progress_bar=False)
    kwargs = dict(method="darom-mlp", difficulty="easy", episodes=2, seeds=[0], run=run_dir, env_config=SMOKE_ENV)
    one, two = evaluate(**kwargs, workers=1), evaluate(**kwargs, workers=2)
    assert one["avg_return"]["mean"] == pytest.approx(two["avg_return"]["mean"])


def test_mpc_evaluates_without_a_run():
    summary = evaluate("mpc", "easy", episodes=1, seeds=[0], env_config=SMOKE_ENV)
    assert sum(summary[f"{o}_rate"]["mean"] for o in OUTCOMES) == pytest.approx(100.0)
    assert summary["protocol"].startswith("deterministic controller")


def test_bad_input_gets_clear_errors(runs):
    with pytest.raises(ValueError, match="unknown method 'darom-lstm'"):
        evaluate("darom-lstm", "easy")
    with pytest.raises(ValueError, match="unknown delay profile 'gaussian'"):
        evaluate("mpc", "easy", "gaussian")
    with pytest.raises(ValueError, match="unknown difficulty 'extreme'"):
        train("darom-gru", "extreme", preset="smoke", out=runs)
    with pytest.raises(ValueError, match="pass a training run directory"):
        evaluate("darom-gru", "easy")
    with pytest.raises(ValueError, match="controller, not a learned agent"):
        train("mpc", "easy", preset="smoke", out=runs)
    run_dir = train("darom-gru", "easy", seed=0, preset="smoke", out=runs, progress_bar=False)
    with pytest.raises(ValueError, match="trained method 'darom-gru', not 'darom-mlp'"):
        evaluate("darom-mlp", "easy", run=run_dir)


@pytest.mark.parametrize("args,message", [
    (["evaluate", "--method", "darom-lstm"], "unknown method 'darom-lstm'"),
    (["evaluate", "--method", "darom-gru", "--run", "/nonexistent/run"], "not a training run"),
    (["train", "--method", "darom-gru", "--difficulty", "extreme"], "unknown difficulty 'extreme'"),
    (["bench", "gpu"], "unknown bench target 'gpu'"),
    (["train", "--method", "darom-gru", "--set", "sac.trainer=jax"], "allowed: sb3, fast"),
    (["train", "--method", "darom-gru", "--set", "n_envs=0"], "n_envs must be an integer >= 1"),
    (["train", "--method", "darom-gru", "--device", "tpu"], "unknown device 'tpu'"),
])
def test_cli_bad_input_exits_non_zero_without_a_traceback(args, message):
    proc = subprocess.run([sys.executable, "-m", "darom", *args], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert message in proc.stderr and "Traceback" not in proc.stderr


def test_cli_evaluate_prints_json_last(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "darom", "evaluate", "--method", "mpc", "--difficulty", "easy",
                           "--episodes", "1", "--seeds", "0", "--env", "ego_time_limit_s=30", "--json",
                           "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert {"success_rate", "collision_rate", "no_merge_rate", "avg_return", "avg_velocity", "avg_jerk"} <= set(summary)
    assert (tmp_path / "summary.json").exists() and darom.ENV_ID


def test_fast_deterministic_actor_matches_sb3_predict(runs):
    from darom.experiments.evaluation import load_policy

    run_dir = train("darom-gru", "easy", seed=0, preset="smoke", out=runs, progress_bar=False)
    fast = load_policy("darom-gru", run_dir)
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(5, *fast.obs_shape)).astype(np.float32)
    obs[:, 93 + 10:93 + 40] = 0.0  # a masked action buffer, as the wrapper gives
    reference, _ = fast.model.predict(obs, deterministic=True)
    batch, _ = fast.predict(obs)
    np.testing.assert_allclose(batch, reference, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(fast.predict(obs[0])[0], reference[0], rtol=1e-5, atol=1e-5)


def test_in_training_evaluation_keeps_the_best_model(runs):
    run_dir = train("darom-mlp", "easy", seed=5, preset="smoke", out=runs, progress_bar=False,
                    overrides={"eval_freq": 150, "eval_episodes": 1})
    evals = pd.read_csv(run_dir / "evals.csv")
    assert evals["env_steps"].tolist() == [150, 300]
    assert (run_dir / "best_model.zip").exists()
    assert 0.0 <= evals["success_rate"].max() <= 100.0
    # the kept model is the best evaluation by (success, return, step), and the tables say its step
    best = json.loads((run_dir / "best_model.json").read_text())
    assert best == max(evals.to_dict("records"), key=_sac.selection_key)
    summary = evaluate("darom-mlp", "easy", episodes=1, seeds=[0, 1], run=run_dir)
    assert summary["model_env_steps"] == f"{best['env_steps']}/{best['env_steps']}"
    from darom.experiments.evaluation import model_file

    assert model_file(run_dir, best=False) == (run_dir / "model.zip", 300)
    from darom.experiments.runs import load_evals

    pd.testing.assert_frame_equal(load_evals(run_dir), evals)
    plain = train("darom-mlp", "easy", seed=5, preset="smoke", out=runs, progress_bar=False)
    assert len(load_evals(plain)) == 0 and "success_rate" in load_evals(plain).columns  # eval_episodes 0


def test_every_evaluated_checkpoint_keeps_its_actor_and_the_played_one_is_shipped(runs, tmp_path, capsys):
    from darom.agents.policy_file import WEIGHTS_FILE, read_spec
    from darom.cli import main as darom_main

    run_dir = train("darom-mlp", "easy", seed=5, preset="smoke", out=runs, progress_bar=False,
                    overrides={"eval_freq": 150, "eval_episodes": 1})  # the run of the test above
    steps = sorted(p.name for p in (run_dir / "policies").iterdir())
    assert steps == ["step-000000000150", "step-000000000300"]  # one per evaluation, to re-select from
    best = json.loads((run_dir / "best_model.json").read_text())
    played = _sac.policy_dir(run_dir, best["env_steps"])
    assert read_spec(run_dir / "policy")["env_steps"] == best["env_steps"]
    assert (run_dir / "policy" / WEIGHTS_FILE).read_bytes() == (played / WEIGHTS_FILE).read_bytes()
    final = darom.load_policy(_sac.policy_dir(run_dir, 300))  # the last evaluation's actor: the one it played
    sb3 = SAC.load(run_dir / "checkpoint" / "eval_model.zip", device="cpu")
    obs = np.random.default_rng(3).normal(size=(8, *sb3.observation_space.shape)).astype(np.float32)
    assert np.array_equal(final.predict(obs)[0], sb3.predict(obs, deterministic=True)[0])
    # the evaluation plays the shipped policy folder as it plays the run: the same episodes, the same step
    from_run = evaluate("darom-mlp", "easy", episodes=1, seeds=[0], run=run_dir)
    assert darom_main(["evaluate", "--method", "darom-mlp", "--difficulty", "easy", "--episodes", "1", "--seeds",
                       "0", "--run", str(run_dir / "policy"), "--json"]) == 0
    from_policy = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for key in ("success_rate", "collision_rate", "avg_return", "avg_velocity", "avg_jerk"):
        assert from_policy[key]["mean"] == from_run[key]["mean"], key  # (its one-seed ci95 is NaN: null in JSON)
    assert from_policy["model_env_steps"] == from_run["model_env_steps"] == str(best["env_steps"])
    # a run trained before policies were kept: export-policy writes the same policy from its model zip
    old = tmp_path / "old"
    shutil.copytree(run_dir, old / run_dir.name)
    shutil.rmtree(old / run_dir.name / "policy")
    assert darom_main(["export-policy", "--run", str(old / run_dir.name), "--json"]) == 0
    assert (old / run_dir.name / "policy" / WEIGHTS_FILE).read_bytes() == (played / WEIGHTS_FILE).read_bytes()
    assert darom_main(["export-policy", "--run", str(tmp_path)]) == 2  # not a run: one error line
    assert capsys.readouterr().err.strip().splitlines()[-1].startswith("error: --run")


def test_train_env_reaches_the_training_env_only(tmp_path):
    from darom.experiments.jobs import evaluation_jobs

    over = {"train_env.idle_limit_s": 5.0, "train_env.timeout_terminates": True}
    config = resolve_config("no-encoder", "easy", 0, "smoke", overrides=over)
    assert config["train_env"] == {"idle_limit_s": 5.0, "timeout_terminates": True}
    assert run_dir_for(config, tmp_path) != run_dir_for(resolve_config("no-encoder", "easy", 0, "smoke"), tmp_path)
    env = _sac.make_training_env(config)
    try:
        merged = env.unwrapped.config
        assert merged["idle_limit_s"] == 5.0 and merged["timeout_terminates"] is True
        assert merged["ego_time_limit_s"] == config["env"]["ego_time_limit_s"]  # env keys still apply
    finally:
        env.close()
    (job,) = [j for j in evaluation_jobs("main", "smoke", tmp_path, overrides=over)
              if j["method"] == "no-encoder" and j["difficulty"] == "easy"]
    assert job["env_config"]["idle_limit_s"] == 0.0 and job["env_config"]["timeout_terminates"] is False  # defaults
    with pytest.raises(ValueError, match="idle_limit_s"):
        resolve_config("no-encoder", "easy", 0, "smoke", overrides={"train_env.idle_limit_s": -1})


def test_selection_breaks_ties_toward_fewer_collisions_then_the_later_step():
    """The played checkpoint (docs/selection_study.md: collisions-later): success first, then fewer
    held-out collisions (never the early crash a higher return prefers), then the later step."""
    def ev(step, success, collision, ret):
        return {"env_steps": step, "success_rate": success, "collision_rate": collision, "avg_return": ret}

    never_merged = [ev(5000, 0.0, 100.0, -120.0), ev(10000, 0.0, 30.0, -900.0), ev(15000, 0.0, 30.0, -950.0),
                    ev(20000, 0.0, 60.0, -95.0)]
    assert max(never_merged, key=_sac.selection_key)["env_steps"] == 15000  # fewest crashes, the later of equals
    assert max([ev(5000, 10.0, 90.0, -300.0), ev(10000, 0.0, 0.0, 150.0)], key=_sac.selection_key)["env_steps"] == 5000
    assert max([ev(5000, 0.0, float("nan"), 10.0), ev(10000, 0.0, 50.0, -500.0)],
               key=_sac.selection_key)["env_steps"] == 10000  # an unknown collision rate ranks last


def test_intervals_student_t_over_training_seeds_normal_only_under_the_papers_protocol():
    from scipy.stats import t

    from darom.experiments.evaluation import half_width
    from darom.experiments.jobs import evaluation_jobs

    assert half_width([0.0, 10.0, 20.0], "t") == pytest.approx(t.ppf(0.975, 2) * 10.0 / np.sqrt(3))
    assert half_width([0.0, 10.0, 20.0], "t") == pytest.approx(24.84, abs=0.01)  # t = 4.30, 2.2x 1.96's
    assert half_width([0.0, 10.0, 20.0], "normal") == pytest.approx(1.96 * 10.0 / np.sqrt(3))
    assert np.isnan(half_width([5.0], "t"))
    with pytest.raises(ValueError, match="unknown interval 'wide'; allowed: t, normal"):
        half_width([1.0, 2.0], "wide")
    assert {j["interval"] for j in evaluation_jobs("main", "laptop")} == {"t"}  # 3 training seeds
    assert {j["interval"] for j in evaluation_jobs("main", "quick")} == {"normal"}  # one model, 3 re-runs
    assert {j["interval"] for j in evaluation_jobs("main", "paper")} == {"normal"}
