"""One SUMO simulation per environment, on either backend: the part of
:class:`darom.scenario.env.OnRampMergeEnv` that starts, loads, steps and stops SUMO.

``libsumo`` runs SUMO in this process (fast; one simulation per process, so a second live libsumo
env raises ``RuntimeError``); ``traci`` runs it as a subprocess over a socket with its own
connection label (about 10x slower, any number per process); ``auto`` takes libsumo when this
process's is free, else TraCI. A SUMO that died between episodes is started afresh on the next load.
The env's ``__init__`` sets what this mixin reads: ``backend``, ``config``, ``net_file``,
``route_file``, ``_ls``, ``_sumo``, ``_closed``, ``_finalizer``, ``_flow_profile``.
"""
from __future__ import annotations

import contextlib
import io
import itertools
import os
import shutil
import subprocess
import weakref
from typing import Any, ClassVar

import numpy as np

from darom._sumo import require_libsumo, require_traci, sim_error_types, sumo_binary
from darom.spec import DT

SIM_ERRORS = sim_error_types()  # what a failing SUMO raises, on either backend
_LABELS = itertools.count()
# every load can save its state exactly (RNG streams included, full precision)
SAVE_STATE_OPTIONS = ("--save-state.rng", "true", "--save-state.precision", "17", "--precision", "17")


class SumoSession:
    """The SUMO process (or libsumo) of one environment: backends, start and load, steps, close."""

    _live: ClassVar[weakref.ref | None] = None  # the env holding this process's libsumo
    _live_pid: ClassVar[int] = -1

    @staticmethod
    def _libsumo_taken() -> bool:
        cls = SumoSession
        other = cls._live() if cls._live is not None else None
        return other is not None and cls._live_pid == os.getpid() and not other._closed

    def _choose_backend(self, backend: str) -> str:
        """``libsumo`` or ``traci`` for the config's ``backend`` (``auto``: libsumo when free)."""
        if backend != "auto":
            return backend
        return "traci" if self._libsumo_taken() else "libsumo"

    def _claim_libsumo(self) -> None:
        cls = SumoSession
        if self._libsumo_taken():
            raise RuntimeError(
                "another SumoSession is live in this process: libsumo runs one simulation per process. "
                "close() it first, use config backend='traci' (or 'auto') for a second simulation in this "
                "process, or run environments in worker processes (stable_baselines3 SubprocVecEnv)")
        cls._live, cls._live_pid = weakref.ref(self), os.getpid()

    def _start_traci(self, args: list[str]) -> Any:
        """Start SUMO as a subprocess and connect to it under a label of its own."""
        traci = require_traci()
        from sumolib.miscutils import getFreeSocketPort

        for _ in range(3):  # a port taken between choosing and binding it: try another
            port = getFreeSocketPort()
            proc = subprocess.Popen([sumo_binary("sumo"), *args, "--remote-port", str(port)],
                                    stdout=subprocess.DEVNULL)
            label = f"darom-{os.getpid()}-{next(_LABELS)}"
            try:
                with contextlib.redirect_stdout(io.StringIO()):  # traci prints each retry
                    traci.connect(port, numRetries=600, proc=proc, waitBetweenRetries=0.05, label=label)
            except SIM_ERRORS:
                _stop(proc)
                continue
            self._sumo.update(conn=traci.getConnection(label), process=proc)
            return self._sumo["conn"]
        raise RuntimeError("could not start SUMO over TraCI (three tries)")

    def _start_or_load(self, args: list[str]) -> Any:
        """Load the episode into the running SUMO, or start one (again, after a fault)."""
        sumo = self._sumo
        if sumo["started"] and not sumo.get("dead"):
            try:
                self._ls.load(args)
                return self._ls
            except SIM_ERRORS:  # SUMO died between episodes: start a fresh one below
                pass
        SumoSession._stop_sumo(sumo)
        if self.backend == "libsumo":
            if self._ls.simulation.isLoaded():  # left over by other code or an env that was never closed
                self._ls.close()
            self._ls.start([sumo_binary("sumo"), *args])
        else:
            self._ls = self._start_traci(args)
        sumo.update(started=True, dead=False)
        return self._ls

    @property
    def sumo_process(self) -> subprocess.Popen | None:
        """The SUMO subprocess of the TraCI backend (None with libsumo or before the first reset)."""
        return self._sumo["process"]

    @staticmethod
    def _stop_sumo(sumo: dict[str, Any]) -> None:
        """Close this env's simulation, whichever backend; never raises."""
        try:
            if sumo["backend"] == "libsumo":
                ls = require_libsumo()
                if sumo["started"] and ls.simulation.isLoaded():
                    ls.close()
            elif sumo["conn"] is not None:
                with contextlib.suppress(Exception):
                    sumo["conn"].close(wait=False)
                _stop(sumo["process"])
        except Exception:  # pragma: no cover - best effort at interpreter exit
            pass
        sumo.update(started=False, conn=None, process=None)

    @staticmethod
    def _release(tmpdir: str, sumo: dict[str, Any]) -> None:
        SumoSession._stop_sumo(sumo)
        shutil.rmtree(tmpdir, ignore_errors=True)

    def close(self) -> None:
        """Close SUMO and free this process's libsumo for another env (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._finalizer()
        if SumoSession._live is not None and SumoSession._live() is self:
            SumoSession._live = None

    def sumo_args(self, seed: int) -> list[str]:
        """SUMO command-line options (binary excluded) of an episode with SUMO seed ``seed``."""
        return [
            "--net-file", self.net_file, "--route-files", self.route_file,
            "--step-length", str(DT), "--seed", str(int(seed)),
            "--collision.check-junctions", "true", "--collision.action", self.config["collision_action"],
            "--time-to-teleport", "-1", "--no-step-log", "true", "--no-warnings", "true",
            "--duration-log.disable", "true", "--xml-validation", "never",
            *self.config["sumo_options"],
        ]

    def _apply_profiles(self, departed: tuple[str, ...], rng: np.random.Generator) -> None:
        """Sample (from ``rng``) and set the driver profile of every vehicle that departed this step."""
        ls = self._ls
        for vid in departed:
            profile = self._flow_profile.get(vid.split(".", 1)[0])
            if profile is None:
                continue
            tau, max_speed = profile.sample(rng)
            ls.vehicle.setTau(vid, tau)
            ls.vehicle.setMaxSpeed(vid, max_speed)
            if profile.speed_mode is not None:
                ls.vehicle.setSpeedMode(vid, profile.speed_mode)

    def _load(self, args: list[str]) -> None:
        """Load ``args`` into this env's SUMO (starting one if needed, either backend), then set the
        config's speed limit on every lane (not saved in a SUMO state)."""
        ls = self._start_or_load(args)
        if self.config["speed_limit"] is not None:
            for lane in ls.lane.getIDList():
                ls.lane.setMaxSpeed(lane, float(self.config["speed_limit"]))

    def _start_traffic(self, sumo_seed: int, state_file: str | None = None) -> None:
        """Load an empty road with SUMO seed ``sumo_seed``, or the saved state ``state_file``."""
        self.sumo_seed = int(sumo_seed)
        extra = ["--load-state", state_file] if state_file else []
        self._load([*self.sumo_args(self.sumo_seed), *SAVE_STATE_OPTIONS, *extra])

    def _traffic_step(self, rng: np.random.Generator | None = None) -> tuple[str, ...]:
        """One SUMO step; profiles of the departed vehicles from ``rng`` (default: the episode's)."""
        self._ls.simulationStep()
        departed = self._ls.simulation.getDepartedIDList()
        self._apply_profiles(departed, self.np_random if rng is None else rng)
        return departed


def _stop(proc: subprocess.Popen | None) -> None:
    """Kill a SUMO subprocess and reap it (no-op when None or already gone)."""
    if proc is not None and proc.poll() is None:
        proc.kill()
    if proc is not None:
        with contextlib.suppress(Exception):
            proc.wait(timeout=10)
