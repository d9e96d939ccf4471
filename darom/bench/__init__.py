"""``python -m darom bench <target>``: speed benchmarks that print figures.

Each target lives in its own module (``darom.bench.<target>``) exposing
``bench(args) -> dict``; with ``--json`` the dict is printed as the last line.
Benchmarks measure a baseline in the same run wherever one exists and report
the ratio. Tests never assert wall-clock times.
"""
from __future__ import annotations

import argparse
import importlib
from typing import Any
from darom.validation import check_choice

TARGETS = ("env", "mpc", "train", "evaluate", "memory")


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Dispatch to ``darom.bench.<args.target>.bench(args)``."""
    check_choice("bench target", args.target, tuple(TARGETS))
    from darom.agents.methods import check_difficulty
    from darom.validation import check_number

    check_difficulty(args.difficulty)
    for flag, low in (("steps", 1), ("episodes", 1), ("seed", 0)):
        check_number(f"--{flag}", getattr(args, flag), integer=True, low=low)
    module = importlib.import_module(f"darom.bench.{args.target}")
    return module.bench(args)
