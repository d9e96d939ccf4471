"""The SB3 side of training: model construction, learning curves, checkpoints
(model + replay buffer) and resumption, in-training evaluation keeping the
best model. :func:`darom.experiments.training.train` is the public entry point.

Every in-training evaluation also keeps that checkpoint's actor as a policy folder
(:mod:`darom.agents.policy_file`, 0.83 MB for DAROM-GRU) in ``policies/step-<n>/``, so that another
selection rule can re-select a run's played model without retraining; the played model
(``best_model.zip``, or ``model.zip`` without in-training evaluations) is also ``policy/``, the
folder the archive ships (:func:`ship_policy`; ``python -m darom export-policy`` writes it for runs
trained before).

The learner is SB3's ``SAC`` or :class:`darom.agents.fast_sac.FastSAC` (config
``sac.trainer``, "sb3" or "fast"). With ``n_envs`` > 1, experience comes from
``n_envs`` env worker processes (SB3 ``SubprocVecEnv``, one libsumo each) and
``gradient_steps`` is multiplied by ``n_envs`` (SB3 collects ``train_freq``
steps in every env before each update), so the updates per env step stay
what the config says.
"""
from __future__ import annotations

import functools
import json
import os
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure

from darom.agents.stack import make_env, merge_layout
from darom.scenario.scoring import darom_reward
from darom.utils import atomic_write, atomic_write_json

CURVE_COLUMNS = ["env_steps", "episode", "episode_return", "train_return", "success", "outcome",
                 "critic_loss", "actor_loss", "ent_coef"]
_LOSS_KEYS = {"critic_loss": "train/critic_loss", "actor_loss": "train/actor_loss", "ent_coef": "train/ent_coef"}


def _save_model(model: SAC, path: Path) -> None:
    def write(tmp: str) -> None:  # SB3 adds ".zip" to a name without it: write there, then move
        try:
            model.save(tmp + ".zip")
            os.replace(tmp + ".zip", tmp)
        finally:
            if os.path.exists(tmp + ".zip"):  # a save that failed half-way (a full disk) leaves nothing
                os.unlink(tmp + ".zip")
    atomic_write(path, write)


class CurvesCallback(BaseCallback):
    """Records one row per finished training episode (see :data:`CURVE_COLUMNS`).

    :param rows: rows of an earlier (resumed) part of the run
    """

    def __init__(self, rows: list[dict[str, Any]] | None = None) -> None:
        super().__init__()
        self.rows: list[dict[str, Any]] = list(rows or [])
        self._losses: dict[str, float] = {k: float("nan") for k in _LOSS_KEYS}
        self._darom_return: np.ndarray = np.zeros(1)  # per env worker
        self._train_return: np.ndarray = np.zeros(1)

    def _on_step(self) -> bool:
        values = self.model.logger.name_to_value
        for key, logged in _LOSS_KEYS.items():
            if logged in values:
                self._losses[key] = float(values[logged])
        infos, rewards, dones = self.locals["infos"], self.locals["rewards"], self.locals["dones"]
        if len(self._darom_return) != len(infos):
            self._darom_return, self._train_return = np.zeros(len(infos)), np.zeros(len(infos))
        for i, info in enumerate(infos):
            self._darom_return[i] += darom_reward(info.get("rewards", {}))
            self._train_return[i] += float(rewards[i])
            if dones[i]:
                outcome = info.get("outcome", "no_merge")
                self.rows.append({"env_steps": self.num_timesteps, "episode": len(self.rows) + 1,
                                  "episode_return": float(self._darom_return[i]),
                                  "train_return": float(self._train_return[i]),
                                  "success": float(outcome == "success"), "outcome": outcome, **self._losses})
                self._darom_return[i] = self._train_return[i] = 0.0
        return True

    def frame(self) -> pd.DataFrame:
        return pd.DataFrame(self.rows, columns=CURVE_COLUMNS)


class CheckpointAndEval(BaseCallback):
    """Every ``checkpoint_freq`` steps saves model, replay buffer and curves to
    ``checkpoint/``; every ``eval_freq`` steps evaluates ``eval_episodes``
    deterministic episodes and keeps the best as ``best_model.zip`` (:func:`selection_key`; its
    evaluation, with its ``env_steps``, in ``best_model.json``). A resumed
    run first makes up an evaluation of its checkpoint's step that its killed part owed."""

    def __init__(self, run_dir: Path, config: dict[str, Any], curves: CurvesCallback) -> None:
        super().__init__()
        self.run_dir, self.config, self.curves = run_dir, config, curves
        evals = run_dir / "evals.csv"  # a resumed run continues its evaluation history
        from darom.experiments.runs import load_evals

        self.evals: list[dict[str, float]] = load_evals(run_dir).to_dict("records") if evals.exists() else []
        self.best = max(self.evals, key=selection_key, default=None)

    def _on_training_start(self) -> None:
        # a run killed after a checkpoint but during the evaluation of the same step resumes here:
        # that evaluation is still owed (the step's checkpoint is written first, then it runs)
        n, freq = self.num_timesteps, self.config["eval_freq"]
        if self.config["eval_episodes"] and freq and n and n % freq == 0 and \
                not any(e["env_steps"] == n for e in self.evals):
            self._evaluate()

    def _on_step(self) -> bool:
        n, step = self.num_timesteps, self.training_env.num_envs  # env steps now and in this call
        if _crossed(n, step, self.config["checkpoint_freq"]):
            save_checkpoint(self.model, self.run_dir, self.curves)
        if self.config["eval_episodes"] and _crossed(n, step, self.config["eval_freq"]):
            self._evaluate()
        return True

    def _evaluate(self) -> None:
        from darom.experiments.episodes import run_episodes, selection_config, selection_episode_seeds
        from darom.experiments.metrics import per_seed_metrics

        cfg = self.config
        snapshot = self.run_dir / "checkpoint" / "eval_model.zip"
        snapshot.parent.mkdir(exist_ok=True)
        _save_model(self.model, snapshot)
        # the training env holds this process's libsumo: evaluate in a worker process
        rows = run_episodes(None, cfg["method"]["name"], cfg["difficulty"], cfg["delay_profile"],
                            seeds=selection_episode_seeds(cfg["seed"], cfg["eval_episodes"]),
                            max_delay=cfg["max_delay"], env_config=selection_config(cfg["env"]), run=str(snapshot),
                            in_subprocess=True)
        metrics = per_seed_metrics(pd.DataFrame(rows).assign(eval_seed=0)).iloc[0]  # the tables' own metrics
        self.evals = [e for e in self.evals if e["env_steps"] < self.num_timesteps]
        self.evals.append({"env_steps": self.num_timesteps,
                           **{k: float(metrics[k]) for k in ("success_rate", "collision_rate", "no_merge_rate",
                                                             "avg_return", "avg_velocity")}})
        _export(self.model, policy_dir(self.run_dir, self.num_timesteps), cfg, self.run_dir, self.num_timesteps)
        atomic_write(self.run_dir / "evals.csv", lambda tmp: pd.DataFrame(self.evals).to_csv(tmp, index=False))
        if self.best is None or selection_key(self.evals[-1]) > selection_key(self.best):
            self.best = self.evals[-1]
            _save_model(self.model, self.run_dir / "best_model.zip")
            atomic_write_json(self.run_dir / "best_model.json", self.best)  # its env step: model_env_steps
            _export(self.model, self.run_dir / "policy", cfg, self.run_dir, self.num_timesteps)  # the played one


def policy_dir(run_dir: Path, env_steps: int) -> Path:
    """The policy folder of the checkpoint evaluated at ``env_steps`` (``policies/step-<n>/``)."""
    return Path(run_dir) / "policies" / f"step-{int(env_steps):012d}"


def _export(model: SAC, folder: Path, config: dict[str, Any], run_dir: Path, env_steps: int) -> Path:
    from darom.agents.policy_file import export_policy

    name = f"{config['method']['name']}/{config['difficulty']}/{Path(run_dir).name}"
    return export_policy(model, folder, config["method"]["name"], env_steps=env_steps,
                         run={"name": name, "config_hash": Path(run_dir).name.rsplit("-", 1)[-1], "config": config})


def ship_policy(run_dir: str | os.PathLike, out: str | os.PathLike | None = None) -> Path:
    """Write the played model of a run (:func:`darom.experiments.episodes.model_file`: ``best_model.zip``,
    else ``model.zip``) as a policy folder, ``policy/`` in the run by default; a ``policy/`` that already
    holds that model's step is kept. Used at the end of training and by ``python -m darom export-policy``.

    :param run_dir: a training run folder with its ``config.json`` and an SB3 model
    :param out: where to write the policy folder instead
    :raises FileNotFoundError: a run without an SB3 model
    """
    from darom.agents.policy_file import find_policy, read_spec
    from darom.artifacts import load_checked, rerun_fix
    from darom.experiments.runs import read_run_config

    run_dir = Path(run_dir)
    config = read_run_config(run_dir)
    if config is None:
        raise FileNotFoundError(f"{run_dir} is not a training run (no config.json)")
    best = run_dir / "best_model.zip"
    path = best if best.exists() else run_dir / "model.zip"
    if not path.exists():
        raise FileNotFoundError(f"no SB3 model in {run_dir} (best_model.zip or model.zip): nothing to export")
    target = Path(out) if out is not None else run_dir / "policy"
    steps = int(json.loads((run_dir / "best_model.json").read_text())["env_steps"]) if path == best else None
    if steps is not None and find_policy(target) == target and read_spec(target).get("env_steps") == steps:
        return target
    model = load_checked(path, lambda p: SAC.load(p, device="cpu"), fix=rerun_fix(run_dir))
    return _export(model, target, config, run_dir, int(model.num_timesteps) if steps is None else steps)


def selection_key(evaluation: dict[str, Any]) -> tuple[float, ...]:
    """The order of in-training evaluations by which a run keeps its best model (what the tables play):
    the key of :data:`darom.experiments.selection.DEFAULT_RULE` (the rules, and the study that chose
    among them: :mod:`darom.experiments.selection`, ``docs/selection_study.md``).

    :param evaluation: a row of ``evals.csv`` (``success_rate``, ``collision_rate``, ``avg_return``, ``env_steps``)
    """
    from darom.experiments.selection import DEFAULT_RULE, rule_key

    return rule_key(evaluation, DEFAULT_RULE)


def _crossed(n: int, step: int, freq: int) -> bool:
    """Whether the env step count passed a multiple of ``freq`` in the last ``step`` steps
    (once per multiple, also when ``n_envs`` workers add several steps at a time)."""
    return bool(freq) and n // freq > (n - step) // freq


def save_checkpoint(model: SAC, run_dir: Path, curves: CurvesCallback) -> Path:
    """Write ``checkpoint/step-<n>/``: replay buffer, curves, model, then ``checkpoint.json``
    last, and only then delete the older checkpoints. A kill at any moment leaves the
    previous complete checkpoint in place (:func:`latest_checkpoint` ignores a half-written one).
    The replay buffer (1.09 GB for the paper preset) is written once per checkpoint, never more often."""
    n = int(model.num_timesteps)
    step = run_dir / "checkpoint" / f"step-{n:012d}"
    try:
        step.mkdir(parents=True, exist_ok=True)
        atomic_write(step / "replay_buffer.pkl", lambda tmp: model.save_replay_buffer(tmp))
        _pause_for_tests(n)
        atomic_write(step / "curves.csv", lambda tmp: curves.frame().to_csv(tmp, index=False))
        _save_model(model, step / "model.zip")
        atomic_write_json(step / "checkpoint.json", {"num_timesteps": n})
    except OSError:  # a full disk: no half checkpoint is left (a kill may leave one: it is ignored)
        if not (step / "checkpoint.json").exists():
            shutil.rmtree(step, ignore_errors=True)
        raise
    for old in step.parent.glob("step-*"):
        if old != step:
            shutil.rmtree(old, ignore_errors=True)
    return step


def checkpoint_fix(ckpt: Path) -> str:
    """The fix of a damaged checkpoint: remove it; the run then resumes from an earlier one or starts over."""
    from darom.artifacts import quote

    return (f"rm -r {quote(ckpt)}, then run the same python -m darom train (or grid) command again "
            f"(the run resumes from an earlier checkpoint, or starts over)")


def checkpoint_steps(ckpt: Path) -> int:
    """The env steps of a complete checkpoint (its ``checkpoint.json``, checked).

    :raises DamagedArtifact: a damaged or missing ``checkpoint.json``
    """
    from darom.artifacts import DamagedArtifact, has_keys, read_json

    info = read_json(Path(ckpt) / "checkpoint.json", fix=checkpoint_fix(ckpt), check=has_keys("num_timesteps"))
    if info is None:
        raise DamagedArtifact(Path(ckpt) / "checkpoint.json", "missing", checkpoint_fix(ckpt))
    return int(info["num_timesteps"])


def load_checkpoint(ckpt: Path, config: dict[str, Any], env: Any, device: str) -> tuple[SAC, list[dict[str, Any]]]:
    """The model (with its replay buffer) and the curve rows of a checkpoint, each file checked first.

    :raises DamagedArtifact: a damaged file of the checkpoint (it names the file and the fix)
    """
    from darom.artifacts import DamagedArtifact, load_checked, read_csv
    from darom.agents.fast_sac import sac_class

    fix = checkpoint_fix(ckpt)
    steps = checkpoint_steps(ckpt)
    model = load_checked(ckpt / "model.zip", lambda p: sac_class(sac_kwargs(config)[0]).load(p, env=env,
                                                                                               device=device), fix)
    if int(model.num_timesteps) != steps:
        raise DamagedArtifact(ckpt / "model.zip", f"holds the model of step {model.num_timesteps}, not of step "
                              f"{steps} (checkpoint.json)", fix)
    load_checked(ckpt / "replay_buffer.pkl", model.load_replay_buffer, fix, kind="pickle")
    curves = read_csv(ckpt / "curves.csv", fix=fix, columns=("env_steps",))
    if curves is None:
        raise DamagedArtifact(ckpt / "curves.csv", "missing", fix)
    return model, curves.to_dict("records")


def latest_checkpoint(run_dir: Path) -> Path | None:
    """The newest complete checkpoint folder of a run (one with ``checkpoint.json``), or None."""
    done = sorted(p for p in (Path(run_dir) / "checkpoint").glob("step-*") if (p / "checkpoint.json").exists())
    return done[-1] if done else None


def _pause_for_tests(num_timesteps: int) -> None:
    """Test hook: with ``DAROM_TEST_PAUSE_IN_CHECKPOINT=<steps>:<marker file>[:<go file>]`` the
    checkpoint at that step stops half-written (marker written) so that a test can kill the process
    there, or, with a go file, do something while the run is mid-way and then let it go on."""
    spec = os.environ.get("DAROM_TEST_PAUSE_IN_CHECKPOINT")
    if spec and int(spec.split(":", 1)[0]) == num_timesteps:
        _, marker, *go = spec.split(":")
        Path(marker).write_text(str(os.getpid()))
        deadline = time.time() + 600
        while time.time() < deadline and not (go and Path(go[0]).exists()):
            time.sleep(0.1)


def sac_kwargs(config: dict[str, Any]) -> tuple[str, dict[str, Any]]:
    """(trainer, keyword arguments of SAC) of a run config: ``sac`` without ``trainer``, and
    ``gradient_steps`` times ``n_envs`` so that the updates per env step stay the config's."""
    kwargs = dict(config["sac"])
    trainer = kwargs.pop("trainer", "sb3")
    n_envs = int(config.get("n_envs", 1))
    if n_envs > 1 and int(kwargs.get("gradient_steps", 1)) > 0:
        kwargs["gradient_steps"] = int(kwargs.get("gradient_steps", 1)) * n_envs
    return trainer, kwargs


def _build_model(config: dict[str, Any], env: Any, device: str) -> SAC:
    from darom.agents.encoders import policy_kwargs_for
    from darom.agents.fast_sac import sac_class

    layout = merge_layout(config["method"]["view"], config["max_delay"])
    trainer, kwargs = sac_kwargs(config)
    return sac_class(trainer)("MlpPolicy", env, seed=config["seed"], device=device, verbose=0,
                              policy_kwargs=policy_kwargs_for(config["method"]["encoder"], layout), **kwargs)


def _monitored_env(method: str, difficulty: str, delay_profile: Any, max_delay: int,
                   env_config: dict[str, Any]) -> Any:
    """One training env (the method's stack with its training reward) in a Monitor."""
    from stable_baselines3.common.monitor import Monitor

    return Monitor(make_env(method, difficulty, delay_profile, max_delay, env_config, train_reward=True))


def make_training_env(config: dict[str, Any]) -> Any:
    """The training env of a config: one env in this process, or ``n_envs`` worker processes.

    Its env config is ``env`` with ``train_env`` on top: keys that shape the training MDP only
    (e.g. ``idle_limit_s``); evaluations, in training and for the tables, use ``env`` alone."""
    env_config = {**config["env"], **config.get("train_env", {})}  # train_env: training-only MDP keys
    make = functools.partial(_monitored_env, config["method"]["name"], config["difficulty"],
                             config["delay_profile"], config["max_delay"], env_config)
    n_envs = int(config.get("n_envs", 1))
    if n_envs == 1:
        return make()
    from stable_baselines3.common.vec_env import SubprocVecEnv

    return SubprocVecEnv([make] * n_envs)


def run_training(config: dict[str, Any], run_dir: Path, progress_bar: bool = True,
                 device: str = "auto", callbacks: list[BaseCallback] | None = None) -> dict[str, Any]:
    """Train (resuming from ``checkpoint/`` when there is one) and write the run's files.

    :param callbacks: more SB3 callbacks (e.g. :func:`darom.experiments.progress.sb3_callback`)

    :return: ``{"resumed_from": env steps of the checkpoint resumed (0 for a fresh run),
        "num_timesteps": env steps at the end}``
    """
    import torch

    torch.set_num_threads(int(config.get("torch_threads", 1)))
    env = make_training_env(config)
    ckpt = latest_checkpoint(run_dir)
    rows: list[dict[str, Any]] = []
    resumed_from = 0
    if ckpt is not None:
        try:
            model, rows = load_checkpoint(ckpt, config, env, device)
        except BaseException:
            env.close()
            raise
        resumed, resumed_from = True, int(model.num_timesteps)
    else:
        model = _build_model(config, env, device)
        resumed = False
    model.set_logger(configure(str(run_dir / "logs"), ["log", "csv"]))
    curves = CurvesCallback(rows)
    remaining = int(config["timesteps"]) - int(model.num_timesteps)
    try:
        if remaining > 0:
            model.learn(remaining, callback=[curves, CheckpointAndEval(run_dir, config, curves), *(callbacks or [])],
                        progress_bar=progress_bar, reset_num_timesteps=not resumed, log_interval=10)
    finally:
        env.close()
    atomic_write(run_dir / "curves.csv", lambda tmp: curves.frame().to_csv(tmp, index=False))
    _save_model(model, run_dir / "model.zip")
    if not (run_dir / "best_model.zip").exists():  # no in-training evaluation: the final model is played
        _export(model, run_dir / "policy", config, run_dir, int(model.num_timesteps))
    else:  # the best's policy/ was written with it; a kill in between left an older one: rewritten
        ship_policy(run_dir)
    return {"resumed_from": resumed_from, "num_timesteps": int(model.num_timesteps)}
