"""The SB3 side of training: model construction, learning curves, checkpoints
(model + replay buffer) and resumption, in-training evaluation keeping the
best model. :func:`darom.training.train` is the public entry point.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure

from darom.agents import make_env, merge_layout
from darom.scoring import darom_reward
from darom.utils import atomic_write, atomic_write_json

CURVE_COLUMNS = ["env_steps", "episode", "episode_return", "train_return", "success", "outcome",
                 "critic_loss", "actor_loss", "ent_coef"]
_LOSS_KEYS = {"critic_loss": "train/critic_loss", "actor_loss": "train/actor_loss", "ent_coef": "train/ent_coef"}


def _save_model(model: SAC, path: Path) -> None:
    atomic_write(path, lambda tmp: (model.save(tmp + ".zip"), os.replace(tmp + ".zip", tmp)))


class CurvesCallback(BaseCallback):
    """Records one row per finished training episode (see :data:`CURVE_COLUMNS`).

    :param rows: rows of an earlier (resumed) part of the run
    """

    def __init__(self, rows: list[dict[str, Any]] | None = None) -> None:
        super().__init__()
        self.rows: list[dict[str, Any]] = list(rows or [])
        self._losses: dict[str, float] = {k: float("nan") for k in _LOSS_KEYS}
        self._darom_return = 0.0
        self._train_return = 0.0

    def _on_step(self) -> bool:
        values = self.model.logger.name_to_value
        for key, logged in _LOSS_KEYS.items():
            if logged in values:
                self._losses[key] = float(values[logged])
        info = self.locals["infos"][0]
        self._darom_return += darom_reward(info.get("rewards", {}))
        self._train_return += float(self.locals["rewards"][0])
        if self.locals["dones"][0]:
            outcome = info.get("outcome", "no_merge")
            self.rows.append({"env_steps": self.num_timesteps, "episode": len(self.rows) + 1,
                              "episode_return": self._darom_return, "train_return": self._train_return,
                              "success": float(outcome == "success"), "outcome": outcome, **self._losses})
            self._darom_return = self._train_return = 0.0
        return True

    def frame(self) -> pd.DataFrame:
        return pd.DataFrame(self.rows, columns=CURVE_COLUMNS)


class CheckpointAndEval(BaseCallback):
    """Every ``checkpoint_freq`` steps saves model, replay buffer and curves to
    ``checkpoint/``; every ``eval_freq`` steps evaluates ``eval_episodes``
    deterministic episodes and keeps ``best_model.zip`` by success rate."""

    def __init__(self, run_dir: Path, config: dict[str, Any], curves: CurvesCallback) -> None:
        super().__init__()
        self.run_dir, self.config, self.curves = run_dir, config, curves
        self.best_success = -1.0
        self.evals: list[dict[str, float]] = []

    def _on_step(self) -> bool:
        n = self.num_timesteps
        if self.config["checkpoint_freq"] and n % self.config["checkpoint_freq"] == 0:
            save_checkpoint(self.model, self.run_dir, self.curves)
        if self.config["eval_freq"] and self.config["eval_episodes"] and n % self.config["eval_freq"] == 0:
            self._evaluate()
        return True

    def _evaluate(self) -> None:
        from darom.evaluation import run_episodes

        cfg = self.config
        snapshot = self.run_dir / "checkpoint" / "eval_model.zip"
        snapshot.parent.mkdir(exist_ok=True)
        _save_model(self.model, snapshot)
        # the training env holds this process's libsumo: evaluate in a worker process
        rows = run_episodes(None, cfg["method"]["name"], cfg["difficulty"], cfg["delay_profile"],
                            seeds=[10_000_000 + cfg["seed"] * 1000 + i for i in range(cfg["eval_episodes"])],
                            max_delay=cfg["max_delay"], env_config=cfg["env"], run=str(snapshot),
                            in_subprocess=True)
        success = float(np.mean([r["outcome"] == "success" for r in rows]))
        self.evals.append({"env_steps": self.num_timesteps, "success_rate": 100 * success,
                           "avg_return": float(np.mean([r["return"] for r in rows]))})
        atomic_write(self.run_dir / "evals.csv", lambda tmp: pd.DataFrame(self.evals).to_csv(tmp, index=False))
        if success > self.best_success:
            self.best_success = success
            _save_model(self.model, self.run_dir / "best_model.zip")


def save_checkpoint(model: SAC, run_dir: Path, curves: CurvesCallback) -> None:
    """Write ``checkpoint/``: replay buffer and curves first, the model, then
    ``checkpoint.json`` last so a half-written checkpoint is never resumed."""
    ckpt = run_dir / "checkpoint"
    ckpt.mkdir(exist_ok=True)
    atomic_write(ckpt / "replay_buffer.pkl", lambda tmp: model.save_replay_buffer(tmp))
    atomic_write(ckpt / "curves.csv", lambda tmp: curves.frame().to_csv(tmp, index=False))
    _save_model(model, ckpt / "model.zip")
    atomic_write_json(ckpt / "checkpoint.json", {"num_timesteps": int(model.num_timesteps)})


def _build_model(config: dict[str, Any], env: Any, device: str) -> SAC:
    from darom.encoders import policy_kwargs_for

    layout = merge_layout(config["method"]["view"], config["max_delay"])
    return SAC("MlpPolicy", env, seed=config["seed"], device=device, verbose=0,
               policy_kwargs=policy_kwargs_for(config["method"]["encoder"], layout), **config["sac"])


def run_training(config: dict[str, Any], run_dir: Path, progress_bar: bool = True,
                 device: str = "auto", callbacks: list[BaseCallback] | None = None) -> dict[str, Any]:
    """Train (resuming from ``checkpoint/`` when there is one) and write the run's files.

    :param callbacks: more SB3 callbacks (e.g. :func:`darom.progress.sb3_callback`)

    :return: ``{"resumed_from": env steps of the checkpoint resumed (0 for a fresh run),
        "num_timesteps": env steps at the end}``
    """
    import torch
    from stable_baselines3.common.monitor import Monitor

    torch.set_num_threads(int(config.get("torch_threads", 1)))
    env = Monitor(make_env(config["method"]["name"], config["difficulty"], config["delay_profile"],
                           config["max_delay"], config["env"], train_reward=True))
    ckpt = run_dir / "checkpoint"
    rows: list[dict[str, Any]] = []
    resumed_from = 0
    if (ckpt / "checkpoint.json").exists():
        model = SAC.load(ckpt / "model.zip", env=env, device=device)
        model.load_replay_buffer(ckpt / "replay_buffer.pkl")
        rows = pd.read_csv(ckpt / "curves.csv").to_dict("records")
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
    return {"resumed_from": resumed_from, "num_timesteps": int(model.num_timesteps)}
