"""The paper's on-ramp road as a SUMO network, built by netconvert from plain XML.

The plain XML beside this module (``onramp.nod.xml``, ``onramp.edg.xml``,
``onramp.con.xml``) is the source; ``onramp.net.xml`` is generated from it by
:func:`build_network` (``python -m darom build-network``) and shipped as package
data. Geometry (the contract of :mod:`darom.spec`, all in metres):

========== ======= ======================= =================================
edge        lanes   x range                 lane centres (y)
========== ======= ======================= =================================
upstream    5       0 .. 107                lane j at 3.2 (j + 1)
ramp        1       50.4 .. 107 (58 m)      from (50.4, -11.2) to (107, 0)
merge       6       107 .. 383              lane k at 3.2 k; lane 0 dead-ends
downstream  5       383 .. 629              lane m at 3.2 (m + 1)
========== ======= ======================= =================================

Upstream lane j continues as merge lane j + 1, merge lane k >= 1 as downstream
lane k - 1; the ramp feeds merge lane 0 (the acceleration lane, no outgoing
connection). Junctions have ``radius="0"`` so they are points and every edge
keeps its exact length. Speed limit: 30 m/s on every edge (a DAROM decision; the
paper and the release do not state one usable here, the release net says 60 m/s).
"""
from __future__ import annotations

import os
import subprocess
from pathlib import Path

from darom._sumo import sumo_binary, sumo_home
from darom.utils import atomic_write

NETWORK_DIR: Path = Path(__file__).resolve().parent
PLAIN_FILES: dict[str, str] = {
    "node-files": "onramp.nod.xml",
    "edge-files": "onramp.edg.xml",
    "connection-files": "onramp.con.xml",
}
NET_FILE_NAME: str = "onramp.net.xml"

UPSTREAM_EDGE: str = "upstream"
RAMP_EDGE: str = "ramp"
MERGE_EDGE: str = "merge"
DOWNSTREAM_EDGE: str = "downstream"
MERGE_END_JUNCTION: str = "merge_end"
MAINLINE_ROUTE: tuple[str, ...] = (UPSTREAM_EDGE, MERGE_EDGE, DOWNSTREAM_EDGE)
EGO_ROUTE: tuple[str, ...] = (RAMP_EDGE, MERGE_EDGE, DOWNSTREAM_EDGE)
SPEED_LIMIT: float = 30.0  # m/s on every edge (DAROM decision, see module docstring)

# netconvert options: keep the given coordinates, no U-turns, point junctions.
NETCONVERT_OPTIONS: tuple[str, ...] = (
    "--offset.disable-normalization", "true",
    "--no-turnarounds", "true",
    "--junctions.corner-detail", "0",
    "--default.lanewidth", "3.2",
    "--no-warnings", "true",
)


def net_file() -> Path:
    """Path of the shipped ``onramp.net.xml`` (raises ``FileNotFoundError`` if missing)."""
    path = NETWORK_DIR / NET_FILE_NAME
    if not path.is_file():
        raise FileNotFoundError(f"{path} is missing; run `python -m darom build-network` to generate it")
    return path


def build_network(out_dir: str | os.PathLike | None = None) -> Path:
    """Regenerate ``onramp.net.xml`` from the plain XML with SUMO's netconvert.

    :param out_dir: folder for the network (default: the package's network folder,
        replacing the shipped file); created if missing
    :returns: the path of the written ``.net.xml``
    :raises RuntimeError: netconvert failed (its output is in the message)
    """
    out = Path(out_dir) if out_dir is not None else NETWORK_DIR
    target = out / NET_FILE_NAME
    binary = sumo_binary("netconvert")
    env = dict(os.environ, SUMO_HOME=sumo_home())

    def _run(tmp: str) -> None:
        cmd = [binary]
        for option, name in PLAIN_FILES.items():
            cmd += [f"--{option}", name]  # relative: the net's header names no local paths
        cmd += [*NETCONVERT_OPTIONS, "--output-file", os.path.relpath(tmp, NETWORK_DIR)]
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=NETWORK_DIR, check=False)
        if proc.returncode != 0:
            raise RuntimeError(f"netconvert failed ({proc.returncode}): {proc.stderr.strip() or proc.stdout.strip()}")

    path = atomic_write(target, _run)
    path.chmod(0o644)  # mkstemp creates 0600; package data must be world-readable
    return path


__all__ = [
    "build_network", "net_file", "NETWORK_DIR", "NET_FILE_NAME", "SPEED_LIMIT",
    "UPSTREAM_EDGE", "RAMP_EDGE", "MERGE_EDGE", "DOWNSTREAM_EDGE", "MERGE_END_JUNCTION",
    "MAINLINE_ROUTE", "EGO_ROUTE",
]
