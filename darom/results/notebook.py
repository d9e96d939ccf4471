"""Helpers the notebooks call: parameter validation and saving key numbers.

A notebook's ``parameters`` cell holds typed UPPER_CASE values; its next cell
calls :func:`validate` so that a wrong value (papermill ``-p JOBS two``, a
negative, a NaN, an unwritable folder, a misspelt ``-p JOSB 2``) stops the run
at once, before anything is written, with a message naming the parameter, the
value and what is allowed. :func:`save_numbers` writes the numbers the tests
check, atomically.
"""
from __future__ import annotations

import ast
import math
import os
import re
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from darom.utils import atomic_write_json
from darom.validation import check_output_dir

_PARAMETER_NAME = re.compile(r"[A-Z][A-Z0-9_]*")


class ParameterError(ValueError):
    """A notebook parameter has the wrong type or value."""


def validate(params: Mapping[str, Any], types: Mapping[str, type | tuple[type, ...]],
             choices: Mapping[str, Sequence[Any]] | None = None,
             positive: Sequence[str] = (), nonnegative: Sequence[str] = (), dirs: Sequence[str] = (),
             namespace: Mapping[str, Any] | None = None, files: Sequence[str] = (),
             optional_dirs: Sequence[str] = ()) -> dict[str, Any]:
    """Check notebook parameters; raise :class:`ParameterError` on the first bad one.

    :param params: name -> value (e.g. ``dict(PRESET=PRESET, JOBS=JOBS)``)
    :param types: name -> expected type(s); ``bool`` is not accepted for ``int``
    :param choices: name -> allowed values
    :param positive: names that must be > 0 (numbers)
    :param nonnegative: names that must be >= 0 (numbers)
    :param dirs: names of output folders: each must be, or be creatable as, a writable folder
    :param files: names of input files: each must be an existing file
    :param optional_dirs: like ``dirs``, where ``""`` means none (e.g. ``ARCHIVE_DIR``)
    :param namespace: the notebook's ``globals()``: an UPPER_CASE name assigned in the cells run so
        far (the parameters cell and papermill's injected one) that is not in ``types`` is an unknown
        parameter (a misspelt ``-p`` that papermill would only warn about)
    :return: the parameters, as a dict, for logging next to the run
    """
    if namespace is not None:
        unknown = sorted(set(assigned_parameters(namespace.get("_ih", ()))) - set(types))
        if unknown:
            raise ParameterError(f"unknown parameter {unknown[0]}; this notebook's parameters: {', '.join(types)}")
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
    for name, value in params.items():
        if isinstance(value, float) and not math.isfinite(value):
            raise ParameterError(f"parameter {name} must be finite, got {value!r}")
    for name in positive:
        if not params[name] > 0:
            raise ParameterError(f"parameter {name} must be positive, got {params[name]!r}")
    for name in nonnegative:
        if not params[name] >= 0:
            raise ParameterError(f"parameter {name} must be >= 0, got {params[name]!r}")
    for name in [*dirs, *(n for n in optional_dirs if params[n] != "")]:
        try:
            check_output_dir(params[name], f"parameter {name}")
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
    for name in files:
        if not os.path.isfile(params[name]):
            raise ParameterError(f"parameter {name}: {params[name]!r} is not a file")
    return dict(params)


def assigned_parameters(sources: Iterable[str]) -> list[str]:
    """UPPER_CASE names assigned at the top level of some cell sources (IPython's ``_ih``)."""
    names = []
    for source in sources:
        try:
            tree = ast.parse(source)
        except SyntaxError:
            continue
        for node in tree.body:
            targets = node.targets if isinstance(node, ast.Assign) else \
                [node.target] if isinstance(node, ast.AnnAssign) else []
            names += [t.id for t in targets if isinstance(t, ast.Name) and _PARAMETER_NAME.fullmatch(t.id)]
    return names


def _as_tuple(t: type | tuple[type, ...]) -> tuple[type, ...]:
    return t if isinstance(t, tuple) else (t,)


def preset_figures(preset: str, figures_dir: str) -> Path:
    """A notebook's figures folder: ``FIGURES_DIR``, or with ``""`` the preset's own
    (:func:`darom.results.folders.preset_folders`: ``figures/`` for the headline, ``figures/<preset>/``
    else); another preset's committed folder is refused (``PRESET = "quick"`` into ``figures/``).

    :raises ParameterError: ``FIGURES_DIR`` is another preset's folder
    """
    from darom.results.folders import check_own, preset_folders

    path = Path(figures_dir) if figures_dir else preset_folders(preset).figures
    try:
        check_own(preset, figures=path)
    except ValueError as exc:
        raise ParameterError(f"parameter FIGURES_DIR: {exc}") from None
    return path


def save_numbers(path: str | os.PathLike, numbers: Mapping[str, Any]) -> Path:
    """Atomically write a notebook's key numbers as JSON (what the tests read)."""
    return atomic_write_json(path, dict(numbers))
