"""Complete keys: what decides a training run's or an evaluation chunk's result, hashed and compared.

A result is reused (a local run or chunk, an archived record or chunk) only when its whole *key*
matches the key the same work would have today (:func:`make_key`):

- ``config``: the hash of the fully resolved config, every default included (the run's config of
  :func:`darom.experiments.runs.resolve_config`: SAC settings, budget, the env's resolved
  ``default_config()`` for its road (reward constants, speed limit, observation radius, depart
  speed, ...), the safety controller's settings; a chunk's identity adds the MPC's settings),
  without the preset's name (:func:`keyed_config`) and the keys that change only speed or I/O
  (:data:`SPEED_ONLY_ENV`);
- ``data``: the sha256 of every data file the work reads (:func:`data_hashes`: the SUMO network
  files, ``data/ngsim_us101_demand.json``, a config's own ``data_file``);
- ``code``: the sha256 of each module that decides the result (:func:`code_fingerprint`);
- ``versions``: Stable-Baselines3, torch, gymnasium and SUMO (libsumo, eclipse-sumo).

Which modules decide a result (:data:`CORE_CODE`, :data:`TRAINING_CODE`, :data:`EVALUATION_CODE`,
:data:`SELECTION_CODE`):
the ground floor's constants (``spec.py``) and SUMO loader (``_sumo.py``), the delay layer, the
scenario (road, demand, drivers, warm states, reward, env), the agents (encoders, SAC trainers,
safety controller, MPC, policies), and of ``experiments/`` the modules that train (``sac_run``,
``training``), play (``episodes``) and score (``evaluation``, ``metrics``). A chunk of a learned
method also depends on its run's training code, and on which of the run's kept checkpoints it plays
(:data:`SELECTION_CODE`: ``selection``, the rules, and ``played``, which applies one).

Why the model-selection rule is an *evaluation's*, never a training run's: training keeps every
in-training evaluation (``evals.csv``) and that checkpoint's actor (``policies/step-<n>/``), and none of
what it learns depends on which checkpoint is played; the played one is chosen when a chunk is played
(:mod:`darom.experiments.played`), by the rule its identity names (``selection_rule``). Keyed in the
training run instead (the rule read by ``sac_run`` at training time, as it was), deciding the rule would
mark every finished run stale and retrain it (about 15 min a Hard run at laptop settings, ~95 runs of
the campaign) to arrive at the same weights; keyed here, it re-plays the chunks of the new pick only.
``best_model.zip`` (what SB3 users load) and a run's ``policy/`` as training left it follow the rule of
training time and feed no table. The others do not decide a number: ``results/``,
``cli/`` and ``bench/`` read finished results; ``progress``, ``locks``, ``executors``, ``workers``,
``artifacts``, ``utils`` and ``validation`` keep files, processes and checks; ``presets``,
``runs``, ``plan``, ``grid``, ``jobs``, ``archive`` and this module decide *which* work is done and
where it lives, and everything they decide about a result is in its resolved config, keyed above.

The run folder's name keeps the hash of its config (:func:`config_id`, preset name included, as
before), so a run whose code or data changed keeps its place and :func:`differs` can name the change
in one line; a run whose config changed lies in another folder, and its old sibling is compared.
"""
from __future__ import annotations

import functools
import hashlib
import subprocess
from importlib import metadata
from pathlib import Path
from typing import Any, Iterable, Mapping

from darom.utils import config_hash

ROOT = Path(__file__).resolve().parents[2]  # the checkout (or the site-packages folder above darom/)
PACKAGE = ROOT / "darom"
# env keys that change how fast (or where) a result is made, never the result: left out of every key
SPEED_ONLY_ENV: tuple[str, ...] = ("backend", "warm_state_cache", "warm_state_dir", "render_px_per_m",
                                   "render_lane_px")
CORE_CODE: tuple[str, ...] = ("darom/spec.py", "darom/_sumo.py", "darom/delay/*.py", "darom/scenario/*.py",
                              "darom/scenario/network/*.py", "darom/agents/*.py")
TRAINING_CODE: tuple[str, ...] = CORE_CODE + ("darom/experiments/sac_run.py", "darom/experiments/training.py",
                                              "darom/experiments/episodes.py")
EVALUATION_CODE: tuple[str, ...] = CORE_CODE + ("darom/experiments/episodes.py", "darom/experiments/evaluation.py",
                                                "darom/experiments/metrics.py")
# which kept checkpoint a learned chunk plays: decided at evaluation time, so in no training key
SELECTION_CODE: tuple[str, ...] = ("darom/experiments/selection.py", "darom/experiments/played.py")
_NOT_TRAINING = ("darom/agents/mpc.py", "darom/agents/mpc_config.py")  # only the MPC baseline runs them
DATA_FILES: tuple[str, ...] = ("darom/scenario/network/*.xml", "darom/data/ngsim_us101_demand.json")
PACKAGES: dict[str, tuple[str, ...]] = {"stable-baselines3": ("stable-baselines3",), "torch": ("torch",),
                                        "gymnasium": ("gymnasium",), "sumo": ("libsumo", "eclipse-sumo")}
LEGACY = ("archived before complete keys (format {format}): env config, data, code and versions not recorded")


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _files(patterns: Iterable[str], exclude: Iterable[str] = ()) -> list[Path]:
    skip = {PACKAGE.parent / e for e in exclude}
    found = {p for pattern in patterns for p in PACKAGE.parent.glob(pattern) if p.is_file()}
    return sorted(found - skip)


def _rel(path: Path) -> str:
    return path.relative_to(PACKAGE.parent).as_posix()


@functools.lru_cache(maxsize=None)
def _hashes(patterns: tuple[str, ...], exclude: tuple[str, ...] = ()) -> tuple[tuple[str, str], ...]:
    return tuple((_rel(p), _sha(p)) for p in _files(patterns, exclude))


def code_fingerprint(kind: str = "train", learned: bool = True) -> dict[str, str]:
    """module path -> sha256 of its source, for the modules that decide a result of this kind.

    :param kind: ``"train"`` (a training run) or ``"eval"`` (an evaluation chunk)
    :param learned: an evaluation chunk of a learned method (its run's training code counts too)
    """
    if kind == "train":
        return dict(_hashes(TRAINING_CODE, _NOT_TRAINING))
    out = dict(_hashes(EVALUATION_CODE))
    return {**out, **dict(_hashes(TRAINING_CODE + SELECTION_CODE, _NOT_TRAINING))} if learned else out


def data_hashes(env: Mapping[str, Any] | None = None) -> dict[str, str]:
    """data file -> sha256: the SUMO network files, the demand data and an env config's ``data_file``.

    :param env: a resolved env config (its ``data_file`` is hashed too when it is set)
    """
    out = dict(_hashes(DATA_FILES))
    extra = (env or {}).get("data_file")
    if extra:
        out[str(extra)] = _sha(Path(extra))
    return out


@functools.lru_cache(maxsize=None)
def versions() -> dict[str, str | None]:
    """The versions of the libraries a result depends on (``None``: not installed)."""
    out: dict[str, str | None] = {}
    for name, dists in PACKAGES.items():
        found = []
        for dist in dists:
            try:
                found.append(f"{dist} {metadata.version(dist)}" if len(dists) > 1 else metadata.version(dist))
            except metadata.PackageNotFoundError:
                continue
        out[name] = ", ".join(found) or None
    return out


@functools.lru_cache(maxsize=None)
def git_commit() -> str | None:
    """The checkout's commit (``None`` outside a git checkout), stored with each result so that a note
    can say where an archived one was made; never part of a key."""
    try:
        done = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short=12", "HEAD"], capture_output=True,
                              text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() or None if done.returncode == 0 else None


@functools.lru_cache(maxsize=None)
def machine() -> dict[str, str]:
    """The kind of machine a result was made on, stored with each archived chunk and never part of a key
    (docs/decisions.md section 12: a result from another CPU is a valid draw, but float kernels differ, so
    bit-level replay is promised only on the same kind): the CPU architecture, the SIMD capability
    torch's CPU kernels dispatch to (``torch.backends.cpu.get_cpu_capability()``) and the CPU model."""
    import platform

    import torch

    model, flags = "", ""
    try:  # two CPUs of one SIMD class may still round differently (BLAS picks its kernels by model and features)
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            info = {k.strip(): v.strip() for k, v in (line.split(":", 1) for line in f if ":" in line)}
        model = info.get("model name", "")
        flags = hashlib.sha256(" ".join(sorted(info.get("flags", "").split())).encode()).hexdigest()[:12]
    except (OSError, ValueError):
        pass
    return {"arch": platform.machine(), "torch_cpu_capability": str(torch.backends.cpu.get_cpu_capability()),
            "cpu_model": model or platform.processor() or "unknown", "cpu_flags": flags or "unknown"}


def keyed_config(config: Mapping[str, Any], drop: Iterable[str] = ("preset",)) -> dict[str, Any]:
    """``config`` as its key sees it: without ``drop`` (the preset's name) and :data:`SPEED_ONLY_ENV`."""
    out = {k: v for k, v in config.items() if k not in set(drop)}
    for name in ("env", "env_config", "train_env"):
        if isinstance(out.get(name), Mapping):
            out[name] = {k: v for k, v in out[name].items() if k not in SPEED_ONLY_ENV}
    return out


def config_id(config: Mapping[str, Any], length: int = 10) -> str:
    """The hash in a run folder's name: the resolved config, preset name included, speed-only keys not."""
    return config_hash(keyed_config(config, drop=()), length)


def make_key(config: Mapping[str, Any], kind: str = "train", learned: bool = True,
             env: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The whole key of a result (see the module docstring).

    :param config: a run's resolved config, or a chunk's identity
    :param kind: ``"train"`` or ``"eval"``
    :param learned: whether a chunk's method is learned (its run's training code counts)
    :param env: the resolved env config the work plays (default ``config["env"]``)
    """
    env = env if env is not None else config.get("env") or config.get("env_config")
    return {"config": config_hash(keyed_config(config), 16), "data": data_hashes(env),
            "code": code_fingerprint(kind, learned), "versions": versions()}


def _flat(value: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(value, Mapping):
        out: dict[str, Any] = {}
        for k, v in value.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out or {prefix[:-1]: {}}
    return {prefix[:-1]: value}


def config_changes(old: Mapping[str, Any], new: Mapping[str, Any], most: int = 3) -> str:
    """The dotted keys whose values differ between two configs, e.g. ``env.reward.step_cost (0.3 -> 0.4)``."""
    a, b = _flat(keyed_config(old)), _flat(keyed_config(new))
    names = sorted(k for k in set(a) | set(b) if a.get(k, "<none>") != b.get(k, "<none>"))
    shown = [f"{k} ({a.get(k, '<none>')!r} -> {b.get(k, '<none>')!r})" for k in names[:most]]
    return ", ".join(shown) + (f" and {len(names) - most} more" if len(names) > most else "")


def _changed(old: Mapping[str, Any], new: Mapping[str, Any]) -> list[str]:
    return sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))


def differs(stored: Mapping[str, Any] | None, key: Mapping[str, Any], fmt: Any = "?",
            old_config: Mapping[str, Any] | None = None, new_config: Mapping[str, Any] | None = None) -> str | None:
    """What differs between a stored key and today's, in a few words (``None``: they match).

    :param stored: the key a result was made under (``None``: one made before complete keys)
    :param key: today's key (:func:`make_key`)
    :param fmt: the stored result's format number, named for one without a key
    :param old_config: the stored result's config, to name the config keys that differ
    :param new_config: today's config
    """
    if not isinstance(stored, Mapping) or not all(k in stored for k in ("config", "data", "code", "versions")):
        return LEGACY.format(format=fmt)
    parts = []
    if stored["config"] != key["config"]:
        changes = config_changes(old_config, new_config) if old_config is not None and new_config is not None else ""
        parts.append(f"config differs in {changes}" if changes else "config differs")
    for name, what in (("data", "data differs in"), ("code", "code differs in")):
        changed = _changed(stored[name], key[name])
        if changed:
            parts.append(f"{what} {', '.join(changed[:4])}" + (f" and {len(changed) - 4} more" if len(changed) > 4
                                                               else ""))
    changed = _changed(stored["versions"], key["versions"])
    if changed:
        parts.append("versions differ: " + ", ".join(f"{k} {stored['versions'].get(k)} -> {key['versions'].get(k)}"
                                                       for k in changed))
    return "; ".join(parts) or None


def archived_note(commit: str | None, difference: str) -> str:
    """The note of a table fed by an archived result whose key differs (``--accept-archived``)."""
    return f"archived at {commit or 'an unknown commit'}, {difference}"


ACCEPT_ENV = "DAROM_ACCEPT_ARCHIVED"
"""Set to 1 by ``grid --accept-archived`` and ``run_all.sh --accept-archived``: the notebooks' own grid calls
then accept the same archived results (and their tables carry the same notes)."""


def accepting(flag: bool | None) -> bool:
    """Whether archived results of another key stand in: ``flag``, or (``None``) ``$DAROM_ACCEPT_ARCHIVED`` = 1."""
    import os

    return bool(flag) if flag is not None else os.environ.get(ACCEPT_ENV, "") == "1"
