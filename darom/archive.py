"""Evaluation episodes that outlive their machine: ``python -m darom grid --archive DIR``.

A long grid (the ``laptop`` preset: 66 training runs, several sittings) keeps its work in
its run folder, and the models there are too large to commit. A sitting on a fresh machine
therefore starts without the runs of the last one, and a table row needs *all* its training
seeds trained on one machine before it can be evaluated. Evaluation episodes are small:
with ``--archive DIR`` the grid copies every evaluation chunk it finds or plays (the
episodes ``[a, b)`` of one evaluation seed of one row, :mod:`darom.grid`) into ``DIR``, and
takes a chunk from ``DIR`` instead of playing it. A row whose seeds are each either archived
or trained here is then complete, even when no machine ever held all its runs.

A chunk is named by what decides its episodes, never by a path (:func:`identity`): method,
difficulty, delay profile, env config, evaluation seed, ``a``, ``b`` and the training run
by its folder under the run folder (``<method>/<difficulty>/s<seed>-<config hash>``,
:func:`darom.training.run_dir_for`), so a run with the same config has the same name on any
machine. An archived chunk is that run's evaluation as it was played; a run retrained
elsewhere is not played again for it (as with any cached result). An entry also keeps what
playing it took (``compute``: wall and CPU seconds, host; :mod:`darom.compute`).
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from darom.evaluation import EVALUATION_FORMAT
from darom.utils import atomic_write_json, atomic_write_text, config_hash


def identity(job: dict[str, Any], out: str | os.PathLike) -> dict[str, Any]:
    """What decides the episodes of an evaluation chunk (a grid chunk task's ``job``).

    :param job: ``method``, ``difficulty``, ``profile``, ``env_config``, ``run``, ``eval_seed``, ``a``, ``b``
    :param out: the grid's run folder (a learned method's ``run`` lies under it)
    """
    run = job.get("run")
    if run:
        run = Path(run).absolute()
        base = Path(out).absolute()
        run = run.relative_to(base).as_posix() if run.is_relative_to(base) else run.name
    return {"method": job["method"], "difficulty": job["difficulty"], "profile": job["profile"],
            "env_config": job["env_config"] or {}, "run": run or None, "eval_seed": int(job["eval_seed"]),
            "a": int(job["a"]), "b": int(job["b"]), "format": EVALUATION_FORMAT}


def entry_path(archive: str | os.PathLike, ident: dict[str, Any]) -> Path:
    """The archive file of a chunk: readable name, then the hash of its identity."""
    profile = ident["profile"] if isinstance(ident["profile"], str) else "custom"
    return Path(archive) / (f"{ident['method']}_{ident['difficulty']}_{profile}_s{ident['eval_seed']}_"
                            f"{ident['a']:05d}-{ident['b']:05d}_{config_hash(ident, 12)}.json")


def store(job: dict[str, Any], out: str | os.PathLike, archive: str | os.PathLike) -> Path | None:
    """Copy a played chunk (``job["path"]``) into the archive; returns the entry, or ``None``
    when the chunk has not been played. An entry already there is left as it is."""
    from darom.grid import read_chunk

    episodes = read_chunk(job["path"])  # a damaged chunk is set aside (and played again), never archived
    if episodes is None:
        return None
    ident = identity(job, out)
    dst = entry_path(archive, ident)
    if _read_entry(dst) is None:  # missing, or damaged and set aside
        from darom.artifacts import has_keys, read_json
        from darom.compute import chunk_compute_path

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


def restore(job: dict[str, Any], out: str | os.PathLike, archive: str | os.PathLike) -> bool:
    """Write a chunk's file (``job["path"]``) from the archive when the archive holds it.

    A torn archive file is moved aside with a warning (the chunk is then played where its run is).

    :return: whether the chunk's file now exists (it may have existed before)

    :raises DamagedArtifact: an archive file whose identity is not the chunk's (edited)
    """
    from darom.artifacts import DamagedArtifact, quote
    from darom.grid import read_chunk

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
