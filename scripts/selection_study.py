"""The model-selection study (issue 35 item 2; design: docs/selection_study.md, pre-registered).

Trains each (method, training seed) on Hard with the library (:func:`darom.experiments.sac_run.run_training`,
the preset's config unchanged) while a callback keeps the model of every in-training evaluation step
(``<run>/evaluated/step-<n>.zip``); then plays every kept checkpoint, deterministically, with the tables'
evaluation (:func:`darom.experiments.episodes.run_episodes`) on the selection episodes S and the fresh
episodes F of the design, in chunks of 10 episodes, every checkpoint of a run one chunk before any the
next (:func:`stages`: fresh episodes first). Every (run, checkpoint, set, chunk) is cached as one small CSV
of per-episode rows (atomic write), so a rerun of the same command skips what is done and resumes an
interrupted training from its checkpoint, and an interrupted study has every checkpoint of a run on the
same episodes. ``analyse`` applies the candidate rules (:mod:`darom.experiments.selection`) and
writes ``figures/selection_study/`` (CSV, MD, PNG).

Usage (one core, in the background; rerun the same line to resume)::

    OMP_NUM_THREADS=1 PYTHONPATH=$PWD nohup .venv/bin/python scripts/selection_study.py run \\
        --seeds 90 91 > logs/selection_study.log 2>&1 &
    .venv/bin/python scripts/selection_study.py analyse          # any time: what has finished

Smoke (minutes): ``run --preset smoke --steps 300 --eval-freq 100 --episodes 3 --seeds 90 --methods
no-encoder --out runs/selection_smoke``.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
METHODS = ("no-encoder", "delayed-only", "darom-gru", "darom-gru-nosc")  # the design's order
DIFFICULTY, PROFILE, MAX_DELAY = "hard", "uniform", 20
EPISODES = 50  # per set (S and F)
CHUNK = 10  # episodes per cached chunk
SETS = ("selection", "fresh")


def episode_seeds(kind: str, train_seed: int, n: int) -> list[int]:
    """Environment seeds of the study's episodes (docs/selection_study.md section 3).

    :param kind: ``"selection"`` (S: the first 10 are the run's own in-training evaluation episodes,
        ``CheckpointAndEval._evaluate``) or ``"fresh"`` (F: seen by no rule)
    :param train_seed: the run's training seed
    :param n: episodes
    """
    base = {"selection": 10_000_000, "fresh": 50_000_000}[kind]
    if not 0 < n <= 1000:
        raise ValueError(f"episodes per set must be in 1..1000 (seeds stay inside one training seed's block), got {n}")
    return [base + 1000 * int(train_seed) + i for i in range(n)]


def log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S', time.gmtime())} UTC] {msg}", flush=True)


def study_config(method: str, seed: int, args: argparse.Namespace) -> dict[str, Any]:
    from darom.experiments.runs import resolve_config

    overrides = {}
    if args.eval_freq is not None:
        overrides.update({"eval_freq": args.eval_freq, "checkpoint_freq": args.eval_freq,
                          "eval_episodes": min(10, args.episodes)})
    return resolve_config(method, DIFFICULTY, seed, args.preset, args.steps, PROFILE, MAX_DELAY, overrides or None)


def keep_evaluated_callback(folder: Path, freq: int) -> Any:
    """An SB3 callback that saves the model at every multiple of ``freq`` env steps (the steps the run
    evaluates) as ``folder/step-<n>.zip``; it runs after the run's own evaluation of that step. A run
    resumed from a checkpoint saves that checkpoint's step first if it is missing."""
    from stable_baselines3.common.callbacks import BaseCallback

    from darom.experiments.sac_run import _crossed, _save_model

    class KeepEvaluated(BaseCallback):
        def _save(self) -> None:
            path = folder / f"step-{self.num_timesteps:06d}.zip"
            if not path.exists():
                folder.mkdir(parents=True, exist_ok=True)
                _save_model(self.model, path)

        def _on_training_start(self) -> None:
            if self.num_timesteps and self.num_timesteps % freq == 0:
                self._save()

        def _on_step(self) -> bool:
            if _crossed(self.num_timesteps, self.training_env.num_envs, freq):
                self._save()
            return True
    return KeepEvaluated()


def train_one(config: dict[str, Any], run_dir: Path) -> None:
    """Train (or resume) one run in this process; ``done.json`` last. A finished run is left alone."""
    from darom.experiments.runs import is_done
    from darom.experiments.sac_run import run_training
    from darom.locks import writer
    from darom.utils import atomic_write_json

    with writer(run_dir):
        if is_done(run_dir):
            return
        atomic_write_json(run_dir / "config.json", config)
        t0 = time.time()
        info = run_training(config, run_dir, progress_bar=False,
                            callbacks=[keep_evaluated_callback(run_dir / "evaluated", int(config["eval_freq"]))])
        atomic_write_json(run_dir / "done.json", {"finished": time.strftime("%Y-%m-%dT%H:%M:%S"),
                                                  "wall_s": round(time.time() - t0, 1), **info})


def stages(n: int) -> list[list[tuple[str, int, int]]]:
    """The order in which a run's checkpoints are played, in chunks of :data:`CHUNK` episodes, every
    checkpoint one stage before any the next: fresh chunk 0 (with the in-training evaluation, S[:10] is
    then known for every checkpoint: the rules of N = 10 can be read), then fresh and selection chunk k
    for k = 1, 2, ..., then selection chunk 0 last (the replay of the run's own evaluation, a check).
    So an interrupted study has every checkpoint of a run on the same episodes.

    :param n: episodes per set
    :return: per stage, the (set, first, end) episode ranges
    """
    parts = [(lo, min(lo + CHUNK, n)) for lo in range(0, n, CHUNK)]
    return [[("fresh", *parts[0])], *[[("fresh", *p), ("selection", *p)] for p in parts[1:]],
            [("selection", *parts[0])]]


def chunk_file(plays: Path, model: Path, kind: str, first: int) -> Path:
    """The cache of one chunk of episodes of one checkpoint: ``plays/<step>-<set>-<first>.csv``."""
    return plays / f"{model.stem}-{kind}-{first:03d}.csv"


def play(config: dict[str, Any], model: Path, parts: list[tuple[str, int, int]], plays: Path) -> pd.DataFrame:
    """Play one checkpoint on the chunks ``parts`` not yet cached, in one worker process (which holds
    libsumo); each chunk is written as its own CSV (atomic). Returns the rows played now."""
    from darom.experiments.episodes import run_episodes
    from darom.utils import atomic_write

    todo = [(kind, lo, hi) for kind, lo, hi in parts if not chunk_file(plays, model, kind, lo).exists()]
    if not todo:
        return pd.DataFrame()
    seeds = {(kind, lo): episode_seeds(kind, config["seed"], hi)[lo:] for kind, lo, hi in todo}
    rows = run_episodes(None, config["method"]["name"], DIFFICULTY, config["delay_profile"],
                        seeds=[s for part in seeds.values() for s in part], max_delay=config["max_delay"],
                        env_config=config["env"], run=str(model), in_subprocess=True)
    by_seed = {r["seed"]: r for r in rows}
    for (kind, lo), part in seeds.items():
        df = pd.DataFrame([by_seed[s] for s in part])
        atomic_write(chunk_file(plays, model, kind, lo), lambda tmp, df=df: df.to_csv(tmp, index=False))
    return pd.DataFrame(rows)


def cmd_run(args: argparse.Namespace) -> None:
    from darom.experiments.runs import is_done, run_dir_for

    out = Path(args.out)
    for seed in args.seeds:
        for method in args.methods:
            config = study_config(method, seed, args)
            run_dir = run_dir_for(config, out)
            tag = f"{method} seed {seed}"
            if not is_done(run_dir):
                log(f"train {tag}: {config['timesteps']} steps -> {run_dir}")
                t0 = time.time()
                cmd = [sys.executable, str(Path(__file__).resolve()), "_train", "--method", method, "--seed",
                       str(seed), "--preset", args.preset, "--out", str(out), "--episodes", str(args.episodes)]
                cmd += ["--steps", str(args.steps)] if args.steps else []
                cmd += ["--eval-freq", str(args.eval_freq)] if args.eval_freq else []
                subprocess.run(cmd, check=True)
                log(f"trained {tag} in {time.time() - t0:.0f} s")
            models = sorted((run_dir / "evaluated").glob("step-*.zip"))
            freq = int(config["eval_freq"])
            expected = [f"step-{n:06d}.zip" for n in range(freq, int(config["timesteps"]) + 1, freq)]
            missing = sorted(set(expected) - {m.name for m in models})
            if missing:
                log(f"warning: {tag} lacks the evaluated models {missing} (an older run?)")
            for stage in stages(args.episodes):
                for model in models:
                    t0 = time.time()
                    rows = play(config, model, stage, run_dir / "plays")
                    if len(rows):
                        counts = rows["outcome"].value_counts().to_dict()
                        log(f"played {tag} {model.stem} on {' + '.join(f'{k}[{lo}:{hi}]' for k, lo, hi in stage)} "
                            f"in {time.time() - t0:.0f} s: {counts}")
    log("all done")


def cmd_train(args: argparse.Namespace) -> None:
    from darom.experiments.runs import run_dir_for

    config = study_config(args.method, args.seed, args)
    train_one(config, run_dir_for(config, Path(args.out)))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    for name in ("run", "_train", "analyse"):
        s = sub.add_parser(name)
        s.add_argument("--preset", default="laptop")
        s.add_argument("--steps", type=int, default=None, help="env steps (default: the preset's Hard budget)")
        s.add_argument("--eval-freq", type=int, default=None, help="override eval_freq (smoke only)")
        s.add_argument("--episodes", type=int, default=EPISODES, help="episodes per set (S and F)")
        s.add_argument("--out", default=str(ROOT / "runs" / "selection_study"))
        if name == "_train":
            s.add_argument("--method", required=True)
            s.add_argument("--seed", type=int, required=True)
        else:
            s.add_argument("--seeds", type=int, nargs="+", default=[90, 91])
            s.add_argument("--methods", nargs="+", default=list(METHODS))
        if name == "analyse":
            s.add_argument("--figures", default=str(ROOT / "figures" / "selection_study"))
    args = p.parse_args(argv)
    try:
        from darom.agents.methods import get_method

        for m in getattr(args, "methods", [getattr(args, "method", None)]):
            if not get_method(m).learned:
                raise ValueError(f"method {m!r} is not learned; allowed: a learned method, e.g. {', '.join(METHODS)}")
        episode_seeds("selection", 0, args.episodes)
        if args.cmd == "run":
            cmd_run(args)
        elif args.cmd == "_train":
            cmd_train(args)
        else:
            from selection_analysis import analyse  # scripts/selection_analysis.py

            analyse(args)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
