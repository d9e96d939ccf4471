"""One writer per run folder: a training run directory or an evaluation folder is written by one
process at a time, also when several drivers share a run folder (a cluster's network file system,
or ``./run_all.sh`` started twice on a laptop).

:func:`writer` holds ``<folder>/.darom.lock`` (:class:`filelock.FileLock`: ``flock``, which Linux
maps to POSIX byte-range locks on NFS, with filelock's own fallback where a file system has no
locks) for the whole write, and names its holder in ``<folder>/.darom.lock.json`` (pid, host,
start, command). A second writer either waits (``python -m darom train`` / ``evaluate``, with one
``waiting:`` line naming the holder), or gets :class:`Busy` (the grid marks the run "running
elsewhere" and comes back to it). The kernel releases the lock of a killed process (on NFS, when
its lease ends); the next writer then finds the holder file it left, takes the folder over and
says so with one ``warning:`` line.
"""
from __future__ import annotations

import contextlib
import json
import os
import socket
import sys
import time
from pathlib import Path
from typing import Any, Iterator

LOCK_NAME = ".darom.lock"
HOLDER_NAME = ".darom.lock.json"
LOCK_FILES = (LOCK_NAME, HOLDER_NAME)  # never copied, linked or cleared with a folder's files


class Busy(RuntimeError):
    """The folder is being written by another process.

    :param folder: the folder
    :param holder: its holder's record (:func:`holder`), ``None`` when unknown
    """

    def __init__(self, folder: str | os.PathLike, holder: dict[str, Any] | None) -> None:
        self.folder, self.holder = Path(folder), holder
        super().__init__(f"{folder} is being written by {describe(holder)}")

    def __reduce__(self) -> tuple[Any, ...]:
        return Busy, (self.folder, self.holder)


def describe(holder: dict[str, Any] | None) -> str:
    """``pid 123 on host h (since 10:02:03: python -m darom train ...)``, or ``another process``."""
    if not isinstance(holder, dict) or "pid" not in holder:
        return "another process"
    since = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(holder.get("started", 0)))
    command = f": {holder['command']}" if holder.get("command") else ""
    return f"pid {holder['pid']} on host {holder.get('host', '?')} (since {since}{command})"


def holder(folder: str | os.PathLike) -> dict[str, Any] | None:
    """The record of the folder's writer (it may be one that was killed), or ``None``."""
    try:
        value = json.loads((Path(folder) / HOLDER_NAME).read_text())
    except (OSError, ValueError):
        return None
    return value if isinstance(value, dict) else None


def _await_holder(folder: Path, seconds: float = 2.0) -> dict[str, Any] | None:
    """The holder record of a folder whose lock was just found taken: a writer writes it right after
    it takes the lock, so a waiter that came in between reads it a moment later (``None`` if it never
    comes, e.g. a writer of an older version)."""
    deadline = time.time() + seconds
    while True:
        record = holder(folder)
        if record is not None or time.time() >= deadline:
            return record
        time.sleep(0.05)


def _lock(folder: Path) -> Any:
    from filelock import FileLock

    return FileLock(str(folder / LOCK_NAME))


def busy(folder: str | os.PathLike) -> dict[str, Any] | None:
    """Whether another process writes the folder now: its holder record (``{}`` when unknown), else ``None``."""
    from filelock import Timeout

    folder = Path(folder)
    if not (folder / LOCK_NAME).exists():
        return None
    lock = _lock(folder)
    try:
        lock.acquire(timeout=0)
    except Timeout:
        return holder(folder) or {}
    lock.release()
    return None


@contextlib.contextmanager
def writer(folder: str | os.PathLike, wait: bool = True) -> Iterator[None]:
    """Be the folder's only writer for the duration (the folder is created).

    :param folder: a training run directory or an evaluation folder
    :param wait: wait for another writer to finish (one ``waiting:`` line on stderr), else raise :class:`Busy`
    :raises Busy: another process writes the folder and ``wait`` is false
    """
    from filelock import Timeout

    from darom.artifacts import warn
    from darom.utils import atomic_write_json

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    lock = _lock(folder)
    try:
        lock.acquire(timeout=0)
    except Timeout:
        if not wait:
            raise Busy(folder, holder(folder)) from None
        print(f"waiting: {folder} is being written by {describe(_await_holder(folder))}; "
              f"this process goes on when that one ends", file=sys.stderr, flush=True)
        lock.acquire()
    try:
        left = holder(folder)
        if left is not None:
            warn(f"taking over {folder}: its last writer, {describe(left)}, ended without finishing "
                 f"(killed?); its complete files are kept")
        atomic_write_json(folder / HOLDER_NAME, {"pid": os.getpid(), "host": socket.gethostname(),
                                                 "started": time.time(), "command": " ".join(sys.argv)[:300]})
        try:
            yield
        finally:
            (folder / HOLDER_NAME).unlink(missing_ok=True)
    finally:
        lock.release()
