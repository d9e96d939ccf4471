"""Stage 4, experiments: presets, training runs, evaluations, the grid of a table's runs and its
executors, the archive that carries them across machines, workers and progress.
"""
from __future__ import annotations

from typing import Any

# the names of the old module ``darom.experiments``, imported from their modules now on first use
_OLD = {"training_jobs": "jobs", "evaluation_jobs": "jobs", "table_cells": "jobs", "DELAY_PROFILE_METHOD": "jobs",
        "evaluate_grid": "grid", "load_grid_curves": "grid"}


def __getattr__(name: str) -> Any:
    if name in _OLD:
        import importlib

        return getattr(importlib.import_module(f"darom.experiments.{_OLD[name]}"), name)
    raise AttributeError(f"module 'darom.experiments' has no attribute {name!r}")
