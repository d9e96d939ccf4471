"""Checks of user input that raise one clear ``ValueError`` naming the value and what is allowed.

Every command validates its whole resolved input with these before it writes
anything (see :func:`darom.experiments.presets.check_run_config`,
:func:`darom.scenario.config.merge_config`), so a bad value never leaves a
half-made run directory behind.
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np


def check_number(name: str, value: Any, *, integer: bool = False, low: float | None = None,
                 high: float | None = None, low_open: bool = False, high_open: bool = False) -> float | int:
    """Return ``value`` as an int or float after checking its type, finiteness and range.

    :param name: how the message names the value (e.g. ``"sac.batch_size"``)
    :param value: the value; ``bool`` and strings are never numbers
    :param integer: require an integer (a float such as ``2.0`` is refused too)
    :param low: lower bound (inclusive unless ``low_open``)
    :param high: upper bound (inclusive unless ``high_open``)
    """
    kind = "an integer" if integer else "a number"
    ok_types = (int, np.integer) if integer else (int, float, np.integer, np.floating)
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, ok_types):
        raise ValueError(f"{name} must be {kind}{_range_text(low, high, low_open, high_open)}, "
                         f"got {type(value).__name__} {value!r}")
    if not math.isfinite(float(value)):
        raise ValueError(f"{name} must be a finite number{_range_text(low, high, low_open, high_open)}, "
                         f"got {value!r}")
    x = float(value)
    if (low is not None and (x < low or (low_open and x == low))) or \
            (high is not None and (x > high or (high_open and x == high))):
        raise ValueError(f"{name} must be {kind}{_range_text(low, high, low_open, high_open)}, got {value!r}")
    return int(value) if integer else float(value)


def _range_text(low: float | None, high: float | None, low_open: bool, high_open: bool) -> str:
    if low is None and high is None:
        return ""
    if high is None:
        return f" {'>' if low_open else '>='} {low:g}"
    if low is None:
        return f" {'<' if high_open else '<='} {high:g}"
    return f" in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"


def check_bool(name: str, value: Any) -> bool:
    """Return ``value`` if it is a bool, else raise ``ValueError``."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be true or false, got {type(value).__name__} {value!r}")
    return bool(value)


def check_choice(name: str, value: Any, allowed: Sequence[Any]) -> Any:
    """Return ``value`` if it is one of ``allowed``, else raise ``ValueError`` listing them."""
    if isinstance(value, (list, dict)) or value not in allowed:
        raise ValueError(f"unknown {name} {value!r}; allowed: {', '.join(map(str, allowed))}")
    return value


def check_output_dir(path: str | os.PathLike, what: str = "output folder") -> Path:
    """Check, without creating anything, that ``path`` is or can become a writable folder.

    The path must be a folder, or not exist below a writable folder (its nearest
    existing ancestor). ``/dev/null/x``, a path under a file, or a read-only
    parent all raise ``ValueError``.

    :param path: the folder
    :param what: how the message names it (e.g. ``"--out"``)
    """
    if not isinstance(path, (str, os.PathLike)) or not os.fspath(path):
        raise ValueError(f"{what} must be a folder path, got {path!r}")
    p = Path(os.path.abspath(os.fspath(path)))
    if p.exists() and not p.is_dir():
        raise ValueError(f"{what} {os.fspath(path)!r} exists and is not a folder")
    ancestor = p
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise ValueError(f"{what} {os.fspath(path)!r} cannot be created: {str(ancestor)!r} is not a folder")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise ValueError(f"{what} {os.fspath(path)!r} is not writable ({str(ancestor)!r} is read-only)")
    return p
