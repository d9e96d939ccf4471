"""The compute a training run took, kept with the run (``compute.json``) and summed per table.

Every sitting of a run's training (the first, each resume after an interruption, the sitting that
extends a shorter run) appends one entry: wall seconds, CPU seconds (this process and the children
it reaped: SUMO under the TraCI backend, env workers with ``n_envs`` > 1), the env steps it started
and ended at, and the host. A run reused from an equivalent one (:func:`darom.experiments.runs.equivalent_run`)
or extended from a shorter one carries that run's entries, so a run's entries cover its steps from 0.
A sitting killed with SIGKILL writes nothing; its steps then stay uncovered and the run's record says
``complete: False`` (the steps redone after the resume are counted once, in the resumed sitting).

``python -m darom compute --runs runs`` prints one row per finished run; ``--out`` writes the CSV.
:func:`interim_compute` sums the runs under complete keys (``keyed``, issue 34) per row and interim of the
sequential campaign (``python -m darom settle`` writes it as ``compute_interims.csv``).

Evaluations: the grid writes what playing a chunk of episodes took (wall and CPU seconds, host)
in a ``compute/`` folder beside the chunk (:func:`chunk_compute_path`), and ``grid --archive`` keeps it in the chunk's
archive entry (``compute``), so ``python -m darom compute --archive DIR`` sums it per table row
(method, difficulty, delay profile) across the machines that played them. A chunk archived
before this was recorded has none and is counted under ``episodes_unmeasured``.
"""
from __future__ import annotations

import os
import socket
import time
from pathlib import Path
from typing import Any, Iterable, Sequence

import pandas as pd

from darom.artifacts import has_keys, read_json, rerun_fix
from darom.utils import atomic_write_json

COMPUTE_FILE = "compute.json"
TRAINING_FILE = "compute_training.csv"  # the measured runs, in a figures folder (the campaign's estimates)


def cpu_seconds() -> float:
    """CPU seconds of this process and of its reaped children (user + system)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def read_sessions(run_dir: str | os.PathLike) -> list[dict[str, Any]]:
    """The recorded sittings of a run (``compute.json``'s ``sessions``; empty when it has none)."""
    data = read_json(Path(run_dir) / COMPUTE_FILE, fix=rerun_fix(Path(run_dir)), check=has_keys("sessions"))
    return list(data["sessions"]) if data else []


def stamp(wall_s: float, cpu_s: float) -> dict[str, Any]:
    """One measured piece of work: when it started, where, its wall and CPU seconds."""
    return {"started": time.strftime("%Y-%m-%dT%H:%M:%S", time.localtime(time.time() - wall_s)),
            "host": socket.gethostname(), "wall_s": round(wall_s, 1), "cpu_s": round(cpu_s, 1)}


def chunk_compute_path(chunk: str | os.PathLike) -> Path:
    """The file that says what playing an evaluation chunk took (:func:`stamp`): ``compute/<name>``
    in the chunk's folder (so that the folder's ``*.json`` stay the chunks)."""
    chunk = Path(chunk)
    return chunk.parent / "compute" / chunk.name


def evaluation_compute(archive: str | os.PathLike) -> pd.DataFrame:
    """The evaluation compute held in an archive (:mod:`darom.experiments.archive`), one row per (method,
    difficulty, delay profile): chunks, episodes, env steps played, wall and CPU seconds summed over
    the measured chunks, ``episodes_unmeasured`` (chunks archived without a record) and the hosts."""
    cols = ["method", "difficulty", "profile", "chunks", "episodes", "env_steps", "wall_s", "cpu_s",
            "episodes_unmeasured", "hosts"]
    rows = []
    for path in sorted(Path(archive).glob("*.json")):
        entry = read_json(path, fix=None, check=has_keys("identity", "episodes"))
        if entry is None:
            continue
        ident, episodes, spent = entry["identity"], entry["episodes"], entry.get("compute")
        rows.append({"method": ident["method"], "difficulty": ident["difficulty"],
                     "profile": ident["profile"] if isinstance(ident["profile"], str) else "custom",
                     "chunks": 1, "episodes": len(episodes),
                     "env_steps": sum(int(e.get("steps", 0)) for e in episodes),
                     "wall_s": spent["wall_s"] if spent else 0.0, "cpu_s": spent["cpu_s"] if spent else 0.0,
                     "episodes_unmeasured": 0 if spent else len(episodes), "hosts": spent["host"] if spent else ""})
    if not rows:
        return pd.DataFrame(columns=cols)
    df = pd.DataFrame(rows)
    out = df.groupby(["method", "difficulty", "profile"], sort=True).agg(
        chunks=("chunks", "sum"), episodes=("episodes", "sum"), env_steps=("env_steps", "sum"),
        wall_s=("wall_s", "sum"), cpu_s=("cpu_s", "sum"), episodes_unmeasured=("episodes_unmeasured", "sum"),
        hosts=("hosts", lambda h: ",".join(sorted({x for x in h if x})))).reset_index()
    return out[cols].round({"wall_s": 1, "cpu_s": 1})


def record_session(run_dir: str | os.PathLike, wall_s: float, cpu_s: float, steps_from: int, steps_to: int,
                   outcome: str) -> Path:
    """Append one sitting to ``compute.json`` (atomically: a hard-linked copy of a source run's file
    is replaced, never edited in place).

    :param wall_s: wall-clock seconds of the sitting
    :param cpu_s: CPU seconds of the sitting (:func:`cpu_seconds` difference)
    :param steps_from: env steps at the sitting's start (0, or the checkpoint it resumed from)
    :param steps_to: env steps it reached (its final step, or its last checkpoint when interrupted)
    :param outcome: ``"finished"``, ``"interrupted"`` or ``"failed"``
    """
    sessions = read_sessions(run_dir)
    sessions.append({**stamp(wall_s, cpu_s), "steps_from": int(steps_from), "steps_to": int(steps_to),
                     "outcome": outcome})
    return atomic_write_json(Path(run_dir) / COMPUTE_FILE, {"sessions": sessions})


def covered_steps(sessions: list[dict[str, Any]]) -> int:
    """Env steps from 0 that the sittings cover without a gap (a sitting that starts past the steps
    covered so far, after an unrecorded one, ends the cover)."""
    covered = 0
    for s in sorted(sessions, key=lambda s: (s["steps_from"], s["steps_to"])):
        if s["steps_from"] > covered:
            break
        covered = max(covered, s["steps_to"])
    return covered


def run_compute(run_dir: str | os.PathLike, num_timesteps: int) -> dict[str, Any]:
    """A run's summed compute: ``wall_s``, ``cpu_s``, ``sittings``, ``steps_per_wall_s`` and
    ``complete`` (its sittings cover steps 0 to ``num_timesteps``)."""
    sessions = read_sessions(run_dir)
    wall = sum(s["wall_s"] for s in sessions)
    cpu = sum(s["cpu_s"] for s in sessions)
    steps = sum(max(0, s["steps_to"] - s["steps_from"]) for s in sessions)
    return {"wall_s": round(wall, 1), "cpu_s": round(cpu, 1), "sittings": len(sessions),
            "steps_per_wall_s": round(steps / wall, 2) if wall > 0 else None,
            "complete": bool(sessions) and covered_steps(sessions) >= num_timesteps}


def compute_table(runs_dir: str | os.PathLike, road: str | None = None) -> pd.DataFrame:
    """One row per finished training run under ``runs_dir`` (``<method>/<difficulty>/s<seed>-<hash>``):
    method, difficulty, seed, road, preset, env steps, wall and CPU seconds, sittings, ``complete``.
    A run that reuses another (``reused_from``) is listed once, as the run it reuses. A run made before
    the ``road`` key drove the steady road.

    :param road: only runs on this road (``"paper"`` or ``"steady"``); None: all
    """
    rows, seen = [], set()
    for cfg_path in sorted(Path(runs_dir).glob("*/*/s*-*/config.json")):
        run = cfg_path.parent
        done = read_json(run / "done.json", fix=rerun_fix(run), check=has_keys())
        if done is None:
            continue
        source = Path(done.get("reused_from", run)).resolve()
        if source in seen:
            continue
        seen.add(source)
        config = read_json(cfg_path, fix=rerun_fix(run), check=has_keys("method", "difficulty", "seed"))
        run_road = (config.get("env") or {}).get("road", "steady")  # runs before the key: steady
        if road is not None and run_road != road:
            continue
        steps = int(done.get("num_timesteps", config.get("timesteps", 0)))
        rows.append({"method": config["method"]["name"], "difficulty": config["difficulty"],
                     "seed": config["seed"], "road": run_road, "preset": config.get("preset"),
                     "env_steps": steps, "run": str(run), **run_compute(run, steps), "keyed": "key" in done})
    return pd.DataFrame(rows, columns=TRAINING_COLUMNS)


def as_flag(column: pd.Series) -> pd.Series:
    """A CSV column of booleans (``True``/``False``, or 1/0 as read back) as a boolean Series."""
    return column.astype(str).str.lower().isin(("true", "1"))


TRAINING_COLUMNS = ["method", "difficulty", "seed", "road", "preset", "env_steps", "run", "wall_s", "cpu_s",
                    "sittings", "steps_per_wall_s", "complete", "keyed"]  # keyed: trained under complete keys


def training_compute(folders: Iterable[str | os.PathLike], road: str | None = None,
                     known: pd.DataFrame | None = None) -> pd.DataFrame:
    """:func:`compute_table` of several run folders (this machine's ``runs``, an archive's ``runs``), each
    run once: the first folder that holds ``<method>/<difficulty>/<name>`` gives its row.

    :param known: rows measured before (a committed ``compute_training.csv``): those of runs no folder holds
        any more (a fresh machine has only the archive's) are kept, after the others
    """
    tables = [compute_table(f, road=road) for f in folders if Path(f).is_dir()]
    tables += [known.reindex(columns=TRAINING_COLUMNS)] if known is not None else []
    if not tables:
        return pd.DataFrame(columns=TRAINING_COLUMNS)
    df = pd.concat([t for t in tables if len(t)] or tables[:1], ignore_index=True)
    name = df["run"].map(lambda r: "/".join(Path(r).parts[-3:]))
    return df[~name.duplicated()].reset_index(drop=True)


def interim_of(seed: int, interims: Sequence[int]) -> int | None:
    """The interim (1-based) whose seeds include ``seed``: seeds ``0..n_1-1`` are the first's, ``n_1..n_2-1``
    the second's; ``None`` past the last."""
    return next((i + 1 for i, n in enumerate(interims) if int(seed) < n), None)


def interim_compute(training: pd.DataFrame, preset: str, interims: Sequence[int],
                    difficulty: str = "hard") -> pd.DataFrame:
    """What each interim of the sequential campaign cost: the ``preset``'s runs of ``difficulty`` under
    complete keys (``keyed``), one row per (method, interim) with its runs, seeds, env steps, wall and CPU
    hours and how many runs are timed from step 0 (``complete``), then one ``all rows`` line per interim.

    :param training: :func:`compute_table` / :func:`training_compute` rows
    :param interims: the n of each look (:func:`darom.results.claims.preset_interims`)
    """
    cols = ["method", "interim", "n", "runs", "seeds", "env_steps", "wall_h", "cpu_h", "complete"]
    keyed = as_flag(training["keyed"]) if "keyed" in training else False
    df = training[keyed & (training["preset"] == preset) & (training["difficulty"] == difficulty)].copy()
    df["interim"] = [interim_of(s, interims) for s in df["seed"]]
    df = df.dropna(subset=["interim"])
    if df.empty:
        return pd.DataFrame(columns=cols)
    df["interim"] = df["interim"].astype(int)
    df["complete"] = as_flag(df["complete"]).astype(int)

    def summed(g: pd.DataFrame, method: str, interim: int) -> dict[str, Any]:
        seeds = sorted(int(s) for s in g["seed"])
        return {"method": method, "interim": interim, "n": interims[interim - 1], "runs": len(g),
                "seeds": " ".join(map(str, seeds)), "env_steps": int(g["env_steps"].sum()),
                "wall_h": round(float(g["wall_s"].sum()) / 3600, 2), "cpu_h": round(float(g["cpu_s"].sum()) / 3600, 2),
                "complete": int(g["complete"].sum())}

    rows = [summed(g, m, i) for (i, m), g in df.groupby(["interim", "method"], sort=True)]
    rows += [summed(g, "all rows", i) | {"seeds": ""} for i, g in df.groupby("interim", sort=True)]
    return pd.DataFrame(rows, columns=cols)


def write_compute(preset: str, runs: str | os.PathLike, archive: str | os.PathLike | None,
                  figures: str | os.PathLike, interims: Sequence[int]) -> dict[str, Path]:
    """The compute behind the tables, in ``figures``: ``compute_training.csv`` (every finished run of the
    preset's road in ``runs`` and in the archive's ``runs``, the estimates' source), ``compute_evaluation.csv``
    (the archive's chunks, per row) and ``compute_interims.csv`` (the campaign's runs per row and interim,
    :func:`interim_compute`, at the campaign's ``interims``). Runs the file lists that neither folder holds any more
    keep their rows."""
    from darom.experiments.presets import get_preset
    from darom.experiments.runs import write_csv

    road = (get_preset(preset).get("env") or {}).get("road", "paper")
    figures = Path(figures)
    out = {"training": figures / TRAINING_FILE, "interims": figures / "compute_interims.csv"}
    known = pd.read_csv(out["training"]) if out["training"].is_file() else None
    train = training_compute([runs] + ([Path(archive) / "runs"] if archive is not None else []), road, known)
    write_csv(train, out["training"])
    write_csv(interim_compute(train, preset, interims), out["interims"])
    if archive is not None and Path(archive).is_dir():
        out["evaluation"] = figures / "compute_evaluation.csv"
        write_csv(evaluation_compute(archive), out["evaluation"])
    return out
