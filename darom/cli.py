"""Command line: ``python -m darom <command> ...``.

Every command is a thin wrapper around a library function; errors from bad
input (``ValueError``, ``FileNotFoundError``, :class:`darom.SumoNotFoundError`)
are printed as one ``error:`` line with exit status 2, never a traceback.
Commands that report numbers print, with ``--json``, one JSON object as their
last output line.
"""
from __future__ import annotations

import argparse
import json
import sys
from typing import Any, Callable

Handler = Callable[[argparse.Namespace], Any]
_COMMANDS: dict[str, Handler] = {}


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


def _cmd_build_network(args: argparse.Namespace) -> Any:
    from darom.scenario.network import build_network

    return {"net_file": str(build_network(out_dir=args.out))}


def _cmd_ngsim(args: argparse.Namespace) -> Any:
    from darom.scenario.ngsim import derive_demand

    return derive_demand(args.csv, out=args.out)


def _cmd_bench(args: argparse.Namespace) -> Any:
    from darom import bench

    return bench.run(args)


def _cmd_train(args: argparse.Namespace) -> Any:
    from darom.training import train_from_cli

    return train_from_cli(args)


def _cmd_evaluate(args: argparse.Namespace) -> Any:
    from darom.evaluation import evaluate_from_cli

    return evaluate_from_cli(args)


def _cmd_grid(args: argparse.Namespace) -> Any:
    from darom.grid import grid_from_cli

    return grid_from_cli(args)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``python -m darom`` (subcommands register their options here)."""
    p = argparse.ArgumentParser(prog="python -m darom", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("build-network", help="regenerate the on-ramp .net.xml from the plain XML with netconvert")
    s.add_argument("--out", default=None, help="output folder (default: the package's network folder)")
    _COMMANDS["build-network"] = _cmd_build_network

    s = sub.add_parser("ngsim", help="derive lane demand (vph) and desired-speed ranges from an NGSIM trajectory CSV")
    s.add_argument("csv", help="NGSIM trajectory CSV (standard columns)")
    s.add_argument("--out", default=None, help="write the derived demand as JSON here")
    s.add_argument("--json", action="store_true", help="print the result as one JSON line")
    _COMMANDS["ngsim"] = _cmd_ngsim

    s = sub.add_parser("bench", help="benchmarks: env, mpc, train, evaluate, memory")
    s.add_argument("target", help="what to benchmark: env, mpc, train, evaluate, memory")
    s.add_argument("--difficulty", default="hard")
    s.add_argument("--steps", type=int, default=3000)
    s.add_argument("--episodes", type=int, default=3)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--method", default=None, help="bench evaluate: darom-gru (default) or mpc")
    s.add_argument("--json", action="store_true", help="print the figures as one JSON line (last line)")
    _COMMANDS["bench"] = _cmd_bench

    try:
        from darom.training import add_train_arguments
    except ImportError:  # train module not built yet
        add_train_arguments = None
    if add_train_arguments is not None:
        s = sub.add_parser("train", help="train one agent with SAC")
        add_train_arguments(s)
        _COMMANDS["train"] = _cmd_train
    try:
        from darom.evaluation import add_evaluate_arguments
    except ImportError:
        add_evaluate_arguments = None
    if add_evaluate_arguments is not None:
        s = sub.add_parser("evaluate", help="evaluate a method with the paper's protocol")
        add_evaluate_arguments(s)
        _COMMANDS["evaluate"] = _cmd_evaluate
    from darom.grid import add_grid_arguments

    s = sub.add_parser("grid", help="train and evaluate the tables' grid (local processes or a Ray cluster)")
    add_grid_arguments(s)
    _COMMANDS["grid"] = _cmd_grid
    return p


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        result = _COMMANDS[args.command](args)
    except (ValueError, FileNotFoundError, KeyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except ImportError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    _print_result(result, getattr(args, "json", False))
    return 0
