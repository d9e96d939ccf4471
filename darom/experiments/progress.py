"""Progress of long training runs, readable from another process or node.

A training run inside a grid runs in a worker process (or a Ray task on
another machine), so it cannot draw a bar in the driver's terminal. Instead it
writes a small ``progress.json`` in its run directory (atomically, at most
every ``interval_s`` seconds): env steps, total, steps/s, ETA, episodes and
the success rate of its last 20 episodes. The grid's driver polls those files
in the shared run folder and prints one line per running run
(:func:`format_line`), so logs stay plain text.
"""
from __future__ import annotations

import json
import os
import socket
import time
from collections import deque
from pathlib import Path
from typing import Any

from darom.utils import atomic_write_json

PROGRESS_FILE = "progress.json"


class ProgressFile:
    """Writes a run's ``progress.json``.

    :param path: the file
    :param total: env steps of the whole run
    :param interval_s: least seconds between two writes
    """

    def __init__(self, path: str | os.PathLike, total: int, interval_s: float = 2.0) -> None:
        self.path, self.total, self.interval_s = Path(path), int(total), float(interval_s)
        self.start_steps: int | None = None
        self.start_time = time.time()
        self.last_write = 0.0
        self.successes: deque[float] = deque(maxlen=20)
        self.episodes = 0

    def update(self, steps: int, outcome: str | None = None, state: str = "running", force: bool = False) -> None:
        """Record env steps so far (and a finished episode's outcome); write when due."""
        if self.start_steps is None:  # the rate counts from the first step of (resumed) training
            self.start_steps, self.start_time = int(steps), time.time()
        if outcome is not None:
            self.episodes += 1
            self.successes.append(float(outcome == "success"))
        now = time.time()
        if not force and now - self.last_write < self.interval_s:
            return
        self.last_write = now
        rate = (int(steps) - self.start_steps) / max(now - self.start_time, 1e-9)
        atomic_write_json(self.path, {
            "state": state, "steps": int(steps), "total": self.total, "steps_per_s": rate,
            "eta_s": (self.total - int(steps)) / rate if rate > 0 else None, "episodes": self.episodes,
            "success_last20": 100 * sum(self.successes) / len(self.successes) if self.successes else None,
            "resumed_from": self.start_steps, "host": socket.gethostname(), "pid": os.getpid(), "updated": now})


def sb3_callback(path: str | os.PathLike, total: int, interval_s: float = 2.0) -> Any:
    """An SB3 callback that keeps ``path`` (a :class:`ProgressFile`) up to date."""
    from stable_baselines3.common.callbacks import BaseCallback

    class _Progress(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.file = ProgressFile(path, total, interval_s)

        def _on_training_start(self) -> None:
            self.file.update(self.num_timesteps, force=True)

        def _on_step(self) -> bool:
            done = bool(self.locals["dones"][0])
            self.file.update(self.num_timesteps, self.locals["infos"][0].get("outcome", "no_merge") if done else None)
            return True

        def _on_training_end(self) -> None:
            self.file.update(self.num_timesteps, state="finished", force=True)

    return _Progress()


def read_progress(path: str | os.PathLike) -> dict[str, Any] | None:
    """A ``progress.json`` as a dict, or ``None`` when there is none (or it is being replaced)."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None


def _duration(seconds: float | None) -> str:
    if seconds is None:
        return "?"
    s = int(seconds)
    if s >= 86400:
        return f"{s // 86400}d{s % 86400 // 3600:02d}h"
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


def format_line(name: str, p: dict[str, Any], width: int = 20) -> str:
    """One progress line: name, a text bar, steps, steps/s, ETA, last-20 success rate."""
    frac = min(1.0, p["steps"] / p["total"]) if p.get("total") else 0.0
    bar = "#" * int(round(frac * width))
    success = "-" if p.get("success_last20") is None else f"{p['success_last20']:.0f}%"
    return (f"{name:<34} [{bar:<{width}}] {p['steps']:>9,}/{p['total']:,} steps {p.get('steps_per_s', 0):7.1f}/s "
            f"ETA {_duration(p.get('eta_s')):>7} success(last 20) {success} @{p.get('host', '?')}")
