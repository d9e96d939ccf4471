"""The learning-curve study (issue 9 item 3, issue 11 item 1): how fast does SAC learn Hard?

Trains each method of ``--methods`` (default DAROM-GRU, No Encoder, Delayed State Only; any learned
method of the Hard tables can be added) on Hard with the ``laptop`` preset (quick's SAC settings)
under each MDP variant of :data:`VARIANTS` (default the paper's), several training seeds each, with
in-training evaluations on fixed held-out episodes under the paper's rules (the evaluation env never
sees ``train_env``). With the default ``--steps`` (laptop's Hard budget, 20,000) and ``--eval-freq``,
the study's paper-variant runs are the very runs ``./run_all.sh --preset laptop`` trains for Hard,
and runs made earlier under the ``quick`` name with the same settings count as theirs
(:func:`darom.experiments.runs.equivalent_run`).
Runs are ordinary cached training runs (under ``--out``, default ``runs/``): a rerun skips the
finished ones and resumes an interrupted one from its checkpoint, so the study can grow
across sittings (more seeds, more steps). It writes, small enough to commit:

- ``figures/learnability_evals.csv``: method, variant, seed, env steps and the outcome rates and speed
  of each in-training evaluation;
- ``figures/learnability_train.csv``: the training episodes' outcomes binned by env steps;
- ``figures/learnability_summary.csv`` (and ``.md``, a pivot of the success): held-out success per
  method and env steps, mean / min / max over seeds (and the seed count), mean collision and no-merge rates;
- ``figures/fig_learnability.png``: held-out success, collision and no-merge rates against env
  steps per (method, variant), mean over seeds with min-max bands.

Usage (nice it; all runs at once so that every seed advances; rerun the same command to resume,
``--collect-only`` to summarise the runs as they stand)::

    nice -n 15 python scripts/learnability_study.py --steps 30000 --eval-freq 5000 --seeds 0 1 2 --jobs 9

``--extend --steps 50000`` grows finished 30,000-step runs to 50,000 from their final checkpoints
(an extended run equals a resumed one, not an uninterrupted one). The summaries show, for each
method and seed, the run of ``--steps`` or a longer one of the same config, whichever has been
evaluated furthest, so a ``--collect-only`` at 30,000 shows the 50,000-step runs grown from them.
``--methods X`` rewrites the ``figures/learnability_*`` files with X alone: finish with a
``--collect-only`` over every method wanted in them. On a fresh machine (the runs of an earlier
sitting gone) ``--carry`` keeps the rows of the existing ``learnability_evals.csv`` and
``learnability_train.csv`` for each (method, variant, seed) with no run here, marked
``carried = True``; a run trained here replaces the carried rows of its seed.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
# name -> (what it changes, preset overrides). "paper" is the paper's MDP (SB3's gamma 0.99,
# the 190 s limit truncated and bootstrapped, no idle rule); the others change training only.
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "paper": ("the paper's MDP: time limit truncated (bootstrapped), no idle rule", {}),
    "idle10": ("standing still 10 s ends the episode as a timeout (terminal); time limit terminal",
               {"train_env.idle_limit_s": 10.0, "train_env.timeout_terminates": True}),
}
EVAL_EPISODES = 10
METHODS = ("darom-gru", "no-encoder", "delayed-only")
PANEL_ORDER = ("darom-gru", "darom-mlp", "darom-transformer", "no-encoder", "drl-ormoc",
               "darom-gru-nosc", "delayed-only", "delayed-delay", "delayed-actions", "linear-predictor")
PRESET = "laptop"  # quick's SAC settings; the laptop preset's Hard runs are the study's


def _overrides(variant: str, steps: int, eval_freq: int, road: str = "paper") -> dict[str, Any]:
    return {"timesteps": steps, "eval_freq": eval_freq, "eval_episodes": EVAL_EPISODES,
            "checkpoint_freq": eval_freq, "env.road": road, **VARIANTS[variant][1]}


def _train(job: dict[str, Any]) -> str:
    from darom.experiments.training import train

    return str(train(job["method"], "hard", job["seed"], preset=PRESET, out=job["out"],
                     overrides=_overrides(job["variant"], job["steps"], job["eval_freq"], job["road"]), progress_bar=False,
                     progress_file=Path(job["out"]) / f"progress-{_label(job)}.json", extend=job["extend"]))


def _run_to_collect(config: dict[str, Any], out: str) -> Path:
    """The run that shows a config's curve furthest: of the runs equal to it but for the preset's
    name and a budget of at least its own (an extended run carries the evaluations of the run it
    grew from), the one evaluated at the most env steps, a finished one first at a tie; the
    config's own folder when none has evaluations."""
    from darom.experiments.runs import is_done, load_evals, related_runs, run_dir_for

    runs = []
    for d, theirs in related_runs(config, out, ("preset", "timesteps")):
        evals = load_evals(d)
        if isinstance(theirs.get("timesteps"), int) and theirs["timesteps"] >= config["timesteps"] and len(evals):
            runs.append((int(evals["env_steps"].max()), is_done(d), d))
    return max(runs, key=lambda r: (r[0], r[1]))[2] if runs else run_dir_for(config, out)


def _label(job: dict[str, Any]) -> str:
    return f"{job['method']}-{job['variant']}-s{job['seed']}"


def collect(runs: dict[tuple[str, str, int], Path], bin_steps: int) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(evaluation rows, binned training-episode rows) of the study's runs, keyed (method, variant, seed)."""
    from darom.experiments.runs import load_evals

    evals, train = [], []
    for (method, variant, seed), run in sorted(runs.items()):
        tags = {"method": method, "variant": variant, "seed": seed}
        run_evals = load_evals(run)
        if len(run_evals):
            evals.append(run_evals.assign(**tags))
        curves = run / "curves.csv"
        if not curves.exists():  # a run still training (or interrupted): its newest checkpoint's curves
            from darom.experiments.sac_run import latest_checkpoint

            ckpt = latest_checkpoint(run)
            curves = ckpt / "curves.csv" if ckpt is not None else curves
        if curves.exists():
            c = pd.read_csv(curves)
            c["bin"] = (c["env_steps"] // bin_steps + 1) * bin_steps
            g = c.groupby("bin").agg(episodes=("outcome", "size"),
                                     success=("outcome", lambda o: 100 * (o == "success").mean()),
                                     collision=("outcome", lambda o: 100 * (o == "collision").mean()),
                                     no_merge=("outcome", lambda o: 100 * (o == "no_merge").mean()),
                                     train_return=("train_return", "mean")).reset_index()
            train.append(g.rename(columns={"bin": "env_steps"}).assign(**tags))
    ev = pd.concat(evals, ignore_index=True) if evals else pd.DataFrame()
    tr = pd.concat(train, ignore_index=True) if train else pd.DataFrame()
    return ev, tr


KEY = ["method", "variant", "seed"]


def carry_rows(figures: Path, evals: pd.DataFrame, train: pd.DataFrame, wanted: set[tuple[str, str, int]]
               ) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``evals`` and ``train`` (runs here, ``carried`` False) plus the rows of the earlier files in
    ``figures`` of the ``wanted`` (method, variant, seed) that have no rows here (``carried`` True)."""
    here = {tuple(k) for df in (evals, train) if len(df) for k in df[KEY].itertuples(index=False)}
    out = []
    for df, name in ((evals, "learnability_evals.csv"), (train, "learnability_train.csv")):
        old = pd.read_csv(figures / name) if (figures / name).exists() else pd.DataFrame()
        if len(old):
            keys = list(old[KEY].itertuples(index=False, name=None))
            old = old[[k in wanted and k not in here for k in keys]].assign(carried=True)
        frames = [x for x in (df.assign(carried=False) if len(df) else df, old) if len(x)]
        out.append(pd.concat(frames, ignore_index=True).sort_values(KEY, kind="stable", ignore_index=True)
                   if frames else pd.DataFrame())
    return out[0], out[1]


def summary(evals: pd.DataFrame) -> pd.DataFrame:
    """Held-out success per (method, variant) and env steps: mean, min and max over seeds, seeds counted."""
    if not len(evals):
        return pd.DataFrame()
    g = evals.groupby(["method", "variant", "env_steps"])
    out = g["success_rate"].agg(success_mean="mean", success_min="min", success_max="max", seeds="count")
    out["collision_mean"] = g["collision_rate"].mean()
    out["no_merge_mean"] = g["no_merge_rate"].mean()
    return out.reset_index()


def summary_markdown(table: pd.DataFrame) -> str:
    """Held-out success % per method (rows) and thousand env steps (columns): "mean (min–max, n seeds)"."""
    if not len(table):
        return "No held-out evaluations yet.\n"
    cells = table.assign(cell=[f"{m:.0f} ({lo:.0f}–{hi:.0f}, {n})" for m, lo, hi, n in
                               zip(table["success_mean"], table["success_min"], table["success_max"], table["seeds"])],
                         k=table["env_steps"] // 1000)
    pivot = cells.pivot_table(index=["method", "variant"], columns="k", values="cell", aggfunc="first").fillna("–")
    pivot.columns = [f"{k}k" for k in pivot.columns]
    return ("Held-out success % (mean over training seeds (min–max, seeds evaluated)), by env steps; "
            "written by `scripts/learnability_study.py`.\n\n" + pivot.reset_index().to_markdown(index=False) + "\n")


def _panel_rank(method: str) -> int:
    """A method's place in :data:`PANEL_ORDER` (methods not listed come last)."""
    return PANEL_ORDER.index(method) if method in PANEL_ORDER else len(PANEL_ORDER)


SEEDS_BLOCK = ("<!-- seeds:start -->", "<!-- seeds:end -->")


def seeds_markdown(evals: pd.DataFrame, variant: str = "paper") -> str:
    """Held-out success and collision % per method and thousand env steps, one number per training
    seed ("s0 / s1 / s2", "–" where a seed has not been evaluated that far): the block of
    ``docs/learning_curves.md`` between :data:`SEEDS_BLOCK`'s markers."""
    from darom.agents.methods import get_method

    ev = evals[evals["variant"] == variant] if len(evals) else evals
    if not len(ev):
        return "No held-out evaluations yet.\n"
    seeds = sorted(int(s) for s in ev["seed"].unique())
    ks = sorted(int(k) for k in (ev["env_steps"] // 1000).unique())
    out = []
    for metric, what in (("success_rate", "Success"), ("collision_rate", "Collisions")):
        lines = [f"| {what} % | " + " | ".join(f"{k}k" for k in ks) + " |", "|---|" + "---|" * len(ks)]
        for method, g in sorted(ev.groupby("method"), key=lambda mg: (_panel_rank(mg[0]), mg[0])):
            at = {(int(r.seed), int(r.env_steps // 1000)): getattr(r, metric) for r in g.itertuples()}
            cells = [" / ".join(f"{at[(s, k)]:.0f}" if (s, k) in at else "–" for s in seeds) for k in ks]
            lines.append(f"| {get_method(method).label} | " + " | ".join(cells) + " |")
        out.append("\n".join(lines))
    seeds_txt = " / ".join(f"s{s}" for s in seeds)
    return (f"Held-out success and collision % on the {EVAL_EPISODES} fixed episodes, per training seed "
            f"({seeds_txt}); – : not evaluated that far yet. Written by `scripts/learnability_study.py` "
            "from `figures/learnability_evals.csv`.\n\n" + "\n\n".join(out) + "\n")


def write_seeds_block(page: Path, evals: pd.DataFrame) -> bool:
    """Replace the block between :data:`SEEDS_BLOCK`'s markers of ``page`` (atomic); False if it has none."""
    from darom.utils import atomic_write_text

    text = page.read_text() if page.exists() else ""
    start, end = SEEDS_BLOCK
    if start not in text or end not in text:
        return False
    head, rest = text.split(start, 1)
    atomic_write_text(page, head + start + "\n" + seeds_markdown(evals) + end + rest.split(end, 1)[1])
    return True


def figure(evals: pd.DataFrame, path: Path, road: str) -> None:
    """Held-out success per seed and mean collisions against env steps: one small panel per (method, variant)."""
    from darom.agents.methods import get_method
    from darom.results.plots import fig_heldout_per_method

    def label(method: str, variant: str) -> str:
        m = get_method(method)
        return m.label + ("" if variant == "paper" else f", {variant}")

    if len(evals):  # panels in PANEL_ORDER: the main table's learned rows, then w/o SC and the ablations
        evals = evals.assign(_rank=[_panel_rank(m) for m in evals["method"]]).sort_values(
            ["_rank", "method", "variant", "seed", "env_steps"], kind="stable").drop(columns="_rank")
    labelled = evals.assign(label=[label(m, v) for m, v in zip(evals["method"], evals["variant"])]) if len(evals) \
        else evals
    fig_heldout_per_method(labelled, [path], title=f"Learning curves on Hard, road = {road!r}: {EVAL_EPISODES} "
                           "fixed held-out episodes per evaluation, under the paper's rules")


def main(argv: list[str] | None = None) -> int:
    from darom.experiments.presets import PRESETS

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=PRESETS[PRESET]["timesteps"]["hard"],
                   help="env steps per run (default: laptop's Hard budget)")
    p.add_argument("--eval-freq", type=int, default=5_000, help="env steps between held-out evaluations")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--methods", nargs="+", default=list(METHODS), help="learned methods (darom.agents.methods)")
    p.add_argument("--variants", nargs="+", default=["paper"], choices=list(VARIANTS))
    p.add_argument("--road", default="paper", choices=["paper", "steady"],
                   help="the road the runs drive (darom.scenario.config.ROADS; steady: beyond the paper)")
    p.add_argument("--jobs", type=int, default=9)
    p.add_argument("--out", default=str(ROOT / "runs"),
                   help="root of runs (run_all.sh's default: with --steps equal to laptop's Hard budget, "
                        "the laptop run's Hard runs are the study's)")
    p.add_argument("--figures", default=str(ROOT / "figures"))
    p.add_argument("--docs", default=None,
                   help="page whose per-seed block (between <!-- seeds:start/end --> markers) is rewritten "
                        "(default: docs/learning_curves.md when --figures is the committed figures/; '' for none)")
    p.add_argument("--collect-only", action="store_true", help="only summarise the runs that exist")
    p.add_argument("--carry", action="store_true",
                   help="keep the existing figures' rows of the seeds with no run here (a fresh machine)")
    p.add_argument("--extend", action="store_true",
                   help="grow runs in steps: a new run starts from the final checkpoint of the same run with a "
                        "smaller --steps (darom.experiments.training.shorter_run); such a run equals a resumed one")
    args = p.parse_args(argv)
    if args.steps <= 0 or args.eval_freq <= 0 or args.jobs <= 0 or min(args.seeds) < 0:
        print("error: --steps, --eval-freq and --jobs must be positive and seeds >= 0", file=sys.stderr)
        return 2
    from darom.agents.methods import get_method

    for m in args.methods:
        try:
            if not get_method(m).learned:
                raise ValueError(f"{m!r} is not a learned method")
        except (KeyError, ValueError) as exc:
            print(f"error: --methods {m}: {exc}", file=sys.stderr)
            return 2
    from darom.experiments.runs import resolve_config
    from darom.utils import atomic_write

    jobs = [{"method": m, "variant": v, "seed": s, "steps": args.steps, "eval_freq": args.eval_freq,
             "out": args.out, "extend": args.extend, "road": args.road} for s in args.seeds for m in args.methods for v in args.variants]
    if not args.collect_only:
        from concurrent.futures import as_completed

        from darom.workers import worker_pool

        with worker_pool(args.jobs) as pool:
            futures = {pool.submit(_train, j): j for j in jobs}
            for fut in as_completed(futures):
                j = futures[fut]
                try:
                    print(f"[learnability] done {_label(j)}: {fut.result()}", flush=True)
                except Exception as exc:  # one failed run is reported, the others go on
                    print(f"[learnability] FAILED {_label(j)}: {exc}", flush=True)
    runs = {}
    for j in jobs:
        config = resolve_config(j["method"], "hard", j["seed"], PRESET,
                                overrides=_overrides(j["variant"], j["steps"], j["eval_freq"], j["road"]))
        runs[(j["method"], j["variant"], j["seed"])] = _run_to_collect(config, args.out)
    evals, train = collect(runs, args.eval_freq)
    figures = Path(args.figures)
    if args.carry:
        evals, train = carry_rows(figures, evals, train, set(runs))
    atomic_write(figures / "learnability_evals.csv", lambda tmp: evals.to_csv(tmp, index=False))
    atomic_write(figures / "learnability_train.csv", lambda tmp: train.to_csv(tmp, index=False))
    table = summary(evals)
    atomic_write(figures / "learnability_summary.csv", lambda tmp: table.to_csv(tmp, index=False, float_format="%.1f"))
    atomic_write(figures / "learnability_summary.md", lambda tmp: Path(tmp).write_text(summary_markdown(table)))
    figure(evals, figures / "fig_learnability.png", args.road)
    docs = args.docs if args.docs is not None else \
        (str(ROOT / "docs" / "learning_curves.md") if figures.resolve() == (ROOT / "figures").resolve() else "")
    if docs and args.road == "paper" and write_seeds_block(Path(docs), evals):
        print(f"[learnability] per-seed block of {docs} rewritten")
    print(f"[learnability] {len(evals)} evaluations of {len(runs)} runs -> {figures}/learnability_*.csv, "
          f"fig_learnability.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
