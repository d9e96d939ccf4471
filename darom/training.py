"""Train one agent with Stable-Baselines3 SAC: ``darom.train(...)`` or
``python -m darom train --method darom-gru --difficulty hard --seed 0``.

A run is a pure function of its resolved config. Its directory
``<out>/<method>/<difficulty>/s<seed>-<hash>`` holds:

- ``config.json``: the whole resolved config (written first);
- ``model.zip``: the final SB3 model (``SAC.load`` reloads it);
- ``best_model.zip``: the best in-training evaluation (:func:`darom._sac.selection_key`), when
  evaluation runs; ``best_model.json``: that evaluation, its ``env_steps`` included;
- ``curves.csv``: per training episode: env steps, DAROM return, success,
  critic loss, actor loss, entropy coefficient (the learning-curve figures);
- ``logs/``: SB3's human-readable ``log.txt`` and ``progress.csv``;
- ``checkpoint/step-<n>/``: model + replay buffer every ``checkpoint_freq`` steps
  (``checkpoint.json`` written last marks it complete); a rerun of an
  interrupted run resumes from the newest complete one (the replay buffer,
  1.09 GB for the paper preset, is written once per checkpoint, never more often);
- ``done.json``: written last; a run with it is reused, never retrained;
- ``failed.json``: the error of a run that raised; a rerun of a failed run
  discards its partial files and trains it again from scratch.

The preset's *name* is part of the config (and so of the hash) but changes
nothing in training: a run whose config differs from a finished one only in
``preset`` (``laptop`` and ``quick`` share every SAC and evaluation setting,
so a laptop run can equal a quick or study run) is not trained again; its
files are linked from the finished one (:func:`equivalent_run`) and
``done.json`` names the source (``"reused_from"``).

The whole config (every ``sac.*`` and ``env.*`` key, the delay profile, Ω_max,
the output folder, the device) is checked before the run directory is
created, so bad input never leaves a half run behind. A run killed (even
``SIGKILL``) resumes from its last complete checkpoint. Every file is written
atomically (temp file, then rename).
"""
from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import time
import traceback
from pathlib import Path
from typing import Any

import pandas as pd

from darom.artifacts import DamagedArtifact, has_keys, read_csv, read_json, rerun_fix
from darom.compute import COMPUTE_FILE, cpu_seconds, record_session
from darom.locks import LOCK_FILES, writer
from darom.methods import check_difficulty, get_method
from darom.presets import PRESETS, apply_overrides, check_run_config, get_preset, parse_set, steps_for
from darom.utils import DiskFull, atomic_write, atomic_write_json, config_hash, is_disk_full
from darom.validation import check_number, check_output_dir

DEFAULT_OUT = Path(os.environ.get("DAROM_RUNS", "runs"))


def resolve_config(method: str, difficulty: str = "hard", seed: int = 0, preset: str = "quick",
                   timesteps: int | None = None, delay_profile: str = "uniform", max_delay: int = 20,
                   overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """The whole config of a training run (what its hash names).

    :param method: a name of :data:`darom.methods.METHODS` that is learned
    :param difficulty: ``"easy"``, ``"medium"`` or ``"hard"``
    :param seed: training seed (SAC, the environment's traffic and delays)
    :param preset: a name of :data:`darom.presets.PRESETS`
    :param timesteps: env steps; ``None`` takes the preset's for this method and
        difficulty (:func:`darom.presets.steps_for`)
    :param delay_profile: training delay profile (the paper: uniform)
    :param max_delay: Ω_max in steps
    :param overrides: preset keys to change, e.g. ``{"sac.batch_size": 256}``
    :raises ValueError: any bad value (types and ranges of every key are checked)
    """
    from darom.delay.profiles import check_max_delay, profile_spec

    if not isinstance(method, str):
        raise ValueError(f"method must be a method name, got {method!r}")
    m = get_method(method)
    if not m.learned:
        raise ValueError(f"method {method!r} is a controller, not a learned agent: nothing to train")
    check_difficulty(difficulty)
    seed = check_number("seed", seed, integer=True, low=0)
    if not isinstance(preset, str):
        raise ValueError(f"preset must be a preset name, got {preset!r}")
    cfg = apply_overrides(get_preset(preset), overrides)
    if timesteps is not None:
        cfg["timesteps"] = check_number("timesteps", timesteps, integer=True, low=1)
    check_run_config(cfg)
    cfg["timesteps"] = cfg["timesteps"] if timesteps is not None else steps_for(cfg, method, difficulty)
    max_delay = check_max_delay(max_delay)
    profile = profile_spec(delay_profile, max_delay)
    for key in ("train_seeds", "table_episodes", "table_repeats", "table_protocol", "timesteps_by_method"):
        cfg.pop(key, None)
    return {"method": m.to_dict(), "difficulty": difficulty, "seed": seed, "preset": preset,
            "delay_profile": profile, "max_delay": max_delay, **cfg}


def run_dir_for(config: dict[str, Any], out: str | os.PathLike | None = None) -> Path:
    """Where a config's run lives."""
    base = Path(out) if out is not None else DEFAULT_OUT
    return base / config["method"]["name"] / config["difficulty"] / f"s{config['seed']}-{config_hash(config)}"


def related_runs(config: dict[str, Any], out: str | os.PathLike | None = None,
                 ignore: tuple[str, ...] = ("preset",)) -> list[tuple[Path, dict[str, Any]]]:
    """Runs (folder, config) of ``config``'s method, difficulty and seed whose configs equal it in
    every key but ``ignore``, in name order (``config``'s own run included when it exists).

    :param config: a resolved config (:func:`resolve_config`)
    :param out: root folder of runs
    :param ignore: keys that may differ, e.g. ``("preset", "timesteps")``
    """
    want = {k: v for k, v in config.items() if k not in ignore}
    folder = run_dir_for(config, out).parent
    found = []
    for other in sorted(folder.glob(f"s{config['seed']}-*")) if folder.is_dir() else []:
        try:
            theirs = read_run_config(other)
        except (OSError, DamagedArtifact):  # a damaged run is never used (its own train names it)
            continue
        if theirs is None:
            continue
        if {k: v for k, v in theirs.items() if k not in ignore} == want:
            found.append((other, theirs))
    return found


def equivalent_run(config: dict[str, Any], out: str | os.PathLike | None = None,
                   finished: bool = True) -> Path | None:
    """A run whose config equals ``config`` in everything but the preset's name, or None.

    :param config: a resolved config (:func:`resolve_config`)
    :param out: root folder of runs
    :param finished: only a finished one (else a finished one first, then any, e.g. one still training)
    """
    found = sorted((d for d, _ in related_runs(config, out)), key=lambda d: not is_done(d))
    return next((d for d in found if is_done(d) or not finished), None)


def _reuse(source: Path, run_dir: Path, config: dict[str, Any]) -> None:
    """Give ``run_dir`` the files of the equivalent finished run ``source`` (hard links where the
    file system allows, else copies; its checkpoints are not needed), its own config, and a
    ``done.json`` naming the source, written last."""
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_json(run_dir / "config.json", config)
    for path in sorted(source.rglob("*")):
        rel = path.relative_to(source)
        if rel.parts[0] in ("checkpoint", "config.json", "done.json", *LOCK_FILES) or path.is_dir():
            continue
        _link(path, run_dir / rel)
    done = read_done(source)
    atomic_write_json(run_dir / "done.json", {**done, "reused_from": str(source)})


def shorter_run(config: dict[str, Any], out: str | os.PathLike | None = None) -> tuple[Path, Path] | None:
    """The longest finished run equal to ``config`` but for the preset's name and a smaller
    ``timesteps`` whose last checkpoint holds its final state, as (run, checkpoint); or None.

    :param config: a resolved config (:func:`resolve_config`)
    :param out: root folder of runs
    """
    from darom._sac import checkpoint_steps, latest_checkpoint

    best: tuple[int, Path, Path] | None = None
    for other, theirs in related_runs(config, out, ignore=("preset", "timesteps")):
        steps = theirs.get("timesteps")
        if not (is_done(other) and isinstance(steps, int) and steps < config["timesteps"]):
            continue
        ckpt = latest_checkpoint(other)
        if ckpt is None or checkpoint_steps(ckpt) != steps:
            continue
        if best is None or steps > best[0]:
            best = (steps, other, ckpt)
    return (best[1], best[2]) if best else None


def _link(src: Path, dst: Path) -> None:
    """``dst`` becomes a hard link of ``src`` (a copy where links fail), atomically."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_name(dst.name + ".tmp")
    tmp.unlink(missing_ok=True)
    try:
        os.link(src, tmp)
    except OSError:
        shutil.copy2(src, tmp)
    os.replace(tmp, dst)


def _extend(source: Path, ckpt: Path, run_dir: Path, config: dict[str, Any]) -> None:
    """Start ``run_dir`` from the final checkpoint ``ckpt`` of the shorter run ``source``: the
    checkpoint (its ``checkpoint.json`` last), the evaluations and the best model, then
    ``extended_from.json``; training then resumes from it as from an interruption."""
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_json(run_dir / "config.json", config)
    for path in sorted((p for p in ckpt.iterdir() if p.is_file()), key=lambda p: p.name == "checkpoint.json"):
        _link(path, run_dir / "checkpoint" / ckpt.name / path.name)
    for name in ("evals.csv", "best_model.zip", "best_model.json", COMPUTE_FILE):
        if (source / name).exists():
            _link(source / name, run_dir / name)
    from darom._sac import checkpoint_steps

    steps = checkpoint_steps(ckpt)
    atomic_write_json(run_dir / "extended_from.json", {"run": str(source), "num_timesteps": steps})


def is_done(run_dir: str | os.PathLike) -> bool:
    """Whether a run finished (its ``done.json`` exists).

    :raises DamagedArtifact: a ``done.json`` that is not a complete JSON object
    """
    return read_done(run_dir) is not None


def read_done(run_dir: str | os.PathLike) -> dict[str, Any] | None:
    """A run's ``done.json`` (checked), or ``None`` when it has none."""
    return read_json(Path(run_dir) / "done.json", fix=rerun_fix(run_dir), check=has_keys())  # older ones too


def read_run_config(run_dir: str | os.PathLike) -> dict[str, Any] | None:
    """A run's ``config.json`` (checked: a JSON object whose hash is the one in the folder's name),
    or ``None`` when it has none.

    :raises DamagedArtifact: a torn or edited ``config.json``
    """
    run_dir = Path(run_dir)

    def check(value: Any) -> str | None:
        problem = has_keys("method", "difficulty", "seed")(value)
        if problem is None and not run_dir.name.endswith(f"-{config_hash(value)}"):
            return f"holds a config whose hash {config_hash(value)} is not the one in the folder's name"
        return problem
    return read_json(run_dir / "config.json", fix=rerun_fix(run_dir), check=check)


def is_failed(run_dir: str | os.PathLike) -> bool:
    """Whether a run raised an error (its ``failed.json`` exists); a rerun retries it from scratch."""
    return (Path(run_dir) / "failed.json").exists()


def _mark_failed(run_dir: Path, exc: BaseException) -> None:
    with contextlib.suppress(OSError):  # the run's own error is the one to report
        _write_failed(run_dir, exc)


def _write_failed(run_dir: Path, exc: BaseException) -> None:
    atomic_write_json(run_dir / "failed.json", {
        "failed": time.strftime("%Y-%m-%dT%H:%M:%S"), "error": f"{type(exc).__name__}: {exc}",
        "traceback": traceback.format_exc()})


def _clear_failed(run_dir: Path) -> None:
    """Remove every file of a failed run except its config, so the rerun starts clean."""
    for child in run_dir.iterdir():
        if child.name not in ("config.json", *LOCK_FILES):
            shutil.rmtree(child) if child.is_dir() and not child.is_symlink() else child.unlink()


def train(method: str, difficulty: str = "hard", seed: int = 0, timesteps: int | None = None,
          preset: str = "quick", out: str | os.PathLike | None = None, delay_profile: str = "uniform",
          max_delay: int = 20, overrides: dict[str, Any] | None = None, progress_bar: bool = True,
          device: str = "auto", progress_file: str | os.PathLike | None = None, extend: bool = False,
          wait: bool = True) -> Path:
    """Train (or resume, or reuse) one agent and return its run directory.

    The config's ``sac.trainer`` picks SB3's own ``SAC.train`` (``"sb3"``) or
    :class:`darom.fast_sac.FastSAC` (``"fast"``, the presets' default: same
    math, faster); ``n_envs`` > 1 collects experience in that many env worker
    processes (see :func:`darom._sac.run_training`). Parameters as
    :func:`resolve_config`, plus:

    :param out: root folder of runs (default ``$DAROM_RUNS`` or ``./runs``)
    :param progress_bar: show SB3's progress bar
    :param device: torch device for SB3 (``"auto"`` uses a GPU when there is one;
        ``"cuda"`` without a GPU is a ``ValueError`` before anything is written)
    :raises ValueError: bad input, before anything is written
    :param progress_file: keep a :mod:`darom.progress` file (steps, steps/s, ETA) here
    :param extend: a new run starts from the final checkpoint of the longest finished run that
        differs only in a smaller budget (:func:`shorter_run`), so a study can grow in steps; such a
        run equals a resumed one, not an uninterrupted one, and says so (``extended_from.json``,
        ``done.json``). Off by default: a run is then a function of its config alone
    :param wait: when another process writes the run (:mod:`darom.locks`), wait for it (then
        reuse what it finished), else raise :class:`darom.locks.Busy` (the grid moves on)
    :raises DamagedArtifact: a damaged file of the run (it names the file and the fix)
    :raises DiskFull: no space left to write a file of the run (no part of it is left)
    """
    from darom.fast_sac import check_device

    config = resolve_config(method, difficulty, seed, preset, timesteps, delay_profile, max_delay, overrides)
    check_output_dir(out if out is not None else DEFAULT_OUT, "out (the root folder of runs)")
    check_device(device)
    run_dir = run_dir_for(config, out)
    with writer(run_dir, wait=wait):  # one writer per run, for the whole write
        return _train_here(config, run_dir, out, progress_bar, device, progress_file, extend)


def _train_here(config: dict[str, Any], run_dir: Path, out: str | os.PathLike | None, progress_bar: bool,
                device: str, progress_file: str | os.PathLike | None, extend: bool) -> Path:
    """The body of :func:`train`, run by the run's only writer."""
    from darom._sac import checkpoint_steps, latest_checkpoint

    read_run_config(run_dir)  # a damaged config.json is named (its hash is the folder's: the config)
    if is_done(run_dir):
        return run_dir
    if is_failed(run_dir):
        _clear_failed(run_dir)
    started = latest_checkpoint(run_dir) is not None  # an interrupted run of its own resumes below
    source = None if started else equivalent_run(config, out)
    if source is not None:
        _reuse(source, run_dir, config)
        return run_dir
    shorter = shorter_run(config, out) if extend and not started else None
    if shorter is not None:
        _extend(*shorter, run_dir, config)
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_json(run_dir / "config.json", config)
    from darom._sac import run_training

    callbacks = []
    if progress_file is not None:
        from darom.progress import sb3_callback

        callbacks.append(sb3_callback(progress_file, config["timesteps"]))
    ckpt = latest_checkpoint(run_dir)
    steps_from, wall0, cpu0 = (checkpoint_steps(ckpt) if ckpt else 0), time.time(), cpu_seconds()
    outcome = "interrupted"
    try:
        info = run_training(config, run_dir, progress_bar=progress_bar, device=device, callbacks=callbacks)
        outcome = "finished"
    except Exception as exc:  # an interruption (KeyboardInterrupt, a kill, a full disk) stays resumable instead
        if isinstance(exc, (DiskFull, DamagedArtifact)):  # not the run's fault: its error line says what to do
            raise
        if is_disk_full(exc):  # a write of SB3's own (its logger): name the file, or else the run
            raise DiskFull(getattr(exc, "filename", None) or run_dir) from exc
        outcome = "failed"
        _mark_failed(run_dir, exc)
        raise
    finally:  # the sitting's compute (darom.compute); a failure to record it never hides the run's own
        ckpt = latest_checkpoint(run_dir)
        steps_to = info["num_timesteps"] if outcome == "finished" else (checkpoint_steps(ckpt) if ckpt else 0)
        with contextlib.suppress(OSError):
            record_session(run_dir, time.time() - wall0, cpu_seconds() - cpu0, steps_from, steps_to, outcome)
    extended = read_json(run_dir / "extended_from.json", fix=rerun_fix(run_dir), check=has_keys("run"))
    if extended is not None:
        info["extended_from"] = extended["run"]
    atomic_write_json(run_dir / "done.json", {"finished": time.strftime("%Y-%m-%dT%H:%M:%S"), **info})
    return run_dir


def load_curves(run_dir: str | os.PathLike) -> pd.DataFrame:
    """The ``curves.csv`` of a run as a DataFrame (columns in :data:`darom._sac.CURVE_COLUMNS`).

    :raises FileNotFoundError: the run has no ``curves.csv``
    :raises DamagedArtifact: a damaged one
    """
    df = read_csv(Path(run_dir) / "curves.csv", fix=rerun_fix(run_dir), columns=("env_steps",))
    if df is None:
        raise FileNotFoundError(f"{Path(run_dir) / 'curves.csv'} does not exist: train the run first")
    return df


def load_evals(run_dir: str | os.PathLike) -> pd.DataFrame:
    """A run's in-training evaluations on its fixed held-out episodes (``evals.csv``: ``env_steps``,
    ``success_rate``, ``collision_rate``, ``no_merge_rate`` (%), ``avg_return``, ``avg_velocity`` (m/s));
    empty when the run has none (``eval_episodes`` = 0)."""
    df = read_csv(Path(run_dir) / "evals.csv", fix=rerun_fix(run_dir), columns=("env_steps", "success_rate"))
    return df if df is not None else pd.DataFrame(columns=["env_steps", "success_rate", "collision_rate",
                                                           "no_merge_rate"])


def write_csv(df: pd.DataFrame, path: str | os.PathLike) -> Path:
    """Atomically write a DataFrame as CSV."""
    return atomic_write(path, lambda tmp: df.to_csv(tmp, index=False))


def add_train_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``python -m darom train``."""
    p.add_argument("--method", required=True, help="a learned method, e.g. darom-gru")
    p.add_argument("--difficulty", default="hard", help="easy, medium or hard")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--timesteps", type=int, default=None, help="env steps (default: the preset's)")
    p.add_argument("--preset", default="quick", help=", ".join(PRESETS))
    p.add_argument("--delay-profile", default="uniform",
                   help="a profile name, a .csv of latencies in ms, or a trace as a JSON list, e.g. '[0, 3, 5]'")
    p.add_argument("--max-delay", type=int, default=20, help="Ω_max in steps")
    p.add_argument("--out", default=None, help="root folder of runs (default ./runs)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a preset key (repeatable)")
    p.add_argument("--device", default="auto")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.add_argument("--json", action="store_true", help="print the result as one JSON line")


def train_from_cli(args: argparse.Namespace) -> dict[str, Any]:
    """``python -m darom train`` -> ``{"run_dir": ...}``."""
    from darom.delay.profiles import parse_profile_arg

    run_dir = train(args.method, args.difficulty, args.seed, args.timesteps, args.preset, args.out,
                    parse_profile_arg(args.delay_profile), args.max_delay, parse_set(args.set), not args.no_progress,
                    args.device)
    return {"run_dir": str(run_dir), "config": read_run_config(run_dir)["method"]["name"]}
