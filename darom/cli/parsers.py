"""The options of every ``python -m darom <command>``, in one place; each command's handler is
:mod:`darom.cli.commands`' function of the same name."""
from __future__ import annotations

import argparse
import os

from darom.cli import commands

_PRESETS = "smoke, quick, laptop, paper"
_PROFILE_HELP = "a profile name, a .csv of latencies in ms, or a trace as a JSON list, e.g. '[0, 3, 5]'"


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one ``error:`` line (no usage block), exit status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"error: {self.prog}: {message} (see --help)\n")


def _json(s: argparse.ArgumentParser, what: str = "the result") -> None:
    s.add_argument("--json", action="store_true", help=f"print {what} as one JSON line (last line)")


def _train(s: argparse.ArgumentParser) -> None:
    s.add_argument("--method", required=True, help="a learned method, e.g. darom-gru")
    s.add_argument("--difficulty", default="hard", help="easy, medium or hard")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--timesteps", type=int, default=None, help="env steps (default: the preset's)")
    s.add_argument("--preset", default="quick", help=_PRESETS)
    s.add_argument("--delay-profile", default="uniform", help=_PROFILE_HELP)
    s.add_argument("--max-delay", type=int, default=20, help="Ω_max in steps")
    s.add_argument("--out", default=None, help="root folder of runs (default ./runs)")
    s.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a preset key (repeatable)")
    s.add_argument("--device", default="auto")
    s.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    _json(s)


def _evaluate(s: argparse.ArgumentParser) -> None:
    s.add_argument("--method", required=True)
    s.add_argument("--difficulty", default="hard")
    s.add_argument("--delay-profile", default=None,
                   help=_PROFILE_HELP + " (default: the run's training profile; uniform for the MPC)")
    s.add_argument("--episodes", type=int, default=20, help="episodes per evaluation seed")
    s.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    s.add_argument("--run", nargs="*", default=None, help="training run directory (one, or one per seed)")
    s.add_argument("--workers", type=int, default=1)
    s.add_argument("--max-delay", type=int, default=None, help="Ω_max in steps (default: the run's; 20 for the MPC)")
    s.add_argument("--out", default=None, help="folder for episodes.csv and summary.json")
    s.add_argument("--env", action="append", metavar="KEY=VALUE",
                   help="merge-env config override on top of the run's, e.g. ego_time_limit_s=50 (repeatable)")
    s.add_argument("--interval", default="t", help="the ± across seeds: t (Student-t, default) or normal "
                                                   "(1.96·sd/√n, the paper's)")
    _json(s, "the summary")


def _grid(s: argparse.ArgumentParser) -> None:
    s.add_argument("--preset", default="quick", help=_PRESETS)
    s.add_argument("--tables", default="main,ablation,profiles", help="comma-separated: main, ablation, profiles")
    s.add_argument("--seeds", type=int, nargs="+", default=None, help="training seeds (default: the preset's)")
    s.add_argument("--backend", default="local", help="local (worker processes) or ray")
    s.add_argument("--address", default=None, help="Ray cluster: auto or HOST:PORT (default: start a local Ray)")
    s.add_argument("--jobs", type=int, default=2, help="worker processes, or CPUs of a local Ray")
    s.add_argument("--out", default=os.environ.get("DAROM_RUNS", "runs"), help="run folder (shared on a cluster)")
    s.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a preset key (repeatable)")
    s.add_argument("--chunk-episodes", type=int, default=50, help="evaluation episodes per task")
    s.add_argument("--cpus-per-task", type=float, default=1.0, help="Ray num_cpus of each task")
    s.add_argument("--gpus-per-run", type=float, default=0.0, help="Ray num_gpus of a training run, e.g. 0.25")
    s.add_argument("--retries", type=int, default=2, help="Ray max_retries of a task")
    s.add_argument("--progress-interval", type=float, default=30.0, help="seconds between progress reports")
    s.add_argument("--trained-only", action="store_true",
                   help="train nothing: evaluate only the rows whose training runs are finished")
    s.add_argument("--methods", default=None, help="comma-separated: only these methods' runs and rows")
    s.add_argument("--archive", default=None, metavar="DIR",
                   help="folder of evaluation chunks and run records kept across machines (e.g. committed): "
                        "taken from, added to")
    s.add_argument("--accept-archived", action="store_true",
                   help="use archived chunks and records whose key (config, data, code, versions) is not "
                        "today's, or that predate complete keys; every table they feed says so in its note")
    _json(s, "the counts")


def _report(s: argparse.ArgumentParser) -> None:
    s.add_argument("--preset", default=None,
                   help="the preset the tables come from (default: the one their preset column records)")
    s.add_argument("--figures", default=None, help="folder of the tables and figures (default: the preset's own, "
                   "darom.results.folders: figures/ for the headline, figures/<preset>/ else)")
    s.add_argument("--readme", default=None, help="the README whose blocks to rewrite (default: the preset's: "
                   "README.md for the headline, none for quick and paper)")
    s.add_argument("--tutorials", default=None, help="folder of the published notebooks (default: the preset's)")
    s.add_argument("--out", default=None, help="write the README here (default: in place)")
    s.add_argument("--docs", default=None, help="documentation pages to update (default: docs/ beside the README)")
    _json(s)


def _interim(s: argparse.ArgumentParser) -> None:
    s.add_argument("--preset", default="laptop", help="the grid's preset")
    s.add_argument("--runs", default=os.environ.get("DAROM_RUNS", "runs"), help="its run folder")
    s.add_argument("--out", default=None, help="where to write (default: outputs/<preset>/interim)")
    s.add_argument("--seeds", type=int, nargs="+", default=None, help="the grid's training seeds")
    s.add_argument("--set", action="append", metavar="KEY=VALUE", help="the grid's preset overrides")
    s.add_argument("--carry", default=None, metavar="FOLDER",
                   help="an earlier interim folder: keep its rows that are not evaluated here (a fresh machine)")
    _json(s)


def _settle(s: argparse.ArgumentParser) -> None:
    s.add_argument("--preset", default="laptop", help=_PRESETS)
    s.add_argument("--jobs", type=int, default=2, help="training runs (and evaluation chunks) at a time")
    s.add_argument("--backend", default="local", help="local (worker processes) or ray")
    s.add_argument("--address", default=None, help="Ray cluster: auto or HOST:PORT (default: start a local Ray)")
    s.add_argument("--max-seeds", type=int, default=None,
                   help="never more training seeds per row (default: the last interim's n)")
    s.add_argument("--hours", type=float, default=None,
                   help="stop scheduling new training runs once their estimated wall hours would exceed this")
    s.add_argument("--dry-run", action="store_true",
                   help="print the runs the next interim needs and their estimated compute; write nothing")
    s.add_argument("--tables-only", action="store_true",
                   help="train nothing: the archive's rows back, the rows whose runs are trained evaluated, then "
                        "every table, the claims and the README blocks written")
    s.add_argument("--claims", default=None, help="comma-separated: settle only these claims (default: all)")
    s.add_argument("--figures", default=None,
                   help="the decisions so far and where the tables go (default: figures/; smoke: outputs/smoke/figures)")
    s.add_argument("--runs", default=os.environ.get("DAROM_RUNS", "runs"), help="run folder")
    s.add_argument("--archive", default=None, metavar="DIR",
                   help="folder of evaluation chunks and run records (default: figures/<preset>-episodes; smoke: none)")
    s.add_argument("--no-archive", action="store_true", help="play and train everything here")
    s.add_argument("--readme", default=None,
                   help="README whose blocks are rewritten (default: README.md; smoke: outputs/smoke/README.md)")
    s.add_argument("--compute", default="figures/compute_training.csv",
                   help="measured training runs the estimates come from (python -m darom compute)")
    s.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a preset key (repeatable)")
    _json(s)


def _bench(s: argparse.ArgumentParser) -> None:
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
    _json(s, "the figures")


def _steady_table(s: argparse.ArgumentParser) -> None:
    s.add_argument("--carried", default="figures/steady/laptop", help="folder of the carried run_scores_*.csv")
    s.add_argument("--evals", default="figures/steady/learnability_evals.csv", help="held-out evaluations of its Hard runs")
    s.add_argument("--choices", default="figures/scenario_choices.csv", help="the steady variant's MPC rows")
    s.add_argument("--out", default="figures/steady")
    s.add_argument("--roads-page", default="docs/roads.md", help="the page whose measured blocks are regenerated")
    _json(s)


def _compute(s: argparse.ArgumentParser) -> None:
    s.add_argument("--runs", default="runs", help="root folder of runs")
    s.add_argument("--road", default=None, help="only runs on this road: paper or steady")
    s.add_argument("--out", default=None, help="write the rows as CSV here")
    s.add_argument("--archive", default=None, metavar="DIR",
                   help="also sum the evaluation compute held in this archive of chunks, per table row")
    s.add_argument("--eval-out", default=None, help="write the evaluation rows (with --archive) as CSV here")
    _json(s)


def _toy(s: argparse.ArgumentParser) -> None:
    s.add_argument("--preset", default="paper", help="its budget and seeds: " + _PRESETS)
    s.add_argument("--timesteps", type=int, default=0, help="SAC steps per run (0: the preset's)")
    s.add_argument("--seeds", type=int, nargs="+", default=None)
    s.add_argument("--max-delay", type=int, default=10, help="Ω_max of the toy task, in steps of 0.05 s")
    s.add_argument("--profile", default="triangular", help="its delay profile")
    s.add_argument("--out", default="runs/toy", help="cache of the toy runs")
    s.add_argument("--figures", default="figures")
    s.add_argument("--jobs", type=int, default=1, help="runs trained at a time (worker processes)")
    _json(s)


def _export_policy(s: argparse.ArgumentParser) -> None:
    s.add_argument("--run", nargs="+", required=True, metavar="RUN_DIR",
                   help="training run folder(s) with best_model.zip or model.zip")
    s.add_argument("--out", default=None, help="write the policy folder here (default: RUN_DIR/policy; one --run)")
    _json(s)


def _archive(s: argparse.ArgumentParser) -> None:
    s.add_argument("action", choices=["verify", "compare-legacy"],
                   help="verify: replay archived chunks and compare every field; compare-legacy: pair each run "
                        "record made before complete keys with its retrained run and compare curves and evaluations")
    s.add_argument("--archive", default="figures/laptop-episodes", metavar="DIR",
                   help="the archive of chunks and run records (default: figures/laptop-episodes)")
    s.add_argument("--runs", default=None, metavar="DIR",
                   help="compare-legacy: also look for retrained runs in this run folder (default: ./runs when "
                        "it exists)")
    s.add_argument("--sample", type=int, default=5, help="chunks to replay, chosen at random (0: all)")
    s.add_argument("--seed", type=int, default=0, help="seed of the random sample")
    s.add_argument("--exact", action="store_true", help="floats bit for bit too (default: within 1e-6 relative)")
    s.add_argument("--same-machine", action="store_true",
                   help="verify: sample only chunks played on this kind of machine (CPU architecture, torch's "
                        "SIMD kernels, CPU model and flags)")
    _json(s, "the counts")


def _simple(s: argparse.ArgumentParser, *args: tuple[str, str]) -> None:
    for name, text in args:
        s.add_argument(name, help=text)
    _json(s)


# command -> (help, options, handler), in the order --help lists them
COMMANDS = {
    "build-network": ("regenerate the on-ramp .net.xml from the plain XML with netconvert",
                      lambda s: s.add_argument("--out", default=None,
                                               help="output folder (default: the package's network folder)"),
                      commands.build_network),
    "ngsim": ("derive lane demand (vph) and desired-speed ranges from an NGSIM trajectory CSV",
              lambda s: (s.add_argument("csv", help="NGSIM trajectory CSV (standard columns)"),
                         s.add_argument("--out", default=None, help="write the derived demand as JSON here"),
                         _json(s)),
              commands.ngsim),
    "bench": ("benchmarks: env, mpc, train, evaluate, memory", _bench, commands.bench),
    "train": ("train one agent with SAC", _train, commands.train),
    "evaluate": ("evaluate a method with the paper's protocol", _evaluate, commands.evaluate),
    "report": ("regenerate the README's and docs/ pages' generated blocks from the committed tables", _report,
               commands.report),
    "claims": ("decide the paper's five claims (and one beyond it) by the pre-registered sequential test; "
               "writes table_claims.md",
               lambda s: (s.add_argument("--figures", default="figures", help="folder of the tables"),
                          _json(s, "the verdicts")),
               commands.claims),
    "interim": ("tables and claims of the rows of a part-way grid evaluated so far (after `grid --trained-only`)",
                _interim, commands.interim),
    "publish-notebooks": ("copy executed notebooks, made small, to a tutorials folder",
                          lambda s: _simple(s, ("src", "folder of executed notebooks, e.g. outputs/quick"),
                                            ("dst", "where to publish them, e.g. docs/tutorials")),
                          commands.publish_notebooks),
    "steady-table": ("the steady road's table (beyond the paper) from carried per-run scores, and the measured "
                     "blocks of docs/roads.md", _steady_table, commands.steady_table),
    "compute": ("the compute each finished training run took (wall and CPU seconds)", _compute, commands.compute),
    "export-policy": ("write a run's played SB3 model as a small policy folder (actor weights + JSON)",
                      _export_policy, commands.export_policy),
    "archive": ("archive verify: replay archived evaluation chunks from their shipped policies and compare; "
                "archive compare-legacy: did retraining reproduce the runs archived before complete keys",
                _archive, commands.archive),
    "grid": ("train and evaluate the tables' grid (local processes or a Ray cluster)", _grid, commands.grid),
    "settle": ("train and evaluate what the open claims need at their next interim, then every table, the claims "
               "and the README blocks (--dry-run: print it)", _settle, commands.settle),
    "toy": ("the toy Pendulum random-delay MDP of notebook 00: train (resumable), write its figure", _toy,
            commands.toy),
}


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``python -m darom``; each command's handler is its ``handler`` default."""
    from darom.cli import __doc__ as doc

    p = Parser(prog="python -m darom", description=(doc or "").split("\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    for name, (text, options, handler) in COMMANDS.items():
        s = sub.add_parser(name, help=text)
        options(s)
        s.set_defaults(handler=handler)
    return p
