"""Command line: ``python -m darom <command> ...``.

Every command is a thin wrapper around a library function. Every failure of
every command, from a bad flag (argparse) to an error raised by the library,
is printed as one ``error:`` line on stderr with exit status 2, never a
traceback (``DAROM_TRACEBACK=1`` prints it too, for debugging). Commands check
their whole input before they write anything.
Commands that report numbers print, with ``--json``, one JSON object as their
last output line.
"""
from __future__ import annotations

import argparse
import json
import os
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
    from darom.validation import check_output_dir

    if args.out is not None:
        check_output_dir(args.out, "--out")
    return {"net_file": str(build_network(out_dir=args.out))}


def _cmd_ngsim(args: argparse.Namespace) -> Any:
    from pathlib import Path

    from darom.scenario.ngsim import derive_demand
    from darom.validation import check_output_dir

    if args.out is not None:
        if Path(args.out).is_dir():
            raise ValueError(f"--out {args.out!r} is a folder; give the path of the JSON file to write")
        check_output_dir(Path(args.out).parent, f"--out {args.out!r}: its folder")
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


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one ``error:`` line (no usage block), exit status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"error: {self.prog}: {message} (see --help)\n")


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    expected = (ValueError, FileNotFoundError, ImportError, OSError)
    return text if isinstance(exc, expected) and not isinstance(exc, KeyError) else f"{type(exc).__name__}: {text}"


def _cmd_steady_table(args: argparse.Namespace) -> Any:
    from darom.extension import write_steady_table

    from pathlib import Path

    from darom.extension import update_roads_page

    df = write_steady_table(args.carried, args.evals, args.choices, args.out)
    changed = update_roads_page(args.roads_page, args.choices, Path(args.out) / "bucket_spread.csv")
    return {"rows": len(df), "out": str(Path(args.out) / "table_steady_road.md"), "roads_page_changed": changed}


def _cmd_compute(args: argparse.Namespace) -> Any:
    from pathlib import Path

    from darom.compute import compute_table
    from darom.validation import check_choice

    if args.road is not None:
        from darom.scenario.config import ROADS

        check_choice("--road", args.road, tuple(ROADS))
    if not Path(args.runs).is_dir():
        raise ValueError(f"--runs {args.runs}: no such folder of training runs")
    if args.archive is not None and not Path(args.archive).is_dir():
        raise ValueError(f"--archive {args.archive}: no such folder of evaluation chunks")
    from darom.training import write_csv

    df = compute_table(args.runs, road=args.road)
    if args.out:
        write_csv(df, args.out)
    if not args.json:
        print(df.drop(columns=["run"]).to_string(index=False) if len(df) else "no finished runs")
    result = {"runs": len(df), "wall_h": round(float(df["wall_s"].sum()) / 3600, 2),
              "cpu_h": round(float(df["cpu_s"].sum()) / 3600, 2),
              "complete": int(df["complete"].sum()), "out": args.out}
    if args.archive is not None:  # the evaluations' compute, per table row
        from darom.compute import evaluation_compute

        ev = evaluation_compute(args.archive)
        if args.eval_out:
            write_csv(ev, args.eval_out)
        if not args.json:
            print(ev.to_string(index=False) if len(ev) else f"no archived chunks in {args.archive}")
        result.update(eval_rows=len(ev), eval_wall_h=round(float(ev["wall_s"].sum()) / 3600, 2),
                      eval_cpu_h=round(float(ev["cpu_s"].sum()) / 3600, 2),
                      eval_episodes_unmeasured=int(ev["episodes_unmeasured"].sum()), eval_out=args.eval_out)
    return result


def _cmd_grid(args: argparse.Namespace) -> Any:
    from darom.grid import grid_from_cli

    return grid_from_cli(args)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``python -m darom`` (subcommands register their options here)."""
    p = _Parser(prog="python -m darom", description=__doc__.split("\n")[0])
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
    s.add_argument("--device", default="cpu", help="train: torch device, cpu or cuda")
    s.add_argument("--ablate", action="store_true",
                   help="train: also time the fast trainer with each idea flipped from its default (torch.compile on)")
    s.add_argument("--encoders", nargs="+", default=None, help="train: encoders (default: none mlp gru transformer)")
    s.add_argument("--batch-sizes", nargs="+", type=int, default=None, help="train: batch sizes (default: 512 128)")
    s.add_argument("--updates", type=int, default=20,
                   help="train: gradient steps per timing round of train() alone (updates/s, fraction_of_limit)")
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
    from darom.report import register_commands

    register_commands(sub, _COMMANDS)  # report, claims, interim, publish-notebooks
    s = sub.add_parser("steady-table", help="the steady road's table (beyond the paper) from carried per-run scores, "
                                                "and the measured blocks of docs/roads.md")
    s.add_argument("--carried", default="figures/steady/laptop", help="folder of the carried run_scores_*.csv")
    s.add_argument("--evals", default="figures/steady/learnability_evals.csv", help="held-out evaluations of its Hard runs")
    s.add_argument("--choices", default="figures/scenario_choices.csv", help="the steady variant's MPC rows")
    s.add_argument("--out", default="figures/steady")
    s.add_argument("--roads-page", default="docs/roads.md", help="the page whose measured blocks are regenerated")
    s.add_argument("--json", action="store_true")
    _COMMANDS["steady-table"] = _cmd_steady_table
    s = sub.add_parser("compute", help="the compute each finished training run took (wall and CPU seconds)")
    s.add_argument("--runs", default="runs", help="root folder of runs")
    s.add_argument("--road", default=None, help="only runs on this road: paper or steady")
    s.add_argument("--out", default=None, help="write the rows as CSV here")
    s.add_argument("--archive", default=None, metavar="DIR",
                   help="also sum the evaluation compute held in this archive of chunks, per table row")
    s.add_argument("--eval-out", default=None, help="write the evaluation rows (with --archive) as CSV here")
    s.add_argument("--json", action="store_true")
    _COMMANDS["compute"] = _cmd_compute
    from darom.grid import add_grid_arguments

    s = sub.add_parser("grid", help="train and evaluate the tables' grid (local processes or a Ray cluster)")
    add_grid_arguments(s)
    _COMMANDS["grid"] = _cmd_grid
    return p


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a bad flag (2, its error line already printed)
        return exc.code if isinstance(exc.code, int) else 2
    try:
        result = _COMMANDS[args.command](args)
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
