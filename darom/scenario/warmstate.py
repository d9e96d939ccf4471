"""A small on-disk cache of warmed-up roads (SUMO saved states), so a steady-state reset is cheap.

Design (see docs/scenario.md, "The steady road"):

* It is built in a fresh Python process (:func:`build_in_subprocess`), see there why.
* A *warm state* is the road after ``warmup_s`` (+ j·``settle_state_every_s``, j = 0, 1, ..: one
  continuous run saves them all) seconds of traffic from empty, with no ego, for one (scenario, bucket b): SUMO runs with ``--seed`` :func:`bucket_sumo_seed` (b) and the driver profiles
  of the vehicles departing during the warm-up are drawn from :func:`bucket_rng` (b), so the state is a
  pure function of the scenario and b, whoever builds it.
* It is saved with ``simulation.saveState`` under ``--save-state.rng`` (SUMO's random streams too) and
  ``--save-state.precision 17`` (the default 2 decimals change the trajectories), and restored by
  loading SUMO with ``--load-state``: the restored road then equals the uninterrupted warm-up exactly
  at the restore instant and for about its first 5 s (tested; SUMO does not save the lane-change
  models' memory), and only statistically afterwards (tests/test_warmstate.py). tau and maxSpeed set through TraCI are part of the state; the
  speedMode is not, so :meth:`darom.scenario.env.OnRampMergeEnv._bring_to_warm_state` sets it again.
* The file name is a SHA-256 of everything that shapes the state (:func:`warm_key`): SUMO's version,
  the network file's bytes, the route file (demand, vTypes), the driver profiles per flow, the SUMO
  options, the speed limit, ``warmup_s`` and b. Writes are atomic (a temp file beside the target, then
  ``os.replace``), so several worker processes may build the same state at once: they write the same
  bytes and a reader never sees half a file.
"""
from __future__ import annotations

import hashlib
import importlib.metadata
import json
import os
import subprocess
import sys
import uuid
from pathlib import Path
from typing import Any, Callable

import numpy as np

from darom.spec import DT

_BUCKET_TAG = 0x5EED_D4  # mixes the bucket index into its own seed streams
CACHE_ENV_VAR = "DAROM_WARM_STATE_DIR"
WARM_STATE_FORMAT = 2  # part of every key: bump it when the way a warm state is built changes


def default_cache_dir() -> Path:
    """``$DAROM_WARM_STATE_DIR``, else ``$XDG_CACHE_HOME/darom/warm-states`` (``~/.cache`` by default)."""
    if os.environ.get(CACHE_ENV_VAR):
        return Path(os.environ[CACHE_ENV_VAR])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "darom" / "warm-states"


def bucket_sumo_seed(bucket: int) -> int:
    """SUMO ``--seed`` of warm-state bucket b (a fixed function of b)."""
    return int(np.random.default_rng([_BUCKET_TAG, int(bucket)]).integers(0, 2**31 - 1))


def bucket_rng(bucket: int) -> np.random.Generator:
    """The Generator that draws the driver profiles during bucket b's warm-up."""
    return np.random.default_rng([_BUCKET_TAG, int(bucket), 1])


def file_digest(path: str | os.PathLike) -> str:
    """SHA-256 of a file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def warm_key(**parts: Any) -> str:
    """Cache key: SHA-256 of the JSON of ``parts`` (key order does not matter).

    :param parts: everything that affects the warm state (see the module docstring)
    """
    blob = json.dumps({**parts, "format": WARM_STATE_FORMAT}, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:32]


def build_in_subprocess(difficulty: str, config: dict[str, Any], bucket: int, paths: list[str]) -> None:
    """Write bucket b's warm states to ``paths`` (number j at warmup_s + j·settle_state_every_s)
    from a fresh Python process (its own libsumo).

    libsumo keeps its random streams' draw counters across ``close``/``start`` in one process and
    the saved state records them, so a state built in a process that ran SUMO before would restore
    its streams elsewhere; a fresh process always writes the same state.
    """
    import darom

    job = json.dumps({"difficulty": difficulty, "config": config, "bucket": int(bucket),
                      "paths": [str(p) for p in paths]})
    root = str(Path(darom.__file__).resolve().parents[1])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([root, *filter(None, [os.environ.get("PYTHONPATH")])]))
    proc = subprocess.run([sys.executable, "-m", "darom.scenario.warm_build"], input=job, text=True,
                          capture_output=True, env=env, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"building warm state {bucket} failed: {proc.stderr.strip()[-2000:]}")


def build_states(cache: "WarmStateCache", targets: list[Path], build: Callable[[list[str]], None]) -> None:
    """Write several states of the cache at once: ``build(tmp_paths)`` fills temp files beside the
    targets, which are then renamed over them one by one (each atomic; a reader needs only its own).

    :param cache: the cache (its folder is created)
    :param targets: the final paths
    :param build: writes every state to the temp path at the same index
    """
    cache.directory.mkdir(parents=True, exist_ok=True)
    tag = f"{os.getpid()}.{uuid.uuid4().hex[:8]}"
    tmps = [t.parent / f".{t.stem}.{tag}.tmp.xml" for t in targets]  # SUMO picks the format by suffix
    try:
        build([str(t) for t in tmps])
        for tmp, target in zip(tmps, targets):
            os.chmod(tmp, 0o644)
            os.replace(tmp, target)
    finally:
        for tmp in tmps:
            if tmp.exists():
                tmp.unlink()


def state_problem(path: str | os.PathLike) -> str | None:
    """What is wrong with a saved SUMO state file (``None``: it is missing, or whole: an XML
    declaration first and the closing ``</snapshot>`` last)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(64)
            fh.seek(max(0, os.fstat(fh.fileno()).st_size - 64))
            tail = fh.read()
    except FileNotFoundError:
        return None
    if not head.lstrip().startswith(b"<?xml"):
        return f"not a SUMO saved state ({len(head)} bytes: no XML declaration at its start)"
    if not tail.rstrip().endswith(b"</snapshot>"):
        return "cut off: it does not end with </snapshot>"
    return None


class WarmStateCache:
    """Warm states on disk, one XML file per key.

    :param directory: the cache folder (created when first written)
    """

    def __init__(self, directory: str | os.PathLike) -> None:
        self.directory = Path(directory)

    def path(self, key: str) -> Path:
        """Where the state of ``key`` lives (it may not exist yet). A file there that is not a
        complete saved state (a torn copy) is moved aside with a warning first, so that it is
        built again (:func:`darom.artifacts.set_aside`), never loaded."""
        target = self.directory / f"warm-{key}.xml"
        problem = state_problem(target)
        if problem is not None:
            from darom.artifacts import set_aside

            set_aside(target, problem)
        return target

    def get(self, key: str, build: Callable[[str], None]) -> Path:
        """The state file of ``key``, calling ``build(tmp_path)`` to write it first if missing.

        :param key: from :func:`warm_key`
        :param build: writes the state (``simulation.saveState``) to the path it is given
        """
        target = self.path(key)
        if not target.is_file():
            build_states(self, [target], lambda tmps: build(tmps[0]))
        return target


_SUMO_VERSION = importlib.metadata.version("eclipse-sumo")  # part of every warm-state key


class WarmStates:
    """The warm-state part of :class:`darom.scenario.env.OnRampMergeEnv` (the steady road's
    ``warm_start = "restore"``): the keys of a bucket's saved states, building them (in a fresh
    process, :func:`build_in_subprocess`) and restoring one. It uses the env's SUMO session
    (``_start_traffic``, ``_traffic_step``, ``_ls``) and ``config``, ``difficulty``, ``net_file``,
    ``route_file``, ``_route_xml``, ``_flow_profile``, ``_tmpdir``, ``_warm_cache``."""

    def _state_every_steps(self) -> int:
        """Steps between the saved states of one bucket (``settle_state_every_s``)."""
        return max(1, int(round(self.config["settle_state_every_s"] / DT)))

    def warm_offsets(self) -> int:
        """How many states one bucket saves: t = warmup_s + j·settle_state_every_s, j = 0, 1, ..."""
        return int(round(self.config["settle_max_s"] / DT)) // self._state_every_steps() + 1

    def warm_state_key(self, bucket: int, offset: int = 0) -> str:
        """Cache key of bucket b's state number ``offset`` (see :mod:`darom.scenario.warmstate`)."""
        cfg = self.config
        profiles = {flow: [p.name, p.tau_s, p.max_speed_mps, p.speed_mode] for flow, p in self._flow_profile.items()}
        options = [a for a in self.sumo_args(0) if a not in (self.net_file, self.route_file)]
        return warm_key(sumo=_SUMO_VERSION, net=file_digest(self.net_file), route=self._route_xml,
                           profiles=profiles, options=options, speed_limit=cfg["speed_limit"],
                           warmup_s=float(cfg["warmup_s"]), bucket=int(bucket), step=DT,
                           offset_steps=int(offset) * self._state_every_steps())

    def _replay_warmup(self, bucket: int, save_to: list[str] | None = None) -> None:
        """Bucket b's warm-up from an empty road (what a saved warm state holds), one continuous run.

        :param save_to: paths of the states to save: number j at t = warmup_s + j·settle_state_every_s
        """
        self._start_traffic(bucket_sumo_seed(bucket))
        rng = bucket_rng(bucket)
        for _ in range(int(round(self.config["warmup_s"] / DT))):
            self._traffic_step(rng)
        for j, path in enumerate(save_to or []):
            if j:
                for _ in range(self._state_every_steps()):
                    self._traffic_step(rng)
            self._ls.simulation.saveState(path)

    def prepare_warm_states(self, buckets: int | None = None) -> int:
        """Build the missing warm states of the config's split's first ``buckets`` buckets (default: all;
        ``warm_start`` "restore" only); returns how many were built. Resets build on demand anyway:
        this moves the cost up front."""
        from darom.scenario.config import split_buckets

        split = split_buckets(self.config["warm_state_split"], self.config["warm_state_buckets"])
        n = len(split) if buckets is None else int(buckets)
        built = 0
        for b in range(split.start, split.start + n):
            if not self._warm_cache.path(self.warm_state_key(b, self.warm_offsets() - 1)).is_file():
                self._bring_to_warm_state(b, self.warm_offsets() - 1)
                built += 1
        return built

    def _bring_to_warm_state(self, bucket: int, offset: int = 0) -> None:
        """Bring SUMO to bucket b's road at t = warmup_s + offset·settle_state_every_s, always by loading
        a saved state: from the cache (a miss builds all of the bucket's states), or, with
        ``warm_state_cache`` off, built afresh into private files.
        States are built in a fresh Python process (:func:`darom.scenario.warmstate.build_in_subprocess`):
        libsumo's random-stream draw counters, which the state records, survive a restart inside
        one process, so only a fresh process writes the same state whoever builds it.
        Loading in both cases makes the episode the same whether the cache is on or off: SUMO's
        state omits the lane-change models' memory (SUMO issue #2380), so a restored road matches
        the uninterrupted warm-up exactly at the restore instant and for some seconds, then only
        statistically (tests/test_warmstate.py)."""
        offsets = range(self.warm_offsets())
        if self.config["warm_state_cache"]:
            cache = self._warm_cache
            paths = [cache.path(self.warm_state_key(bucket, j)) for j in offsets]
            if not paths[offset].is_file():
                build_states(cache, paths, lambda tmps: build_in_subprocess(
                    self.difficulty, self.config, bucket, tmps))
        else:
            paths = [os.path.join(self._tmpdir, f"warm-{j}.xml") for j in offsets]
            build_in_subprocess(self.difficulty, self.config, bucket, paths)
        self._start_traffic(bucket_sumo_seed(bucket), str(paths[offset]))
        ls = self._ls
        for vid in ls.vehicle.getIDList():  # tau and maxSpeed are in the state, speedMode is not
            profile = self._flow_profile.get(vid.split(".", 1)[0])
            if profile is not None and profile.speed_mode is not None:
                ls.vehicle.setSpeedMode(vid, profile.speed_mode)
