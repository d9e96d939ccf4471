"""Train one agent with Stable-Baselines3 SAC: ``darom.train(...)`` or
``python -m darom train --method darom-gru --difficulty hard --seed 0``.

A run is a pure function of its resolved config; its folder and the files in it are
:mod:`darom.experiments.runs`'s, the SAC loop, its checkpoints and in-training evaluations
:mod:`darom.experiments.sac_run`'s. The preset's *name* is part of the config (and so of the hash)
but changes nothing in training: a run whose config differs from a finished one only in ``preset``
(``laptop`` and ``quick`` share every SAC and evaluation setting, so a laptop run can equal a quick
or study run) is not trained again; its files are linked from the finished one
(:func:`~darom.experiments.runs.equivalent_run`) and ``done.json`` names the source
(``"reused_from"``). A longer run of the same config starts from a shorter one's final checkpoint
(``extend``).

The whole config (every ``sac.*`` and ``env.*`` key, the delay profile, Ω_max,
the output folder, the device) is checked before the run directory is
created, so bad input never leaves a half run behind. A run killed (even
``SIGKILL``) resumes from its last complete checkpoint. Every file is written
atomically (temp file, then rename).
"""
from __future__ import annotations

import contextlib
import os
import shutil
import time
import traceback
from pathlib import Path
from typing import Any

from darom.artifacts import DamagedArtifact, has_keys, read_json, rerun_fix
from darom.experiments.compute import COMPUTE_FILE, cpu_seconds, record_session
from darom.experiments.runs import (DEFAULT_OUT, equivalent_run, is_done, is_failed, load_curves,  # noqa: F401
                                    load_evals, read_done, read_run_config, related_runs, resolve_config,
                                    run_dir_for, run_key, stale, stale_line,  # the run folder's API, also
                                    write_csv)  # reachable from here
from darom.locks import LOCK_FILES, writer
from darom.utils import DiskFull, atomic_write_json, is_disk_full
from darom.validation import check_output_dir


KEY_FILE = "key.json"
"""A run's key as it started (:func:`_key_record`), so that an interrupted run resumes only under its own key."""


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
    from darom.experiments.sac_run import checkpoint_steps, latest_checkpoint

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
    from darom.experiments.sac_run import checkpoint_steps

    steps = checkpoint_steps(ckpt)
    atomic_write_json(run_dir / "extended_from.json", {"run": str(source), "num_timesteps": steps})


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
          preset: str | dict[str, Any] = "quick", out: str | os.PathLike | None = None, delay_profile: str = "uniform",
          max_delay: int = 20, overrides: dict[str, Any] | None = None, progress_bar: bool = True,
          device: str = "auto", progress_file: str | os.PathLike | None = None, extend: bool = False,
          wait: bool = True) -> Path:
    """Train (or resume, or reuse) one agent and return its run directory.

    The config's ``sac.trainer`` picks SB3's own ``SAC.train`` (``"sb3"``) or
    :class:`darom.agents.fast_sac.FastSAC` (``"fast"``, the presets' default: same
    math, faster); ``n_envs`` > 1 collects experience in that many env worker
    processes (see :func:`darom.experiments.sac_run.run_training`). Parameters as
    :func:`resolve_config`, plus:

    :param out: root folder of runs (default ``$DAROM_RUNS`` or ``./runs``)
    :param progress_bar: show SB3's progress bar
    :param device: torch device for SB3 (``"auto"`` uses a GPU when there is one;
        ``"cuda"`` without a GPU is a ``ValueError`` before anything is written)
    :raises ValueError: bad input, before anything is written
    :param progress_file: keep a :mod:`darom.experiments.progress` file (steps, steps/s, ETA) here
    :param extend: a new run starts from the final checkpoint of the longest finished run that
        differs only in a smaller budget (:func:`shorter_run`), so a study can grow in steps; such a
        run equals a resumed one, not an uninterrupted one, and says so (``extended_from.json``,
        ``done.json``). Off by default: a run is then a function of its config alone
    :param wait: when another process writes the run (:mod:`darom.locks`), wait for it (then
        reuse what it finished), else raise :class:`darom.locks.Busy` (the grid moves on)
    :raises DamagedArtifact: a damaged file of the run (it names the file and the fix)
    :raises DiskFull: no space left to write a file of the run (no part of it is left)
    """
    config = resolve_config(method, difficulty, seed, preset, timesteps, delay_profile, max_delay, overrides)
    return train_config(config, out, progress_bar, device, progress_file, extend, wait)


def train_config(config: dict[str, Any], out: str | os.PathLike | None = None, progress_bar: bool = True,
                 device: str = "auto", progress_file: str | os.PathLike | None = None, extend: bool = False,
                 wait: bool = True, announce: bool = True) -> Path:
    """:func:`train` for a config resolved once (:func:`resolve_config`), as the grid's tasks receive it.

    A finished (or interrupted) run whose key (:func:`darom.experiments.runs.run_key`: data, code,
    versions) is not today's is trained again from scratch, and says so in one line
    (:func:`darom.experiments.runs.stale_line`) when ``announce``.

    :param config: a resolved config; parameters as :func:`train`
    :param announce: print the line of a stale run (the grid prints its plan's instead)
    """
    from darom.agents.fast_sac import check_device

    check_output_dir(out if out is not None else DEFAULT_OUT, "out (the root folder of runs)")
    check_device(device)
    run_dir = run_dir_for(config, out)
    with writer(run_dir, wait=wait):  # one writer per run, for the whole write
        return _train_here(config, run_dir, out, progress_bar, device, progress_file, extend, announce)


RUN_FORMAT = 2
"""The format of ``done.json`` / ``key.json``: 2 = complete keys (``key``, ``commit``); 1 (no number) before."""


def _key_record(config: dict[str, Any]) -> dict[str, Any]:
    from darom.experiments.keys import git_commit

    return {"key": run_key(config), "commit": git_commit(), "format": RUN_FORMAT}


def _train_here(config: dict[str, Any], run_dir: Path, out: str | os.PathLike | None, progress_bar: bool,
                device: str, progress_file: str | os.PathLike | None, extend: bool, announce: bool = True) -> Path:
    """The body of :func:`train`, run by the run's only writer."""
    import sys

    from darom.experiments.sac_run import checkpoint_steps, latest_checkpoint

    read_run_config(run_dir)  # a damaged config.json is named (its hash is the folder's: the config)
    if is_done(run_dir) or latest_checkpoint(run_dir) is not None:  # made under today's key, or again from scratch
        made = read_done(run_dir) or read_json(run_dir / KEY_FILE, fix=rerun_fix(run_dir), check=has_keys()) or {}
        difference = stale(run_dir, config, made)
        if difference is None and is_done(run_dir):
            return run_dir
        if difference is not None:
            if announce:
                print(stale_line(run_dir, config, difference, "retraining"), file=sys.stderr, flush=True)
            _clear_failed(run_dir)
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
    atomic_write_json(run_dir / KEY_FILE, _key_record(config))  # what an interrupted run resumes under
    from darom.experiments.sac_run import run_training

    callbacks = []
    if progress_file is not None:
        from darom.experiments.progress import sb3_callback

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
    finally:  # the sitting's compute (darom.experiments.compute); a failure to record it never hides the run's own
        ckpt = latest_checkpoint(run_dir)
        steps_to = info["num_timesteps"] if outcome == "finished" else (checkpoint_steps(ckpt) if ckpt else 0)
        with contextlib.suppress(OSError):
            record_session(run_dir, time.time() - wall0, cpu_seconds() - cpu0, steps_from, steps_to, outcome)
    extended = read_json(run_dir / "extended_from.json", fix=rerun_fix(run_dir), check=has_keys("run"))
    if extended is not None:
        info["extended_from"] = extended["run"]
    atomic_write_json(run_dir / "done.json", {"finished": time.strftime("%Y-%m-%dT%H:%M:%S"), **info,
                                              **_key_record(config)})
    return run_dir
