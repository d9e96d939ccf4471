"""Helpers the notebooks call: parameter validation and saving key numbers.

A notebook's ``parameters`` cell holds typed UPPER_CASE values; its next cell
calls :func:`validate` so that a wrong value (papermill ``-p JOBS two``) stops
the run at once with a message naming the parameter, the value and what is
allowed. :func:`save_numbers` writes the numbers the tests check, atomically.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Mapping, Sequence

from darom.utils import atomic_write_json


class ParameterError(ValueError):
    """A notebook parameter has the wrong type or value."""


def validate(params: Mapping[str, Any], types: Mapping[str, type | tuple[type, ...]],
             choices: Mapping[str, Sequence[Any]] | None = None,
             positive: Sequence[str] = ()) -> dict[str, Any]:
    """Check notebook parameters; raise :class:`ParameterError` on the first bad one.

    :param params: name -> value (e.g. ``dict(PRESET=PRESET, JOBS=JOBS)``)
    :param types: name -> expected type(s); ``bool`` is not accepted for ``int``
    :param choices: name -> allowed values
    :param positive: names that must be > 0 (numbers)
    :return: the parameters, as a dict, for logging next to the run
    """
    for name, expected in types.items():
        value = params[name]
        ok = isinstance(value, expected) and not (isinstance(value, bool) and bool not in _as_tuple(expected))
        if not ok:
            names = " or ".join(t.__name__ for t in _as_tuple(expected))
            raise ParameterError(f"parameter {name} must be {names}, got {type(value).__name__} {value!r}")
    for name, allowed in (choices or {}).items():
        if params[name] not in allowed:
            raise ParameterError(f"parameter {name}={params[name]!r} is not allowed; choose one of: "
                                 f"{', '.join(map(str, allowed))}")
    for name in positive:
        if not params[name] > 0:
            raise ParameterError(f"parameter {name} must be positive, got {params[name]!r}")
    return dict(params)


def _as_tuple(t: type | tuple[type, ...]) -> tuple[type, ...]:
    return t if isinstance(t, tuple) else (t,)


def save_numbers(path: str | os.PathLike, numbers: Mapping[str, Any]) -> Path:
    """Atomically write a notebook's key numbers as JSON (what the tests read)."""
    return atomic_write_json(path, dict(numbers))
