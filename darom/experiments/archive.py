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
difficulty, delay profile, the whole resolved env config, the controllers' settings, evaluation seed,
``a``, ``b`` and the training run by its folder under the run folder
(``<method>/<difficulty>/s<seed>-<config hash>``, :func:`darom.experiments.runs.run_dir_for`), so a run
with the same config has the same name on any machine. An entry also holds its whole ``key``
(:func:`chunk_key`: that identity's hash, the data files' hashes, the code fingerprint, the library
versions, :mod:`darom.experiments.keys`) and the ``commit`` it was played at; it stands in for a chunk
only while that key is today's (:func:`lookup` names what differs otherwise; ``--accept-archived`` uses it
anyway, and the tables say so). An entry also keeps what playing it took (``compute``: wall and CPU
seconds, host; :mod:`darom.experiments.compute`).

Entries made before complete keys (format 2: no ``key``, an env config of the preset's keys only, runs
by their old names, :func:`legacy_identity`, :func:`legacy_run_name`) are never re-stamped: they are
refused by default ("archived before complete keys") and found only for ``--accept-archived``.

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
    """What decides the episodes of an evaluation chunk (a grid chunk task's ``job``), as its config: the
    rest of its key (data, code, versions) is :func:`chunk_key`'s.

    :param job: ``method``, ``difficulty``, ``profile``, ``env_config`` (resolved), ``run``, ``eval_seed``, ``a``, ``b``,
        ``episode_seeds`` (the environment seeds it plays: a chunk of the tables' common random numbers,
        :func:`darom.experiments.episodes.table_episode_seeds`, is never one of an older protocol's);
        a learned chunk's ``selection_rule`` (default :func:`darom.experiments.played.table_rule`), the rule
        that picks the kept checkpoint of its run it plays (:mod:`darom.experiments.played`)
    :param out: the grid's run folder (a learned method's ``run`` lies under it)
    """
    from darom.experiments.evaluation import controller_settings
    from darom.experiments.keys import keyed_config

    run = _run_name(job["run"], out) if job.get("run") else None
    ident = {"method": job["method"], "difficulty": job["difficulty"], "profile": job["profile"],
             "env_config": job["env_config"] or {}, "run": run or None, "eval_seed": int(job["eval_seed"]),
             "a": int(job["a"]), "b": int(job["b"]), "episode_seeds": [int(e) for e in job["episode_seeds"]],
             "settings": controller_settings(job["method"]), "format": EVALUATION_FORMAT}
    if run:  # a learned chunk: the rule that picks which kept checkpoint of its run it plays
        from darom.experiments.played import table_rule

        ident["selection_rule"] = job.get("selection_rule") or table_rule()
    return keyed_config(ident)


def legacy_identity(job: dict[str, Any]) -> dict[str, Any] | None:
    """A chunk's identity as an archive made before complete keys (format 2) named it: the preset's env
    keys only (``job["env_override"]``) and the run by its old folder (``job["legacy_run"]``); ``None``
    when the job does not say them."""
    if "env_override" not in job or (job.get("run") and not job.get("legacy_run")):
        return None
    return {"method": job["method"], "difficulty": job["difficulty"], "profile": job["profile"],
            "env_config": job["env_override"] or {}, "run": job.get("legacy_run"), "eval_seed": int(job["eval_seed"]),
            "a": int(job["a"]), "b": int(job["b"]), "format": 2}


def legacy_run_name(config: dict[str, Any], preset: dict[str, Any]) -> str:
    """A run's folder (``<method>/<difficulty>/s<seed>-<hash>``) as it was named before complete keys: its
    config held the preset's ``env`` / ``train_env`` keys only and no ``safety``.

    :param config: the run's resolved config (:func:`darom.experiments.runs.resolve_config`)
    :param preset: the preset it was resolved from (:func:`darom.experiments.presets.resolve_preset`)
    """
    old = {k: v for k, v in config.items() if k != "safety"}
    old.update(env=preset.get("env") or {}, train_env=preset.get("train_env") or {})
    return f"{config['method']['name']}/{config['difficulty']}/s{config['seed']}-{config_hash(old)}"


def chunk_key(ident: dict[str, Any]) -> dict[str, Any]:
    """A chunk's whole key (:func:`darom.experiments.keys.make_key` of its :func:`identity`)."""
    from darom.agents.methods import get_method
    from darom.experiments.keys import make_key

    return make_key(ident, "eval", get_method(ident["method"]).learned, env=ident["env_config"])


def lookup(job: dict[str, Any], out: str | os.PathLike, archive: str | os.PathLike
           ) -> tuple[dict[str, Any] | None, str | None]:
    """(the archive's entry for a chunk, what differs between its key and today's); ``(None, None)``
    when the archive holds none. An entry under today's identity with another key, one made before
    complete keys (:func:`legacy_identity`), or failing both the newest entry of the same episodes and
    run under another config is returned with its difference (it stands in only with ``--accept-archived``)."""
    from darom.experiments.keys import differs

    ident = identity(job, out)
    key = chunk_key(ident)
    saved = _read_entry(entry_path(archive, ident))
    if saved is not None:
        return saved, differs(saved.get("key"), key, saved["identity"].get("format"))
    old = legacy_identity(job)
    saved = _read_entry(entry_path(archive, old)) if old is not None else None
    if saved is not None:
        return saved, differs(None, key, 2)
    profile = ident["profile"] if isinstance(ident["profile"], str) else "custom"
    prefix = (f"{ident['method']}_{ident['difficulty']}_{profile}_s{ident['eval_seed']}_"
              f"{ident['a']:05d}-{ident['b']:05d}_")
    same_run = (ident["run"] or "").rpartition("-")[0]
    for path in sorted(Path(archive).glob(prefix + "*.json"), key=lambda p: p.stat().st_mtime, reverse=True):
        other = _read_entry(path)
        if other is None or "key" not in other or (other["identity"].get("run") or "").rpartition("-")[0] != same_run:
            continue
        return other, differs(other["key"], key, other["identity"].get("format"), other["identity"], ident)
    return None, None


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
    """Copy a played chunk (``job["path"]``) into the archive with its key, commit and machine kind
    (:func:`darom.experiments.keys.machine`: the chunk was played here); returns the entry,
    or ``None`` when the chunk has not been played (or was restored from an entry of another key: it is
    never archived again). An entry with today's key is left as it is; one of another key is replaced."""
    from darom.experiments.keys import git_commit, machine

    episodes = read_chunk(job["path"])  # a damaged chunk is set aside (and played again), never archived
    if episodes is None or job.get("accepted"):
        return None
    ident = identity(job, out)
    key = chunk_key(ident)
    dst = entry_path(archive, ident)
    saved = _read_entry(dst)  # missing, or damaged and set aside
    if saved is None or saved.get("key") != key:
        from darom.artifacts import has_keys, read_json
        from darom.experiments.compute import chunk_compute_path

        spent = read_json(chunk_compute_path(job["path"]), fix=None, check=has_keys("wall_s", "cpu_s"))
        override = job.get("env_override")  # the preset's env keys: archive verify resolves them with its own code
        atomic_write_json(dst, {"identity": ident, "key": key, "commit": git_commit(), "machine": machine(),
                                "episodes": episodes,
                                **({"env_override": override} if override is not None else {}),
                                **({"compute": spent} if spent else {})})
    return dst


def _read_entry(path: Path) -> dict[str, Any] | None:
    """An archive entry, or ``None`` when it is missing or damaged (then moved aside with a warning)."""
    from darom.artifacts import has_keys, read_json

    def check(value: Any) -> str | None:
        problem = has_keys("identity", "episodes")(value)
        return problem or (None if isinstance(value["episodes"], list) else "its episodes are not a list")
    return read_json(path, fix=None, check=check)


def archived_chunk(job: dict[str, Any], out: str | os.PathLike, archive: str | os.PathLike,
                   accept: bool = False) -> bool:
    """Whether the archive holds a chunk under today's key (or, with ``accept``, under any key); it only
    reads (a torn entry is set aside, as on restore)."""
    saved, difference = lookup(job, out, archive)
    return saved is not None and (difference is None or accept)


def restore(job: dict[str, Any], out: str | os.PathLike, archive: str | os.PathLike, accept: bool = False) -> bool:
    """Write a chunk's file (``job["path"]``) from the archive when the archive holds it under today's key
    (with ``accept``: under any key, :func:`lookup`).

    A torn archive file is moved aside with a warning (the chunk is then played where its run is).

    :return: whether the chunk's file now exists (it may have existed before)

    :raises DamagedArtifact: an archive file whose identity is not the chunk's (edited)
    """
    from darom.artifacts import DamagedArtifact, quote
    dst = Path(job["path"])
    if read_chunk(dst) is not None:
        return True
    saved, difference = lookup(job, out, archive)
    if saved is None or (difference is not None and not accept):
        return False
    ident = identity(job, out)
    if difference is None and saved["identity"] != ident:
        src = entry_path(archive, ident)
        raise DamagedArtifact(src, "it does not hold the chunk it is named after", f"rm {quote(src)}")
    atomic_write_text(dst, json.dumps(saved["episodes"]))
    return True


RUN_RECORD = ("config.json", "curves.csv", "evals.csv", "best_model.json", "compute.json", "extended_from.json",
              "done.json")
"""The files of a training run the archive keeps (``done.json`` last: an entry with it is complete)."""


def run_entry(archive: str | os.PathLike, run_dir: str | os.PathLike, out: str | os.PathLike) -> Path:
    """The archive folder of a training run's record: ``<archive>/runs/<method>/<difficulty>/s<seed>-<hash>``."""
    return Path(archive) / "runs" / _run_name(run_dir, out)


def store_run(run_dir: str | os.PathLike, out: str | os.PathLike, archive: str | os.PathLike,
              rule: str | None = None) -> Path | None:
    """Copy a finished run's record (:data:`RUN_RECORD`, its ``done.json`` with the run's key and commit)
    and its played policy (``policy/``: the kept checkpoint the selection rule picks, the run's ``policy/``
    re-selected to it first, :func:`darom.experiments.played.reselect`) into the archive; returns the entry,
    or ``None`` when the run has not finished. A run trained before policies were kept gets its ``policy/``
    from its model zip first (:func:`darom.experiments.sac_run.ship_policy`). An entry already there under
    the same key is left as it is, but for a policy it lacks or one of another step than the pick
    (written again); one of another key is replaced.

    :param rule: the selection rule (default :func:`darom.experiments.played.table_rule`)
    """
    from darom.experiments.played import reselect
    from darom.experiments.runs import is_done, read_done

    run_dir = Path(run_dir)
    if not is_done(run_dir):
        return None
    dst = run_entry(archive, run_dir, out)
    complete = archived_run(dst) is not None and \
        (read_done(dst) or {}).get("key") == (read_done(run_dir) or {}).get("key")
    picked = reselect(run_dir, rule)  # the run's policy/ is the rule's pick (None: it keeps no such checkpoint)
    if not complete or find_policy(dst) is None or (picked is not None and _steps(dst) != _steps(picked)):
        policy = picked or find_policy(run_dir)
        if policy is None and ((run_dir / "best_model.zip").exists() or (run_dir / "model.zip").exists()):
            from darom.experiments.sac_run import ship_policy

            policy = ship_policy(run_dir)  # a run trained before policies were kept: from its model zip
        if policy is not None:
            write_folder(dst / "policy", {f.name: functools.partial(shutil.copyfile, f)
                                          for f in (policy / WEIGHTS_FILE, policy / SPEC_FILE)})
    if not complete:  # missing, torn (no done.json) or of another key: written again, done.json last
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


def _steps(folder: Path) -> Any:
    """The ``env_steps`` of the policy of a folder (``None``: it has none)."""
    from darom.agents.policy_file import read_spec

    return read_spec(folder).get("env_steps") if find_policy(folder) is not None else None


def archived_record(archive: str | os.PathLike, config: dict[str, Any], out: str | os.PathLike,
                    preset: dict[str, Any] | None = None) -> tuple[Path | None, str | None]:
    """(the archive's record of a run, what differs between its key and today's): the record under the
    run's own folder; else one made before complete keys (:func:`legacy_run_name`, with ``preset``); else
    the newest of the same method, difficulty and seed under another config. ``(None, None)``: none.

    :param config: the run's resolved config
    :param out: the grid's run folder
    :param preset: the resolved preset the config came from (to find a record made before complete keys)
    """
    from darom.experiments.keys import differs
    from darom.experiments.runs import read_done, run_dir_for, run_key, sibling_difference, stale

    entry = archived_run(run_entry(archive, run_dir_for(config, out), out))
    if entry is not None:
        return entry, stale(entry, config)
    if preset is not None:
        old = archived_run(Path(archive) / "runs" / legacy_run_name(config, preset))
        if old is not None:
            return old, differs((read_done(old) or {}).get("key"), run_key(config), 1)
    difference = sibling_difference(config, Path(archive) / "runs")
    return (None, difference) if difference else (None, None)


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

    from darom.experiments.keys import accepting
    from darom.experiments.presets import resolve_preset
    from darom.experiments.runs import stale_line

    resolved = resolve_preset(preset, overrides)
    config = resolve_config(method, difficulty, seed, resolved, timesteps)
    run_dir = run_dir_for(config, out)
    if not is_done(run_dir) and archive is not None:
        entry, difference = archived_record(archive, config, out, resolved)
        if entry is not None and (difference is None or accepting(None)):
            print(f"{run_dir} is not on this machine: its record from the archive ({entry}; curves, evaluations "
                  f"and its played policy when shipped, no SB3 model"
                  f"{'; ' + difference + ', used with --accept-archived' if difference else ''}"
                  f"). Without an archive it is trained here.")
            return entry
        if difference is not None:
            print(stale_line(run_dir, config, f"archived record refused, {difference}", "training"))
    return train(method, difficulty, seed, timesteps, resolved, out)
