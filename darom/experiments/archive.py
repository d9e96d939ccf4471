"""Evaluation episodes that outlive their machine: ``python -m darom grid --archive DIR``.

A long grid (the ``laptop`` preset: 66 training runs, several sittings) keeps its work in
its run folder, and the SB3 models there are too large to commit (11.6 MB each; the played actor
alone, which the archive ships, is 0.83 MB). A sitting on a fresh machine
therefore starts without the runs of the last one, and a table row needs *all* its training
seeds trained on one machine before it can be evaluated. Evaluation episodes are small:
with ``--archive DIR`` the grid copies every evaluation chunk it finds or plays (the
episodes ``[a, b)`` of one evaluation seed of one row, :mod:`darom.experiments.grid`) into ``DIR``, and
takes a chunk from ``DIR`` instead of playing it. A row whose seeds are each either archived
or trained here is then complete, even when no machine ever held all its runs.

A chunk is named by what decides its episodes, never by a path (:func:`identity`): method,
difficulty, delay profile, env config, evaluation seed, ``a``, ``b`` and the training run
by its folder under the run folder (``<method>/<difficulty>/s<seed>-<config hash>``,
:func:`darom.experiments.runs.run_dir_for`), so a run with the same config has the same name on any
machine. An archived chunk is that run's evaluation as it was played; a run retrained
elsewhere is not played again for it (as with any cached result). An entry also keeps what
playing it took (``compute``: wall and CPU seconds, host; :mod:`darom.experiments.compute`).

A finished training run's *record* goes there too, under ``runs/`` by the same folder name
(:func:`store_run`): its config, ``done.json``, learning curves, held-out evaluations and what
training took (:data:`RUN_RECORD`, a few kB), and the policy its table rows play (``policy/``, the
deterministic actor as float32 weights and a JSON that rebuilds it, :mod:`darom.agents.policy_file`;
0.83 MB for DAROM-GRU), never its SB3 models. With the policy, ``python -m darom archive verify``
replays archived chunks with today's code and compares them (:mod:`darom.experiments.verify`). The learning-curve figures read
it where the run is not on this machine (:func:`run_record`), and :func:`darom.experiments.plan.plan` leaves
out a training run whose record is archived and whose chunks are all there: a fresh machine then
trains nothing to arrive at the committed tables and figures.
"""
from __future__ import annotations

import functools
import json
import os
import shutil
from pathlib import Path
from typing import Any

from darom.agents.policy_file import SPEC_FILE, WEIGHTS_FILE, find_policy, write_folder
from darom.experiments.evaluation import EVALUATION_FORMAT
from darom.utils import atomic_write_json, atomic_write_text, config_hash


def read_chunk(path: str | os.PathLike) -> list[dict[str, Any]] | None:
    """The episodes of a chunk file, or ``None`` when it is missing or damaged (then it is moved aside
    with a warning, :func:`darom.artifacts.read_json`, and played again)."""
    from darom.artifacts import read_json

    def check(value: Any) -> str | None:
        if not isinstance(value, list) or not all(isinstance(r, dict) and "seed" in r and "outcome" in r
                                                  for r in value):
            return "not a list of episodes"
        return None
    return read_json(path, fix=None, check=check)


def identity(job: dict[str, Any], out: str | os.PathLike) -> dict[str, Any]:
    """What decides the episodes of an evaluation chunk (a grid chunk task's ``job``).

    :param job: ``method``, ``difficulty``, ``profile``, ``env_config``, ``run``, ``eval_seed``, ``a``, ``b``
    :param out: the grid's run folder (a learned method's ``run`` lies under it)
    """
    run = _run_name(job["run"], out) if job.get("run") else None
    return {"method": job["method"], "difficulty": job["difficulty"], "profile": job["profile"],
            "env_config": job["env_config"] or {}, "run": run or None, "eval_seed": int(job["eval_seed"]),
            "a": int(job["a"]), "b": int(job["b"]), "format": EVALUATION_FORMAT}


def _run_name(run: str | os.PathLike, out: str | os.PathLike) -> str:
    """A training run's folder relative to the run folder (``<method>/<difficulty>/s<seed>-<hash>``)."""
    run, base = Path(run).absolute(), Path(out).absolute()
    return run.relative_to(base).as_posix() if run.is_relative_to(base) else run.name


def entry_path(archive: str | os.PathLike, ident: dict[str, Any]) -> Path:
    """The archive file of a chunk: readable name, then the hash of its identity."""
    profile = ident["profile"] if isinstance(ident["profile"], str) else "custom"
    return Path(archive) / (f"{ident['method']}_{ident['difficulty']}_{profile}_s{ident['eval_seed']}_"
                            f"{ident['a']:05d}-{ident['b']:05d}_{config_hash(ident, 12)}.json")


def store(job: dict[str, Any], out: str | os.PathLike, archive: str | os.PathLike) -> Path | None:
    """Copy a played chunk (``job["path"]``) into the archive; returns the entry, or ``None``
    when the chunk has not been played. An entry already there is left as it is."""
    episodes = read_chunk(job["path"])  # a damaged chunk is set aside (and played again), never archived
    if episodes is None:
        return None
    ident = identity(job, out)
    dst = entry_path(archive, ident)
    if _read_entry(dst) is None:  # missing, or damaged and set aside
        from darom.artifacts import has_keys, read_json
        from darom.experiments.compute import chunk_compute_path

        spent = read_json(chunk_compute_path(job["path"]), fix=None, check=has_keys("wall_s", "cpu_s"))
        atomic_write_json(dst, {"identity": ident, "episodes": episodes, **({"compute": spent} if spent else {})})
    return dst


def _read_entry(path: Path) -> dict[str, Any] | None:
    """An archive entry, or ``None`` when it is missing or damaged (then moved aside with a warning)."""
    from darom.artifacts import has_keys, read_json

    def check(value: Any) -> str | None:
        problem = has_keys("identity", "episodes")(value)
        return problem or (None if isinstance(value["episodes"], list) else "its episodes are not a list")
    return read_json(path, fix=None, check=check)


def archived_chunk(job: dict[str, Any], out: str | os.PathLike, archive: str | os.PathLike) -> bool:
    """Whether the archive holds a chunk (it only reads; a torn entry is set aside, as on restore)."""
    return _read_entry(entry_path(archive, identity(job, out))) is not None


def restore(job: dict[str, Any], out: str | os.PathLike, archive: str | os.PathLike) -> bool:
    """Write a chunk's file (``job["path"]``) from the archive when the archive holds it.

    A torn archive file is moved aside with a warning (the chunk is then played where its run is).

    :return: whether the chunk's file now exists (it may have existed before)

    :raises DamagedArtifact: an archive file whose identity is not the chunk's (edited)
    """
    from darom.artifacts import DamagedArtifact, quote
    dst = Path(job["path"])
    if read_chunk(dst) is not None:
        return True
    ident = identity(job, out)
    src = entry_path(archive, ident)
    saved = _read_entry(src)
    if saved is None:
        return False
    if saved["identity"] != ident:
        raise DamagedArtifact(src, "it does not hold the chunk it is named after", f"rm {quote(src)}")
    atomic_write_text(dst, json.dumps(saved["episodes"]))
    return True


RUN_RECORD = ("config.json", "curves.csv", "evals.csv", "best_model.json", "compute.json", "extended_from.json",
              "done.json")
"""The files of a training run the archive keeps (``done.json`` last: an entry with it is complete)."""


def run_entry(archive: str | os.PathLike, run_dir: str | os.PathLike, out: str | os.PathLike) -> Path:
    """The archive folder of a training run's record: ``<archive>/runs/<method>/<difficulty>/s<seed>-<hash>``."""
    return Path(archive) / "runs" / _run_name(run_dir, out)


def store_run(run_dir: str | os.PathLike, out: str | os.PathLike, archive: str | os.PathLike) -> Path | None:
    """Copy a finished run's record (:data:`RUN_RECORD`) and its played policy (``policy/``) into the
    archive; returns the entry, or ``None`` when the run has not finished. A run trained before
    policies were kept gets its ``policy/`` from its model zip first (:func:`darom.experiments.sac_run.ship_policy`).
    An entry already there is left as it is, but for a policy it lacks (added when the run has one)."""
    from darom.experiments.runs import is_done

    run_dir = Path(run_dir)
    if not is_done(run_dir):
        return None
    dst = run_entry(archive, run_dir, out)
    complete = archived_run(dst) is not None
    if not complete or find_policy(dst) is None:  # the played policy first (an entry stored before it had none)
        policy = find_policy(run_dir)
        if policy is None and ((run_dir / "best_model.zip").exists() or (run_dir / "model.zip").exists()):
            from darom.experiments.sac_run import ship_policy

            policy = ship_policy(run_dir)  # a run trained before policies were kept: from its model zip
        if policy is not None:
            write_folder(dst / "policy", {f.name: functools.partial(shutil.copyfile, f)
                                          for f in (policy / WEIGHTS_FILE, policy / SPEC_FILE)})
    if not complete:  # missing or torn (no done.json): written again, done.json last
        for name in RUN_RECORD:
            if (run_dir / name).exists():
                text = (run_dir / name).read_text()
                if name.endswith(".json"):  # another run it names (extended_from, reused_from): by its folder
                    value = json.loads(text)
                    if isinstance(value, dict):
                        text = json.dumps({k: _run_name(v, out) if _under(v, out) else v for k, v in value.items()},
                                          indent=2)
                atomic_write_text(dst / name, text)
    return dst


def _under(value: Any, out: str | os.PathLike) -> bool:
    """Whether ``value`` is an absolute path inside the run folder ``out``."""
    return isinstance(value, str) and os.path.isabs(value) and Path(value).is_relative_to(Path(out).absolute())


def archived_run(entry: str | os.PathLike) -> Path | None:
    """An archive entry of a run (:func:`run_entry`) when it is complete (its ``done.json`` and
    ``curves.csv`` are there), else ``None``."""
    from darom.experiments.runs import is_done

    entry = Path(entry)
    return entry if (entry / "curves.csv").exists() and is_done(entry) else None


def run_record(run_dir: str | os.PathLike, out: str | os.PathLike,
               archive: str | os.PathLike | None = None) -> Path | None:
    """Where a training run's record is: ``run_dir`` when it has its curves here, else its archive
    entry when the archive holds a complete one, else ``None``."""
    if (Path(run_dir) / "curves.csv").exists():
        return Path(run_dir)
    return archived_run(run_entry(archive, run_dir, out)) if archive is not None else None


def record_or_train(method: str, difficulty: str, seed: int, timesteps: int | None = None, preset: str = "quick",
                    out: str | os.PathLike = "runs", overrides: dict[str, Any] | None = None,
                    archive: str | os.PathLike | None = None) -> Path:
    """A run's folder when it finished here; else its archived record (curves, evaluations and the
    played ``policy/`` when shipped; no SB3 model), saying so; else the run, trained here (:func:`darom.experiments.training.train`, resumable).

    :param archive: the folder of :func:`store_run` (``None``: train what is not here)
    """
    from darom.experiments.training import train
    from darom.experiments.runs import is_done, resolve_config, run_dir_for

    run_dir = run_dir_for(resolve_config(method, difficulty, seed, preset, timesteps, overrides=overrides), out)
    if not is_done(run_dir) and archive is not None:
        entry = archived_run(run_entry(archive, run_dir, out))
        if entry is not None:
            print(f"{run_dir} is not on this machine: its record from the archive ({entry}; curves, "
                  f"evaluations and its played policy when shipped, no SB3 model). Without an archive it is "
                  f"trained here.")
            return entry
    return train(method, difficulty, seed, timesteps, preset, out, overrides=overrides)
