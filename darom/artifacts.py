"""Cached artifacts are checked when read: a damaged one is named, or rebuilt, never used.

Atomic writes (:func:`darom.utils.atomic_write`) make torn files rare, but a full disk, a network
file system, a copy interrupted by the user or an old package version still make them. Every read
of a cached file goes through one of the readers here, with one of two outcomes for a damaged file:

- ``fix="<command>"``: :class:`DamagedArtifact`, one line (``python -m darom`` prints it as its
  ``error:`` line) naming the file, what is wrong with it and the command that fixes it;
- ``fix=None`` (what can be rebuilt from its inputs: a summary from its episodes, an evaluation
  chunk, a warm state): the file is moved aside (:func:`set_aside`, ``<name>.damaged-<time>``) with a
  ``warning:`` line on stderr, and the reader returns ``None``, as for a missing file, so the
  caller rebuilds it.

A missing file is not damage: the readers return ``None`` for it.
"""
from __future__ import annotations

import json
import os
import pickle
import shlex
import sys
import time
import zipfile
from pathlib import Path
from typing import Any, Callable, TypeVar

T = TypeVar("T")
Check = Callable[[Any], "str | None"]  # a problem of a decoded value, or None when it is fine


class DamagedArtifact(ValueError):
    """A cached file that cannot be used.

    :param path: the file
    :param problem: what is wrong with it
    :param fix: the command that fixes it
    """

    def __init__(self, path: str | os.PathLike, problem: str, fix: str) -> None:
        self.path, self.problem, self.fix = Path(path), problem, fix
        super().__init__(f"{path} is damaged ({problem}); to fix it: {fix}")

    def __reduce__(self) -> tuple[Any, ...]:  # crosses process pools and Ray intact
        return DamagedArtifact, (self.path, self.problem, self.fix)


def quote(path: str | os.PathLike) -> str:
    """A path as a shell word (for the fix commands)."""
    return shlex.quote(str(path))


def rerun_fix(run_dir: str | os.PathLike) -> str:
    """The fix of a damaged file of a training run: delete the run and train it again."""
    return f"rm -r {quote(run_dir)}, then run the same python -m darom train (or grid) command again"


def warn(message: str) -> None:
    """One ``warning:`` line on stderr."""
    print(f"warning: {message}", file=sys.stderr, flush=True)


def set_aside(path: str | os.PathLike, problem: str) -> Path | None:
    """Move a damaged file out of the way (``<name>.damaged-<time>-<pid>`` beside it) with a warning,
    so that it is rebuilt; returns where it went (``None`` when another process moved it first)."""
    path = Path(path)
    aside = path.with_name(f"{path.name}.damaged-{time.strftime('%Y%m%dT%H%M%S')}-{os.getpid()}")
    try:
        os.replace(path, aside)
    except FileNotFoundError:
        return None
    warn(f"{path} is damaged ({problem}); moved aside to {aside.name}, it is rebuilt")
    return aside


def _damaged(path: Path, problem: str, fix: str | None) -> None:
    """Raise :class:`DamagedArtifact` (``fix`` given) or set the file aside (``fix`` None)."""
    if fix is not None:
        raise DamagedArtifact(path, problem, fix)
    set_aside(path, problem)


def json_problem(raw: bytes) -> tuple[Any, str | None]:
    """(the decoded value, None), or (None, what is wrong) for bytes that should hold JSON."""
    if not raw.strip():
        return None, f"empty ({len(raw)} bytes)"
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        return None, f"not UTF-8 text (byte {exc.start})"
    try:
        return json.loads(text), None
    except json.JSONDecodeError as exc:  # this package writes JSON objects and lists: they end with } or ]
        how = f"cut off after {len(raw)} bytes" if not text.rstrip().endswith(("}", "]")) else "garbled"
        detail = exc.msg.removesuffix(" at").removesuffix(" starting").lower()  # "Unterminated string starting at"
        return None, f"{how}: not valid JSON from line {exc.lineno} column {exc.colno} on ({detail})"


def read_json(path: str | os.PathLike, fix: str | None, check: Check | None = None) -> Any | None:
    """The JSON value in ``path``, checked; ``None`` when the file is missing.

    :param fix: the command that fixes a damaged file (:class:`DamagedArtifact`); ``None``: a
        damaged file is moved aside with a warning and ``None`` returned (the caller rebuilds it)
    :param check: returns what is wrong with the decoded value (e.g. a missing key), or ``None``
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        return None
    value, problem = json_problem(raw)
    if problem is None and check is not None:
        problem = check(value)
    if problem is not None:
        _damaged(path, problem, fix)
        return None
    return value


def has_keys(*keys: str, kind: type = dict) -> Check:
    """A check: the value is a ``kind`` (dict) holding ``keys``."""
    def check(value: Any) -> str | None:
        if not isinstance(value, kind):
            return f"holds a JSON {type(value).__name__}, not a {kind.__name__}"
        missing = [k for k in keys if k not in value]
        return f"lacks {', '.join(repr(k) for k in missing)}" if missing else None
    return check


def read_csv(path: str | os.PathLike, fix: str | None, columns: tuple[str, ...] = ()) -> Any | None:
    """A CSV written by this package (``DataFrame.to_csv``: it ends with a newline), as a DataFrame,
    checked: not cut off, parsable, holding ``columns``; ``None`` when the file is missing.

    :param fix: as :func:`read_json`
    """
    import pandas as pd

    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        return None
    problem = None
    if not raw.strip():
        problem = f"empty ({len(raw)} bytes)"
    elif not raw.endswith(b"\n"):
        problem = f"cut off: its last line of {len(raw)} bytes is incomplete"
    else:
        try:
            df = pd.read_csv(path)
        except (ValueError, UnicodeDecodeError) as exc:  # pandas' ParserError is a ValueError
            problem = f"not a readable CSV table ({' '.join(str(exc).split())})"
        else:
            missing = [c for c in columns if c not in df.columns]
            problem = f"lacks the column(s) {', '.join(missing)}" if missing else None
    if problem is not None:
        _damaged(path, problem, fix)
        return None
    return df


def zip_problem(path: str | os.PathLike) -> str | None:
    """What is wrong with a zip file (an SB3 model), or ``None``: it opens and every member's CRC holds."""
    try:
        with zipfile.ZipFile(path) as archive:
            bad = archive.testzip()
    except zipfile.BadZipFile:
        return f"not a zip file ({os.path.getsize(path)} bytes; cut off or overwritten)"
    except (OSError, EOFError, ValueError) as exc:  # zlib errors, a truncated member
        return f"a broken zip file ({exc})"
    return f"member {bad} of the zip file fails its CRC check" if bad else None


def load_checked(path: str | os.PathLike, load: Callable[[Path], T], fix: str, kind: str = "zip") -> T:
    """``load(path)`` of a model (``kind`` "zip") or a pickle (``kind`` "pickle", a replay buffer),
    after the file's own check; a failing file or load is a :class:`DamagedArtifact`.

    :param fix: the command that fixes a damaged file
    """
    path = Path(path)
    if not path.is_file():
        raise DamagedArtifact(path, "missing", fix)
    problem = zip_problem(path) if kind == "zip" else (None if path.stat().st_size else "empty (0 bytes)")
    if problem is None:
        try:
            return load(path)
        except (pickle.UnpicklingError, EOFError, zipfile.BadZipFile, ValueError, KeyError, AttributeError,
                TypeError, RuntimeError, OSError) as exc:
            if isinstance(exc, OSError) and exc.errno is not None:  # the disk, not the file
                raise
            problem = f"cannot be loaded: {type(exc).__name__}: {' '.join(str(exc).split())[:200]}"
    raise DamagedArtifact(path, problem, fix)
