"""Command line: ``python -m darom <command> ...``.

Every command is a thin wrapper around a library function (:mod:`darom.cli.commands`); every
command's options are in :mod:`darom.cli.parsers`. Every failure of every command, from a bad flag
(argparse) to an error raised by the library, is printed as one ``error:`` line on stderr with exit
status 2, never a traceback (``DAROM_TRACEBACK=1`` prints it too, for debugging). A command that
ran and found failures (``archive verify``) prints one ``error:`` line per failure and exits with 1. Commands check
their whole input before they write anything. Commands that report numbers print, with ``--json``,
one JSON object as their last output line.
"""
from __future__ import annotations

import json
import os
import sys
from typing import Any

from darom.cli.parsers import build_parser


def _finite(obj: Any) -> Any:
    """NaN and infinities become null, so the JSON line is valid JSON."""
    if isinstance(obj, float) and obj != obj or obj in (float("inf"), float("-inf")):
        return None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def _print_result(result: Any, as_json: bool) -> None:
    if result is None:
        return
    if as_json:
        print(json.dumps(_finite(result), sort_keys=True, default=str, allow_nan=False))
    elif isinstance(result, dict):
        for key, value in result.items():
            print(f"{key}: {value}")
    else:
        print(result)


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    expected = (ValueError, FileNotFoundError, ImportError, OSError)
    return text if isinstance(exc, expected) and not isinstance(exc, KeyError) else f"{type(exc).__name__}: {text}"


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a bad flag (2, its error line already printed)
        return exc.code if isinstance(exc.code, int) else 2
    from darom.cli.commands import Failures

    try:
        result = args.handler(args)
    except Failures as failed:  # the command ran and found failures: one error line each, then its result
        for line in failed.lines:
            print(f"error: {' '.join(line.split())}", file=sys.stderr)
        _print_result(failed.result, getattr(args, "json", False))
        return 1
    except KeyboardInterrupt:
        print("error: interrupted (a rerun resumes from the last checkpoint)", file=sys.stderr)
        return 130
    except Exception as exc:  # every failure is one line; DAROM_TRACEBACK=1 shows where
        if os.environ.get("DAROM_TRACEBACK"):
            import traceback

            traceback.print_exc()
        print(f"error: {_one_line(exc)}", file=sys.stderr)
        return 2
    _print_result(result, getattr(args, "json", False))
    return 0


__all__ = ["build_parser", "main"]
