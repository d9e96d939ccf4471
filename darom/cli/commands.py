"""What each ``python -m darom <command>`` does: one function per command, each a thin wrapper
that checks its input, calls the library and returns what the command prints (a dict; ``--json``
prints it as one line). The library is imported inside each function, so ``--help`` stays fast.
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


class Failures(Exception):
    """A command that ran but found failures (``archive verify``'s mismatches): :func:`darom.cli.main`
    prints one ``error:`` line per failure, then ``result``, and exits with status 1.

    :param lines: one line per failure (without ``error:``)
    :param result: what the command prints besides
    """

    def __init__(self, lines: list[str], result: dict[str, Any]) -> None:
        super().__init__("; ".join(lines))
        self.lines, self.result = lines, result


def build_network(args: argparse.Namespace) -> Any:
    """``build-network``: the on-ramp ``.net.xml`` from the plain XML, with netconvert."""
    from darom.scenario.network import build_network as build
    from darom.validation import check_output_dir

    if args.out is not None:
        check_output_dir(args.out, "--out")
    return {"net_file": str(build(out_dir=args.out))}


def ngsim(args: argparse.Namespace) -> Any:
    """``ngsim``: lane demand and desired-speed ranges from an NGSIM trajectory CSV."""
    from darom.scenario.ngsim import derive_demand
    from darom.validation import check_output_dir

    if args.out is not None:
        if Path(args.out).is_dir():
            raise ValueError(f"--out {args.out!r} is a folder; give the path of the JSON file to write")
        check_output_dir(Path(args.out).parent, f"--out {args.out!r}: its folder")
    return derive_demand(args.csv, out=args.out)


def bench(args: argparse.Namespace) -> Any:
    """``bench TARGET``: :mod:`darom.bench`."""
    from darom import bench as benchmarks

    return benchmarks.run(args)


def train(args: argparse.Namespace) -> dict[str, Any]:
    """``train``: one agent (:func:`darom.experiments.training.train`) -> its run folder and method."""
    from darom.delay.specs import parse_profile_arg
    from darom.experiments.presets import parse_set
    from darom.experiments.runs import read_run_config
    from darom.experiments.training import train as train_run

    run_dir = train_run(args.method, args.difficulty, args.seed, args.timesteps, args.preset, args.out,
                        parse_profile_arg(args.delay_profile), args.max_delay, parse_set(args.set),
                        not args.no_progress, args.device)
    return {"run_dir": str(run_dir), "config": read_run_config(run_dir)["method"]["name"]}


def nest(flat: dict[str, Any]) -> dict[str, Any]:
    """``{"reward.events.goal": 1}`` -> ``{"reward": {"events": {"goal": 1}}}`` (``--env`` keys)."""
    out: dict[str, Any] = {}
    for key, value in flat.items():
        *parents, leaf = key.split(".")
        target = out
        for part in parents:
            target = target.setdefault(part, {})
            if not isinstance(target, dict):
                raise ValueError(f"--env {key}: {part!r} is not a nested config key")
        target[leaf] = value
    return out


def evaluate(args: argparse.Namespace) -> dict[str, Any]:
    """``evaluate``: the paper's protocol (:func:`darom.experiments.evaluation.evaluate`) -> its summary."""
    from darom.delay.specs import parse_profile_arg
    from darom.experiments.evaluation import evaluate as run_evaluation
    from darom.experiments.presets import parse_set

    run = args.run[0] if args.run and len(args.run) == 1 else (args.run or None)
    profile = None if args.delay_profile is None else parse_profile_arg(args.delay_profile)
    summary = run_evaluation(args.method, args.difficulty, profile, args.episodes, args.seeds, run,
                             args.workers, args.max_delay, env_config=nest(parse_set(args.env)), out=args.out,
                             interval=args.interval)
    summary.pop("key", None)
    return summary


def grid(args: argparse.Namespace) -> dict[str, Any]:
    """``grid``: the tables' training runs and evaluations (:func:`darom.experiments.grid.run_grid`)."""
    from darom.experiments.grid import run_grid
    from darom.experiments.presets import parse_set

    return run_grid(args.tables, args.preset, args.seeds, args.backend, args.address, args.jobs, args.out,
                    parse_set(args.set), args.chunk_episodes, args.cpus_per_task, args.gpus_per_run, args.retries,
                    args.progress_interval, trained_only=args.trained_only, archive=args.archive, methods=args.methods,
                    accept_archived=args.accept_archived or None)


def report(args: argparse.Namespace) -> dict[str, Any]:
    """``report``: the README's and docs' generated blocks (:func:`darom.results.report.update_readme`)."""
    from darom.results.report import report_paths, update_readme

    readme, figures, preset, _ = report_paths(args.readme, args.figures, args.preset, args.tutorials)
    changed = update_readme(args.readme, args.figures, args.preset, args.tutorials, args.out, args.docs)
    return {"preset": preset, "readme": str(args.out or readme) if (args.out or readme) else None,
            "changed": changed, "claims": str(figures / "table_claims.md")}


def claims(args: argparse.Namespace) -> dict[str, Any]:
    """``claims``: the claims' verdicts from the per-seed scores (:func:`darom.results.claims.write_claims`)."""
    from darom.results.claims import write_claims

    if not Path(args.figures).is_dir():
        raise FileNotFoundError(f"figures folder {args.figures} does not exist")
    verdicts = write_claims(args.figures)
    return {**{f"claim {v.claim}": v.verdict for v in verdicts}, "table": str(Path(args.figures) / "table_claims.md")}


def settle(args: argparse.Namespace) -> dict[str, Any]:
    """``settle``: the open claims to their next interims (:func:`darom.results.campaign.settle`)."""
    from darom.experiments.presets import parse_set
    from darom.results.campaign import settle as run_settle

    claims = None
    if args.claims is not None:
        try:
            claims = [int(c) for c in args.claims.split(",") if c.strip()]
        except ValueError:
            raise ValueError(f"--claims {args.claims!r}: comma-separated claim numbers, e.g. 1,5 (allowed: 1-6)")
    if args.archive is not None and args.no_archive:
        raise ValueError("--archive and --no-archive exclude each other")
    if args.tables_only and args.dry_run:
        raise ValueError("--tables-only and --dry-run exclude each other (--dry-run writes nothing)")
    result = run_settle(args.preset, args.figures, args.runs, False if args.no_archive else (args.archive or True),
                        True if args.readme is None else args.readme, args.jobs, args.backend, args.address,
                        args.max_seeds, args.hours, args.dry_run, tuple(claims) if claims is not None else
                        tuple(range(1, 7)), parse_set(args.set), args.compute, tables_only=args.tables_only)
    if not args.json:
        print("\n".join(result["lines"]))
        return None
    return result


def interim(args: argparse.Namespace) -> dict[str, Any]:
    """``interim``: the tables of a part-way grid (:func:`darom.results.interim.write_interim`)."""
    from darom.experiments.presets import parse_set
    from darom.results.interim import write_interim
    from darom.validation import check_output_dir

    if not Path(args.runs).is_dir():
        raise FileNotFoundError(f"run folder {args.runs} does not exist")
    if args.out is not None:
        check_output_dir(args.out, "--out")
    result = write_interim(args.preset, args.runs, args.out, parse_set(args.set), args.seeds, args.carry)
    return {**{f"claim {k}": v for k, v in result["claims"].items()},
            **{f"{t} rows": f"{len(v['evaluated'])} evaluated, {len(v['carried'])} carried, "
                            f"{len(v['missing'])} missing" for t, v in result["tables"].items()}}


def publish_notebooks(args: argparse.Namespace) -> dict[str, Any]:
    """``publish-notebooks``: executed notebooks, made small (:func:`darom.results.tutorials.publish_notebooks`)."""
    from darom.results.tutorials import publish_notebooks as publish

    return {"published": [str(p) for p in publish(args.src, args.dst)]}


def steady_table(args: argparse.Namespace) -> dict[str, Any]:
    """``steady-table``: the steady road's table and docs/roads.md's blocks (:mod:`darom.results.extension`)."""
    from darom.results.extension import update_roads_page, write_steady_table

    df = write_steady_table(args.carried, args.evals, args.choices, args.out)
    changed = update_roads_page(args.roads_page, args.choices, Path(args.out) / "bucket_spread.csv")
    return {"rows": len(df), "out": str(Path(args.out) / "table_steady_road.md"), "roads_page_changed": changed}


def compute(args: argparse.Namespace) -> dict[str, Any]:
    """``compute``: what each finished run (and, with ``--archive``, each table row) took (:mod:`darom.experiments.compute`)."""
    from darom.experiments.compute import compute_table, evaluation_compute
    from darom.experiments.runs import write_csv
    from darom.scenario.config import ROADS
    from darom.validation import check_choice

    if args.road is not None:
        check_choice("--road", args.road, tuple(ROADS))
    if not Path(args.runs).is_dir():
        raise ValueError(f"--runs {args.runs}: no such folder of training runs")
    if args.archive is not None and not Path(args.archive).is_dir():
        raise ValueError(f"--archive {args.archive}: no such folder of evaluation chunks")
    df = compute_table(args.runs, road=args.road)
    if args.out:
        write_csv(df, args.out)
    if not args.json:
        print(df.drop(columns=["run"]).to_string(index=False) if len(df) else "no finished runs")
    result = {"runs": len(df), "wall_h": round(float(df["wall_s"].sum()) / 3600, 2),
              "cpu_h": round(float(df["cpu_s"].sum()) / 3600, 2),
              "complete": int(df["complete"].sum()), "out": args.out}
    if args.archive is not None:  # the evaluations' compute, per table row
        ev = evaluation_compute(args.archive)
        if args.eval_out:
            write_csv(ev, args.eval_out)
        if not args.json:
            print(ev.to_string(index=False) if len(ev) else f"no archived chunks in {args.archive}")
        result.update(eval_rows=len(ev), eval_wall_h=round(float(ev["wall_s"].sum()) / 3600, 2),
                      eval_cpu_h=round(float(ev["cpu_s"].sum()) / 3600, 2),
                      eval_episodes_unmeasured=int(ev["episodes_unmeasured"].sum()), eval_out=args.eval_out)
    return result


def toy(args: argparse.Namespace) -> dict[str, Any]:
    """``toy``: run (or resume) the toy Pendulum experiment, write its figure and curves
    (:mod:`darom.experiments.toy`)."""
    from darom.experiments.toy import TOY_BUDGETS, TOY_SEEDS, curve_bands, run_toy_experiment
    from darom.results.plots import fig_toy_curves
    from darom.utils import atomic_write_text
    from darom.validation import check_choice, check_number

    check_choice("--preset", args.preset, tuple(sorted(TOY_BUDGETS)))
    check_number("--jobs", args.jobs, integer=True, low=1)
    seeds = args.seeds or TOY_SEEDS[args.preset]
    runs = run_toy_experiment(args.out, args.timesteps or TOY_BUDGETS[args.preset], seeds,
                              max_delay=args.max_delay, profile=args.profile, jobs=args.jobs)
    bands = curve_bands(runs)
    figures = Path(args.figures)
    atomic_write_text(figures / "toy_pendulum_curves.csv", bands.to_csv(index=False, float_format="%.2f"))
    fig_toy_curves(bands, [figures / "fig_toy_pendulum.png"], max_delay=args.max_delay, profile=args.profile)
    summary = runs.drop_duplicates(["view", "seed"]).groupby("view")["eval_return"].agg(["mean", "min", "max", "count"])
    if not args.json:
        print(summary.to_string())
    return {"figure": str(figures / "fig_toy_pendulum.png"), "eval_return": summary["mean"].round(2).to_dict()}


def export_policy(args: argparse.Namespace) -> dict[str, Any]:
    """``export-policy``: a run's played SB3 model as a policy folder (:func:`darom.experiments.sac_run.ship_policy`)."""
    from darom.experiments.sac_run import ship_policy

    runs = [Path(r) for r in args.run]
    for r in runs:  # every run checked before one is written
        if not (r / "config.json").is_file():
            raise ValueError(f"--run {r}: not a training run folder (no config.json)")
        if not (r / "best_model.zip").is_file() and not (r / "model.zip").is_file():
            raise ValueError(f"--run {r}: no SB3 model (best_model.zip or model.zip) to export")
    if args.out is not None and len(runs) != 1:
        raise ValueError(f"--out takes one --run, got {len(runs)}")
    written = [ship_policy(r, args.out) for r in runs]
    return {"policies": [str(p) for p in written]}


def archive(args: argparse.Namespace) -> dict[str, Any]:
    """``archive verify``: replay archived chunks and compare them (:func:`darom.experiments.verify.verify_archive`);
    ``archive compare-legacy``: :func:`_compare_legacy`."""
    import sys

    from darom.experiments.verify import verify_archive

    from darom.validation import check_number

    if args.action == "compare-legacy":
        return _compare_legacy(args)
    if args.action != "verify":
        raise ValueError(f"archive {args.action!r}: unknown action; allowed: verify, compare-legacy")
    if args.runs is not None:
        raise ValueError("--runs: an option of archive compare-legacy, not of archive verify")
    check_number("--sample (0: every replayable chunk)", args.sample, integer=True, low=0)

    def say(name: str, problem: str | None) -> None:
        if not args.json:
            print(f"{'ok' if problem is None else 'FAILED'} {name}", file=sys.stderr)
    result = verify_archive(args.archive, None if args.sample == 0 else args.sample, args.seed, args.exact,
                            on_chunk=say, same_machine=args.same_machine)
    summary = result.summary()
    if result.failures:
        raise Failures([f"chunk {name}: {problem}" for name, problem in result.failures], summary)
    return summary


def _compare_legacy(args: argparse.Namespace) -> dict[str, Any]:
    """``archive compare-legacy``: the retrained runs against the records archived before complete keys
    (:func:`darom.experiments.legacy.compare_legacy`): one line per record, then the counts. A difference
    is a measurement (exit 0); only bad input is an ``error:``."""
    from darom.experiments.legacy import compare_legacy

    runs = args.runs if args.runs is not None else ("runs" if Path("runs").is_dir() else None)
    result = compare_legacy(args.archive, runs, on_pair=None if args.json else print)
    return result.summary(details=args.json)
