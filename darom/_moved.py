"""Old module names of the flat layout (before the stage subpackages), kept importable.

A model saved before the move pickles its classes by module path (an SB3 ``.zip`` names
``darom.encoders.GRUEncoder`` as its features extractor), and scripts may import the old names;
:data:`MOVED` maps each old name to its module now, and :class:`MovedFinder` (installed by
``import darom``) makes the old name the *same* module object as the new one, so such a model loads
and ``isinstance`` holds. ``python -m darom.toy`` still runs too. The two old modules whose names
are now packages, ``darom.agents`` and ``darom.experiments``, keep their names through the packages'
lazy attributes (:mod:`darom.agents`, :mod:`darom.experiments`).
"""
from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
from types import CodeType, ModuleType
from typing import Any, Sequence

MOVED: dict[str, str] = {
    "darom.env": "darom.scenario.env", "darom.render": "darom.scenario.render",
    "darom.scoring": "darom.scenario.scoring", "darom.rollout": "darom.scenario.rollout",
    "darom.methods": "darom.agents.methods", "darom.encoders": "darom.agents.encoders",
    "darom.fused_gru": "darom.agents.fused_gru", "darom.safety": "darom.agents.safety", "darom.mpc": "darom.agents.mpc",
    "darom.policies": "darom.agents.policies", "darom.fast_sac": "darom.agents.fast_sac",
    "darom.presets": "darom.experiments.presets", "darom.training": "darom.experiments.training",
    "darom.evaluation": "darom.experiments.evaluation", "darom._sac": "darom.experiments.sac_run",
    "darom.grid": "darom.experiments.grid", "darom.archive": "darom.experiments.archive",
    "darom.compute": "darom.experiments.compute", "darom.progress": "darom.experiments.progress",
    "darom.toy": "darom.experiments.toy",
    "darom.tables": "darom.results.tables", "darom.plots": "darom.results.plots", "darom.stats": "darom.results.stats",
    "darom.claims": "darom.results.claims", "darom.report": "darom.results.report",
    "darom.tutorials": "darom.results.tutorials", "darom.notebook": "darom.results.notebook",
    "darom.extension": "darom.results.extension", "darom.interim": "darom.results.interim",
}


class MovedFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Imports an old name (:data:`MOVED`) as the module it moved to."""

    def find_spec(self, name: str, path: Sequence[str] | None = None, target: ModuleType | None = None) -> Any:
        if name not in MOVED:
            return None
        return importlib.util.spec_from_loader(name, self, origin=MOVED[name])

    def create_module(self, spec: Any) -> ModuleType:
        return importlib.import_module(MOVED[spec.name])  # the module itself: one object under both names

    def exec_module(self, module: ModuleType) -> None:
        pass  # already executed under its new name

    def get_code(self, name: str) -> CodeType | None:
        """For ``python -m <old name>`` (runpy runs the new module's code as ``__main__``)."""
        spec = importlib.util.find_spec(MOVED[name])
        return spec.loader.get_code(spec.name)  # type: ignore[union-attr]


def install() -> None:
    """Put :class:`MovedFinder` on ``sys.meta_path`` (once)."""
    if not any(isinstance(f, MovedFinder) for f in sys.meta_path):
        sys.meta_path.append(MovedFinder())
