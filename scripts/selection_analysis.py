"""The analysis of the model-selection study (docs/selection_study.md sections 4-5): what each candidate
rule picks in each finished run, and how the pick then does on the fresh episodes.

Reads the cached plays of ``scripts/selection_study.py`` (``<run>/plays/step-<n>-<set>.csv``) and writes
``figures/selection_study/``:

- ``checkpoints.csv``: per run and checkpoint, the tables' metrics (:func:`darom.experiments.metrics.per_seed_metrics`)
  on S[:10], S[:20], S[:50] and F, and whether S[:10] reproduced the run's own ``evals.csv``;
- ``picks.csv``: per run and rule, the checkpoint picked and its fresh-episode metrics, the best
  checkpoint on F and the regret;
- ``rules.csv`` / ``rules.md``: per rule, means over the finished runs (the criterion);
- ``checkpoint_scores.png``: each run's success and collision rates on S[:50] and F against env steps.

Only runs whose every evaluated checkpoint is played on both sets count.
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import pandas as pd

from darom.experiments.metrics import per_seed_metrics
from darom.experiments.selection import ADMISSIBLE, select
from darom.utils import atomic_write, atomic_write_text

NS = (10, 20, 50)
METRICS = ("success_rate", "collision_rate", "no_merge_rate", "avg_return", "avg_velocity", "safety_overrides")
# rule name -> (rule of darom.experiments.selection, selection episodes N it reads)
CANDIDATES: dict[str, tuple[str, int]] = {
    "current": ("return", 10),
    **{f"succ-coll-later-{n}": ("collisions-later", n) for n in NS},
    **{f"succ-coll-earlier-{n}": ("collisions-earlier", n) for n in NS},
    "final": ("final", 10),
}
MISS_POINTS = 10.0  # a pick more than this many points of fresh success below the best checkpoint


def _metrics(rows: pd.DataFrame) -> dict[str, float]:
    m = per_seed_metrics(rows.assign(eval_seed=0)).iloc[0]
    return {k: float(m[k]) for k in METRICS}


def run_dirs(out: Path, methods: list[str], seeds: list[int]) -> list[tuple[str, int, Path]]:
    """(method, seed, run dir) of the study's runs that exist under ``out``."""
    found = []
    for seed in seeds:
        for method in methods:
            for run in sorted((out / method / "hard").glob(f"s{seed}-*")):
                if (run / "evaluated").is_dir():
                    found.append((method, seed, run))
    return found


def _contiguous(plays: Path, stem: str, kind: str, first: int = 0) -> pd.DataFrame | None:
    """The cached chunks of one checkpoint and set, in order, as long as they run on from episode
    ``first`` (``None`` when that chunk is missing); chunks after a gap are not used."""
    frames = []
    while (plays / f"{stem}-{kind}-{first:03d}.csv").exists():
        frames.append(pd.read_csv(plays / f"{stem}-{kind}-{first:03d}.csv"))
        first += len(frames[-1])
    return pd.concat(frames, ignore_index=True) if frames else None


def _from_evals(e: pd.Series, n: int) -> pd.DataFrame:
    """``n`` stand-in episode rows with an in-training evaluation's rates and means (outcome counts exact;
    return and speed carried as means; no per-episode overrides): S[:10] before its replay is played."""
    counts = {o: int(round(float(e[f"{o}_rate"]) * n / 100)) for o in ("success", "collision")}
    outcomes = ["success"] * counts["success"] + ["collision"] * counts["collision"]
    outcomes += ["no_merge"] * (n - len(outcomes))
    return pd.DataFrame({"outcome": outcomes, "return": float(e["avg_return"]), "velocity": float(e["avg_velocity"]),
                         "jerk": float("nan"), "abs_jerk": float("nan"), "merge_time": float("nan"),
                         "safety_overrides": float("nan")})


def checkpoint_rows(method: str, seed: int, run: Path, episodes: int) -> list[dict[str, Any]]:
    """One row per (checkpoint, episode set) of a run: S[:N] for each N of :data:`NS` that every
    checkpoint of the run has played (``min(N, episodes)``), and F on the episodes every checkpoint has.

    :param episodes: episodes per set of the study (S[:10] is the in-training evaluation's first
        ``min(10, episodes)``; before its replay is played, ``evals.csv`` stands in for it)
    """
    evals = pd.read_csv(run / "evals.csv").set_index("env_steps") if (run / "evals.csv").exists() else None
    first = min(10, episodes)
    sets = {}
    for model in sorted((run / "evaluated").glob("step-*.zip")):
        step = int(model.stem.split("-")[1])
        f = _contiguous(run / "plays", model.stem, "fresh")
        s = _contiguous(run / "plays", model.stem, "selection")
        replayed = s is not None
        if s is None and evals is not None and step in evals.index:  # S[:10] = the run's own evaluation
            rest = _contiguous(run / "plays", model.stem, "selection", first)
            s = pd.concat([_from_evals(evals.loc[step], first), *([rest] if rest is not None else [])],
                          ignore_index=True)
        if f is not None and s is not None:
            sets[step] = (s, f, replayed)
    if not sets:
        return []
    n_s, n_f = min(len(v[0]) for v in sets.values()), min(len(v[1]) for v in sets.values())
    rows = []
    for step, (s, f, replayed) in sets.items():
        replay = float("nan")
        if replayed and evals is not None and step in evals.index:
            m = _metrics(s.iloc[:first])
            replay = float(all(math.isclose(m[k], float(evals.loc[step, k]), rel_tol=1e-9, abs_tol=1e-9)
                               for k in ("success_rate", "collision_rate", "avg_return")))
        base = {"method": method, "seed": seed, "env_steps": step, "s0_replayed": replayed,
                "replay_matches_evals": replay}
        for n in NS:
            if n_s >= min(n, episodes):
                rows.append({**base, "set": f"S{n}", "episodes": min(n, episodes), **_metrics(s.iloc[:n])})
        rows.append({**base, "set": "F", "episodes": n_f, **_metrics(f.iloc[:n_f])})
    return rows


def picks(ckpts: pd.DataFrame, expected_steps: list[int]) -> pd.DataFrame:
    """Per finished run and candidate rule: the pick, its fresh metrics, the run's best on F, the regret."""
    out = []
    for (method, seed), g in ckpts.groupby(["method", "seed"], sort=False):
        if sorted(g["env_steps"].unique()) != expected_steps:
            continue  # not every checkpoint played yet
        fresh = g[g["set"] == "F"].set_index("env_steps")
        best = float(fresh["success_rate"].max())
        for name, (rule, n) in CANDIDATES.items():
            rows = g[g["set"] == f"S{n}"].to_dict("records")
            if len(rows) != len(expected_steps):
                continue  # S[:n] not played yet
            step = int(select(rows, rule)["env_steps"])
            f = fresh.loc[step]
            out.append({"method": method, "seed": seed, "rule": name, "admissible": rule in ADMISSIBLE,
                        "selection_episodes": int(rows[0]["episodes"]), "fresh_episodes": int(f["episodes"]),
                        "picked_steps": step, **{f"fresh_{k}": float(f[k]) for k in METRICS},
                        "best_fresh_success": best, "best_steps": ",".join(
                            str(s) for s in fresh.index[fresh["success_rate"] == best]),
                        "regret": best - float(f["success_rate"]),
                        "miss": best - float(f["success_rate"]) > MISS_POINTS})
    return pd.DataFrame(out)


def summary(p: pd.DataFrame) -> pd.DataFrame:
    g = p.groupby("rule", sort=False)
    return pd.DataFrame({"admissible": g["admissible"].first(), "runs": g.size(),
                         "selection_episodes": g["selection_episodes"].min(), "fresh_episodes": g["fresh_episodes"].min(),
                         "mean_fresh_success": g["fresh_success_rate"].mean(),
                         "mean_regret": g["regret"].mean(), "max_regret": g["regret"].max(),
                         "mean_fresh_collision": g["fresh_collision_rate"].mean(),
                         "misses": g["miss"].sum().astype(int)}).reset_index()


def _scores(ckpts: pd.DataFrame) -> pd.DataFrame:
    """Success and collision (%) per run and checkpoint on S[:10], S[:50] and F, one column each."""
    t = ckpts[ckpts["set"].isin(["S10", "S50", "F"])].pivot_table(
        index=["method", "seed", "env_steps"], columns="set", values=["success_rate", "collision_rate"], sort=False)
    t.columns = [f"{'success' if k == 'success_rate' else 'collision'} {set_}" for k, set_ in t.columns]
    return t.round(0).reset_index()


def plot(ckpts: pd.DataFrame, p: pd.DataFrame, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = list(ckpts.groupby(["method", "seed"], sort=False).groups)
    cols = min(4, len(runs))
    rows = -(-len(runs) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.4 * rows), squeeze=False, sharey=True)
    for ax, (method, seed) in zip(axes.flat, runs):
        g = ckpts[(ckpts["method"] == method) & (ckpts["seed"] == seed)]
        s_set = max((x for x in g["set"].unique() if x.startswith("S")), key=lambda x: int(x[1:]))
        for set_, colour in ((s_set, "tab:blue"), ("F", "tab:orange")):
            d = g[g["set"] == set_].sort_values("env_steps")
            n = int(d["episodes"].min())
            label = f"selection S[:{n}]" if set_ != "F" else f"fresh F[:{n}]"
            ax.plot(d["env_steps"], d["success_rate"], "-o", color=colour, label=f"success, {label}")
            ax.plot(d["env_steps"], d["collision_rate"], "--x", color=colour, label=f"collision, {label}")
        later = f"succ-coll-later-{s_set[1:]}"
        for rule, marker in (("current", "v"), (later, "^"), ("final", "s")):
            q = p[(p["method"] == method) & (p["seed"] == seed) & (p["rule"] == rule)] if len(p) else p
            if len(q):
                ax.plot(q["picked_steps"], q["fresh_success_rate"] + 4, marker, color="k", ms=7,
                        fillstyle="none", label=f"pick: {rule}")
        ax.set_title(f"{method}, seed {seed} (Hard)", fontsize=10)
        ax.set_xlabel("env steps of the checkpoint")
        ax.set_ylim(-5, 110)
        ax.grid(alpha=0.3)
    for ax in axes[:, 0]:
        ax.set_ylabel("rate of episodes (%)")
    for ax in list(axes.flat)[len(runs):]:
        ax.axis("off")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    wide = cols >= 3
    fig.legend(handles, labels, loc="lower center", ncol=4 if wide else 2, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, (0.12 if wide else 0.3) / rows, 1, 1))
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    plt.close(fig)


def analyse(args: argparse.Namespace) -> None:
    out, figures = Path(args.out), Path(args.figures)
    found = run_dirs(out, args.methods, args.seeds)
    rows = [r for method, seed, run in found for r in checkpoint_rows(method, seed, run, args.episodes)]
    if not rows:
        raise ValueError(f"no played checkpoints under {out}: run scripts/selection_study.py run first")
    ckpts = pd.DataFrame(rows)
    freq = int(args.eval_freq or 5000)
    steps = int(args.steps or 20000)
    p = picks(ckpts, list(range(freq, steps + 1, freq)))
    atomic_write(figures / "checkpoints.csv", lambda tmp: ckpts.round(3).to_csv(tmp, index=False))
    print(f"{len(found)} runs with plays, {ckpts.groupby(['method', 'seed']).ngroups} with a checkpoint played, "
          f"{p.groupby(['method', 'seed']).ngroups if len(p) else 0} finished")
    bad = ckpts[ckpts["replay_matches_evals"] == 0.0]
    if len(bad):
        print(f"warning: S[:10] differs from evals.csv at {len(bad) // (len(NS) + 1)} checkpoints")
    if len(p):
        s = summary(p)
        atomic_write(figures / "picks.csv", lambda tmp: p.round(3).to_csv(tmp, index=False))
        atomic_write(figures / "rules.csv", lambda tmp: s.round(3).to_csv(tmp, index=False))
        md = ["# Selection study: the candidate rules on the finished runs", "",
              f"Runs: {', '.join(f'{m} s{sd}' for m, sd in p.groupby(['method', 'seed'], sort=False).groups)}. "
              "Fresh success / collision of the picked checkpoint (%, 50 fresh episodes), regret = best "
              f"checkpoint's fresh success minus the pick's (points), misses = runs with regret > {MISS_POINTS:g}.", "",
              s.round(1).to_markdown(index=False), "",
              "## Picks per run", "",
              p.pivot_table(index=["method", "seed"], columns="rule", values="picked_steps", sort=False)
              .astype("Int64").reset_index().to_markdown(index=False), "",
              "## Checkpoint scores (success / collision %, on S[:10], S[:50] where played, and F)", "",
              _scores(ckpts).to_markdown(index=False), ""]
        atomic_write_text(figures / "rules.md", "\n".join(md))
        print(s.round(1).to_string(index=False))
    plot(ckpts, p, figures / "checkpoint_scores.png")
    print(f"wrote {figures}")
