"""Locate SUMO and import libsumo, failing fast with a helpful message.

SUMO comes from pip (``eclipse-sumo`` gives the binaries and ``SUMO_HOME``,
``libsumo`` the in-process API). Everything in DAROM that touches SUMO imports
it through :func:`require_libsumo`, so a missing install says what to do
instead of failing deep inside a simulation.
"""
from __future__ import annotations

import os
import shutil
from types import ModuleType

INSTALL_HINT = (
    "DAROM needs SUMO 1.28 from pip: run ./run_tests.sh or ./run_all.sh once "
    "(they create .venv from environment.txt), or "
    "`pip install eclipse-sumo==1.28.0 libsumo==1.28.0 sumolib==1.28.0 traci==1.28.0`."
)


class SumoNotFoundError(ImportError):
    """SUMO (eclipse-sumo / libsumo) is not installed or not usable."""


def sumo_home() -> str:
    """Return SUMO_HOME, preferring the pip package ``eclipse-sumo``."""
    try:
        import sumo  # the eclipse-sumo package

        home = sumo.SUMO_HOME
    except ImportError:
        home = os.environ.get("SUMO_HOME", "")
    if not home or not os.path.isdir(home):
        raise SumoNotFoundError(f"SUMO_HOME not found. {INSTALL_HINT}")
    os.environ.setdefault("SUMO_HOME", home)
    return home


def sumo_binary(name: str = "sumo") -> str:
    """Path of a SUMO executable (``sumo``, ``netconvert``, ...)."""
    path = os.path.join(sumo_home(), "bin", name)
    if os.path.isfile(path):
        return path
    found = shutil.which(name)
    if found:
        return found
    raise SumoNotFoundError(f"SUMO executable {name!r} not found. {INSTALL_HINT}")


def require_libsumo() -> ModuleType:
    """Import and return libsumo, or raise :class:`SumoNotFoundError`."""
    sumo_home()
    try:
        import libsumo
    except ImportError as exc:  # pragma: no cover - exercised only without SUMO
        raise SumoNotFoundError(f"libsumo cannot be imported ({exc}). {INSTALL_HINT}") from exc
    return libsumo


def require_traci() -> ModuleType:
    """Import and return the ``traci`` package (TraCI client), or raise :class:`SumoNotFoundError`."""
    sumo_home()
    try:
        import traci
        import traci.constants  # noqa: F401
    except ImportError as exc:
        raise SumoNotFoundError(f"traci cannot be imported ({exc}). {INSTALL_HINT}") from exc
    return traci


def sim_error_types() -> tuple[type[BaseException], ...]:
    """Exception classes by which SUMO reports a fault: a TraCI error (libsumo's or the socket
    client's), a fatal one (the SUMO process died), or a broken socket."""
    traci = require_traci()
    types: list[type[BaseException]] = [traci.exceptions.TraCIException, traci.exceptions.FatalTraCIError, OSError]
    try:
        import libsumo

        types += [libsumo.TraCIException, libsumo.FatalTraCIError]
    except ImportError:  # pragma: no cover - TraCI only
        pass
    return tuple(dict.fromkeys(types))
