"""The sequential campaign: ``python -m darom settle --preset P`` (issue 35, item 4).

From the decisions so far (the per-seed scores ``run_scores_*.csv`` of the figures folder, read by
:func:`darom.results.claims.read_scores` and decided by :func:`darom.results.sequential.decide` at the
preset's interims, :func:`darom.results.claims.preset_interims`), :func:`open_needs` lists, per claim
still pending or open, the Hard rows (method, delay profile) of the comparisons that are not decided
and the n of the next interim; a decided comparison has stopped, so its rows need nothing more (unless
an undecided one reads them too). :func:`row_targets` turns that into seeds ``0..n-1`` per row (never
beyond ``max_seeds``), and :func:`plan_work` into grid calls (:func:`darom.experiments.grid.plan`, which
only reads): the training runs still missing and the evaluation chunks still to play.

:func:`settle` runs them (:func:`darom.experiments.grid.run_grid` with explicit seeds, Hard only,
cached, resumable, archived in ``figures/<preset>-episodes`` as ``run_all.sh`` does), writes every
table and the claims (:func:`darom.results.interim.write_interim`, into a staging folder whose files
are then copied over the figures folder, so the notebooks' other tables stay) and the README's blocks
(:func:`darom.results.report.update_readme`), and goes on to the next interim until every claim is
decided or at its last interim, the seeds reach ``max_seeds``, or the compute budget ``hours`` is
spent. A killed call loses only the runs in flight (they resume from their last checkpoint).

Compute is estimated from the measured runs (:func:`minutes_per_run`, ``figures/compute_training.csv``);
wall hours are that sum over ``jobs`` runs at a time. ``--tables-only`` trains nothing and writes.
"""
from __future__ import annotations

import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence, TextIO

import pandas as pd

from darom.experiments.compute import TRAINING_FILE, as_flag
from darom.results import claims as C
from darom.results.folders import SCRATCH_PRESETS, check_own, preset_folders
from darom.results.sequential import decide
from darom.results.settling import held_rows, seeds_held
from darom.validation import check_output_dir

Row = tuple[str, str]  # (method, delay profile) of a Hard table row
KIND = {"main": "main", "ablation": "ablation", "ablation_sc": "ablation_sc", "profiles": "delay_profiles"}
COMPUTE_FILE = Path("figures") / TRAINING_FILE  # the measured training runs (python -m darom compute)
CARRY = {"laptop": Path("figures") / "laptop-2026-12-17"}  # rows kept until the campaign evaluates them (interim)
# what write_interim writes and settle publishes (its interim.json names this machine's runs: it stays in staging)
WRITTEN = ("table_*", "run_scores_*", "fig_reliable_*", "fig_run_scores_*")


@dataclass
class Need:
    """What one claim needs: its verdict now, the n of its next interim (``None``: nothing) and the rows."""

    claim: int
    verdict: str
    n: int | None
    rows: list[Row] = field(default_factory=list)
    seeds: int | None = None  # inconclusive: the seeds per row a decision would need (power 0.8)


def open_needs(scores: pd.DataFrame, preset: str, claims: Sequence[int] = tuple(C.STATEMENTS)) -> list[Need]:
    """Per claim, the rows its undecided comparisons read (:func:`darom.results.claims.open_rows`, the rule the
    claims table's "To settle" column states) and the n of the next interim.

    :param scores: per-seed scores (:func:`darom.results.claims.read_scores`)
    :param preset: whose interims (:func:`darom.results.claims.preset_interims`)
    :param claims: the claims to settle
    """
    interims = C.preset_interims(preset)
    out = []
    for claim in claims:
        made = [C.comparison(s, scores) for s in C.claim_specs(claim)]
        if any(isinstance(m, str) for m in made):  # rows missing or not of independent seeds: all of them
            out.append(Need(claim, f"pending (first interim at n = {interims[0]})", interims[0],
                            C.open_rows(claim, None)))
            continue
        d = decide(made, interims, C.ALPHA, C.POWER, C.EXACT_LIMIT, C.PERMUTATIONS)
        if d.look is None:
            out.append(Need(claim, d.verdict, interims[0], C.open_rows(claim, d)))
        elif d.verdict.startswith(C.OPEN_):
            out.append(Need(claim, d.verdict, interims[d.look], C.open_rows(claim, d)))
        else:
            out.append(Need(claim, d.verdict, None, [], d.seeds))
    return out


def row_targets(needs: Sequence[Need], max_seeds: int | None = None) -> dict[Row, int]:
    """The training seeds each row needs (the largest n any claim asks of it), at most ``max_seeds``."""
    targets: dict[Row, int] = {}
    for need in needs:
        for row in need.rows:
            n = need.n if max_seeds is None else min(need.n, max_seeds)
            targets[row] = max(targets.get(row, 0), n)
    return targets


@dataclass
class Group:
    """One grid call: a table, its methods and profiles, seeds ``0..n-1``, Hard only."""

    table: str
    n: int
    methods: list[str]
    profiles: list[str]


def groups(targets: dict[Row, int], scores: pd.DataFrame | None) -> list[Group]:
    """The grid calls that bring each row to its target (rows that hold seeds ``0..n-1`` in ``scores`` already
    need none; ``scores=None``: every row), in table order, then n, then method order of the claims."""
    out: dict[tuple[str, int], Group] = {}
    for (method, profile), n in targets.items():
        if scores is not None and seeds_held(scores, (method, profile))[:n] == list(range(n)):
            continue
        table = C._table(method, profile)
        g = out.setdefault((table, n), Group(table, n, [], []))
        g.methods += [method] if method not in g.methods else []
        g.profiles += [profile] if profile not in g.profiles else []
    order = list(KIND)
    return [out[k] for k in sorted(out, key=lambda k: (order.index(k[0]), k[1]))]


def minutes_per_run(compute: pd.DataFrame | None, method: str, difficulty: str, steps: int) -> float | None:
    """Estimated wall minutes of a training run of ``steps`` env steps: ``steps`` over the median measured
    env steps per wall second of the method's finished runs of ``difficulty`` (its variant without ``-sc``,
    else every run of ``difficulty``), from ``compute_training.csv``; ``None`` without a measurement."""
    if compute is None or compute.empty or "steps_per_wall_s" not in compute:
        return None
    done = compute[as_flag(compute["complete"]) & (compute["difficulty"] == difficulty)
                   & (compute["steps_per_wall_s"] > 0)]
    for sel in (done[done["method"] == method], done[done["method"] == method.removesuffix("-sc")], done):
        if not sel.empty:
            return steps / float(sel["steps_per_wall_s"].median()) / 60.0
    return None


def read_compute(path: str | os.PathLike = COMPUTE_FILE) -> pd.DataFrame | None:
    """The measured training runs (``compute_training.csv``), or ``None`` when there is none."""
    return pd.read_csv(path) if Path(path).is_file() else None


@dataclass
class Work:
    """What the next interim needs: per group its plan's new training runs and chunks, with estimates."""

    groups: list[Group]
    trainings: list[dict[str, Any]]  # method, seed, run_dir, minutes (None: no measurement)
    chunks: int
    rows: list[str]

    def minutes(self) -> float:
        """Estimated wall minutes of the training runs, one at a time (unmeasured ones count 0)."""
        return float(sum(t["minutes"] or 0.0 for t in self.trainings))


def plan_work(gs: Sequence[Group], preset: str, runs: str | os.PathLike, overrides: dict[str, Any] | None,
              archive: str | os.PathLike | None, compute: pd.DataFrame | None) -> Work:
    """The training runs and evaluation chunks of the grid calls ``gs`` that are not done (reads only)."""
    from darom.experiments.grid import plan
    from darom.experiments.presets import resolve_preset, steps_for

    cfg = resolve_preset(preset, overrides)  # the same resolution the grid's plan makes
    seen: dict[str, dict[str, Any]] = {}
    chunks, rows = 0, []
    for g in gs:
        p = plan([g.table], preset, list(range(g.n)), runs, overrides, profiles={KIND[g.table]: g.profiles},
                 archive=archive, methods=g.methods, difficulties=["hard"])
        for t in p.trainings:
            j = t.job
            if j["run_dir"] not in seen:
                seen[j["run_dir"]] = {"method": j["method"], "seed": int(j["seed"]), "run_dir": j["run_dir"],
                                      "minutes": minutes_per_run(compute, j["method"], "hard",
                                                                 steps_for(cfg, j["method"], "hard"))}
        restored = {j["path"] for j in p.to_restore}  # the archive gives these: copied, not played
        chunks += sum(1 for r in p.rows for c in r.chunks
                      if c.job["path"] not in restored and not Path(c.job["path"]).exists())
        rows += [f"{r.id[5:]} n = {g.n}" for r in p.rows if not r.cached]
    trainings = sorted(seen.values(), key=lambda t: (t["method"], t["seed"]))
    return Work(list(gs), trainings, chunks, rows)


def _fmt_minutes(minutes: float, jobs: int) -> str:
    return f"{minutes / 60:.1f} h of training ({minutes / 60 / jobs:.1f} h wall at {jobs} at a time)"


def describe(needs: Sequence[Need], work: Work, jobs: int, compute_source: str) -> list[str]:
    """What is open, what the next interim needs and its estimated compute, as lines."""
    lines = []
    for need in needs:
        rows = ", ".join(f"{m}{'' if p == 'uniform' else '/' + p}" for m, p in need.rows)
        lines.append(f"claim {need.claim}: {need.verdict}" + (f"; needs n = {need.n} of {rows}" if need.n else "")
                     + (f"; a decision needs about n = {need.seeds} seeds per row (beyond the design)"
                        if need.seeds else ""))
    by_method: dict[str, list[int]] = {}
    each: dict[str, float | None] = {}
    for t in work.trainings:
        by_method.setdefault(t["method"], []).append(t["seed"])
        each[t["method"]] = t["minutes"]
    unmeasured = sorted(m for m, v in each.items() if v is None)
    lines.append(f"{len(work.trainings)} Hard training runs to train"
                 + (": " + "; ".join(f"{m} seeds {' '.join(map(str, s))}"
                                     + (f" (~{each[m]:.{0 if each[m] >= 10 else 1}f} min each)" if each[m] is not None else "")
                                     for m, s in by_method.items()) if by_method else ""))
    lines.append(f"{len(work.rows)} Hard row evaluations to merge, {work.chunks} evaluation chunks to play "
                 "(the rest come from the archive)")
    lines.append(f"estimated compute: {_fmt_minutes(work.minutes(), jobs)}, from {compute_source} (median "
                 "measured env steps per second of the method on Hard)"
                 + (f"; unmeasured: {', '.join(unmeasured)}" if unmeasured else ""))
    return lines


def _check(preset: str, jobs: Any, backend: str, max_seeds: Any, hours: Any, claims: Sequence[int]) -> None:
    from darom.experiments.grid import BACKENDS
    from darom.experiments.presets import get_preset
    from darom.validation import check_choice

    get_preset(preset)
    C.preset_interims(preset)
    check_choice("--backend", backend, tuple(BACKENDS))
    for name, value in (("--jobs", jobs), ("--max-seeds", max_seeds)):
        if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
            raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    if hours is not None and (isinstance(hours, bool) or not isinstance(hours, (int, float)) or not hours > 0):
        raise ValueError(f"--hours must be a number of hours > 0, got {hours!r}")
    bad = [c for c in claims if c not in C.STATEMENTS]
    if bad or not claims:
        raise ValueError(f"unknown claim {bad[0] if bad else claims!r}; allowed: {', '.join(map(str, C.STATEMENTS))}")


def defaults(preset: str) -> dict[str, Any]:
    """Where ``settle`` reads and writes for ``preset`` (as ``run_all.sh``): its folders (relative
    :func:`darom.results.folders.preset_folders`), the archive ``figures/<preset>-episodes`` (smoke: none) and the
    earlier run whose rows are carried until the campaign evaluates them (:data:`CARRY`; ``None`` if absent)."""
    outputs = Path(os.environ.get("DAROM_OUTPUTS", "outputs")) / preset
    own, carry = preset_folders(preset, Path("."), outputs), CARRY.get(preset)
    return {"figures": own.figures, "readme": own.readme, "tutorials": own.tutorials, "staging": outputs / "settle",
            "archive": None if preset in SCRATCH_PRESETS else Path("figures") / f"{preset}-episodes",
            "carry": carry if carry is not None and (carry / "interim.json").is_file() else None}


def write_results(preset: str, runs: str | os.PathLike, figures: str | os.PathLike, where: dict[str, Any],
                  readme: str | os.PathLike | None, overrides: dict[str, Any] | None = None,
                  archive: str | os.PathLike | None = None) -> dict[str, Any]:
    """Every table, the per-seed scores and the claims of the rows evaluated (:func:`darom.results.interim.write_interim`;
    rows not evaluated yet carried from ``where["carry"]``, marked), written in ``where["staging"]`` (the folders of
    :func:`defaults`) and copied over ``figures`` (its other files stay) with the compute behind them
    (:func:`darom.experiments.compute.write_compute`), then the README's blocks (:func:`darom.results.report.update_readme`;
    for the headline preset also ``docs/results.md``'s and the strip plot, :func:`darom.results.pages.update_docs`)."""
    from darom.experiments.compute import write_compute
    from darom.results.interim import write_interim
    from darom.results.report import update_readme
    from darom.utils import atomic_write

    result = write_interim(preset, runs, where["staging"], overrides, carry=where["carry"])
    figures = Path(figures)
    figures.mkdir(parents=True, exist_ok=True)
    for pattern in WRITTEN:
        for f in sorted(Path(where["staging"]).glob(pattern)):
            atomic_write(figures / f.name, lambda tmp, f=f: shutil.copyfile(f, tmp))
    write_compute(preset, runs, archive, figures, C.preset_interims(preset))
    if readme is not None:
        readme = Path(readme)
        if not readme.exists():  # a scratch README (smoke): the package's, whose blocks are then rewritten
            source = Path(__file__).resolve().parents[2] / "README.md"
            if source.is_file():
                readme.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(source, readme)
        if readme.exists():
            update_readme(readme, figures, preset, where["tutorials"])
    return result


def settle(preset: str, figures: str | os.PathLike | None = None, runs: str | os.PathLike = "runs",
           archive: str | os.PathLike | None | bool = True, readme: str | os.PathLike | None | bool = True,
           jobs: int = 1, backend: str = "local", address: str | None = None, max_seeds: int | None = None,
           hours: float | None = None, dry_run: bool = False, claims: Sequence[int] = tuple(C.STATEMENTS),
           overrides: dict[str, Any] | None = None, compute: str | os.PathLike = COMPUTE_FILE,
           log: TextIO | None = None, tables_only: bool = False) -> dict[str, Any]:
    """Bring the open claims to their next interims: plan, train, evaluate, write (module docstring).

    :param preset: a name of :data:`darom.experiments.presets.PRESETS`
    :param figures: the folder of the decisions so far and of the tables written (default :func:`defaults`)
    :param runs: the run folder of the grid
    :param archive: the archive of evaluation chunks (``True``: the preset's default; ``None``/``False``: none)
    :param readme: the README whose blocks are rewritten (``True``: the default; ``None``/``False``: none)
    :param jobs: training runs (and chunks) at a time
    :param backend: ``local`` or ``ray`` (:func:`darom.experiments.grid.run_grid`)
    :param max_seeds: never more training seeds per row (default: the last interim's n)
    :param hours: stop scheduling new training runs once their estimated wall hours would exceed this
    :param dry_run: print what the next interim needs and its estimated compute; write nothing
    :param claims: the claims to settle (default: all)
    :param overrides: preset keys to change (``--set``), as the grid's
    :param compute: the measured training runs the estimates come from
    :param log: where progress lines go (default stderr)
    :param tables_only: train nothing: the archive's rows back, the trained rows evaluated, everything written
    :return: what was trained and evaluated, what is still open (``open``) and its estimate (``lines``)
    """
    import math
    import sys
    from darom.experiments.grid import run_grid
    from darom.experiments.presets import get_preset

    claims = tuple(claims)
    _check(preset, jobs, backend, max_seeds, hours, claims)
    where = defaults(preset)
    figures = Path(figures) if figures is not None else where["figures"]
    archive = where["archive"] if archive is True else (archive or None)
    readme = where["readme"] if readme is True else (readme or None)
    if not dry_run:  # a folder of another preset's results, or a bad archive: refused before any work
        check_own(preset, figures=figures, readme=readme)
        if archive is not None:
            check_output_dir(archive, "--archive (the folder of evaluation chunks)")
    interims = C.preset_interims(preset)
    cap = max_seeds if max_seeds is not None else interims[-1]
    table = read_compute(compute)
    source = str(compute) if table is not None else f"no measured runs ({compute} is missing)"
    log = log or sys.stderr

    def grid(g: Group, trained_only: bool = False) -> dict[str, Any]:  # one group's grid call, Hard only
        return run_grid([g.table], preset, list(range(g.n)), backend, address, jobs, runs, overrides, log=log,
                        profiles={KIND[g.table]: tuple(g.profiles)}, archive=archive, methods=g.methods,
                        difficulties=["hard"], trained_only=trained_only)

    def say(msg: str) -> None:
        print(f"[settle] {msg}", file=log, flush=True)

    def look() -> tuple[list[Need], list[Group], Work]:
        scores = C.read_scores(figures)
        needs = open_needs(scores, preset, claims)
        gs = groups(row_targets(needs, cap), scores)
        return needs, gs, plan_work(gs, preset, runs, overrides, archive, table)

    needs, gs, work = look()
    if dry_run:
        lines = describe(needs, work, jobs, source)
        return {"preset": preset, "dry_run": True, "lines": lines, "training_runs": work.trainings,
                "rows": work.rows, "estimated_wall_h": round(work.minutes() / 60 / jobs, 2)}
    budget = math.inf if hours is None else hours * 60.0 * jobs  # minutes of training, all jobs together
    spent, trained, evaluated, failed, deferred, seen = 0.0, 0, 0, {}, [], None
    if archive is not None and (gs or tables_only):  # every committed row back from the archive: tables whole
        held = held_rows(C.read_scores(figures), len(get_preset(preset)["train_seeds"]))
        run_grid(list(KIND), preset, backend=backend, address=address, jobs=jobs, out=runs, overrides=overrides,
                 log=log, trained_only=True, archive=archive)
        for g in groups(held, None):  # that merged the preset's seeds: rows held at more are merged at theirs again
            grid(g, trained_only=True)
    if tables_only:  # the rows of the next interim whose runs are all trained here (or archived), then the tables
        for g in gs:
            evaluated += grid(g, trained_only=True)["evaluation"]["done"]
        write_results(preset, runs, figures, where, readme, overrides, archive)
        gs = []
    while gs:
        state = ([t["run_dir"] for t in work.trainings], work.rows)
        if state == seen:
            say("no progress since the last round (see the failures above); stopping")
            break
        seen = state
        new = {t["run_dir"]: t for t in work.trainings}
        runnable = []
        for g in gs:  # a method's new runs are scheduled only if all of them fit the budget
            keep = []
            for m in g.methods:
                mine = [t for t in new.values() if t["method"] == m and int(t["seed"]) < g.n]
                cost = sum(t["minutes"] or 0.0 for t in mine)
                if mine and spent + cost > budget:
                    deferred += [f"{m} seeds {' '.join(str(t['seed']) for t in mine)}"]
                    continue
                spent += cost
                for t in mine:
                    new.pop(t["run_dir"])
                keep.append(m)
            if keep:
                runnable.append(Group(g.table, g.n, keep, g.profiles))
        if not runnable:
            break
        say(f"next interim: {len(work.trainings)} training runs, {len(work.rows)} rows; running "
            + "; ".join(f"{g.table} {','.join(g.methods)} seeds 0-{g.n - 1}" for g in runnable))
        for g in runnable:
            r = grid(g)
            trained += r["training"]["done"]
            evaluated += r["evaluation"]["done"]
            failed.update(r["failed_runs"])
        write_results(preset, runs, figures, where, readme, overrides, archive)
        if failed or deferred:
            break
        needs, gs, work = look()
    needs = open_needs(C.read_scores(figures), preset, claims)  # what is still open, past --max-seeds too
    final = plan_work(groups(row_targets(needs), C.read_scores(figures)), preset, runs, overrides, archive, table)
    lines = describe(needs, final, jobs, source)
    if tables_only:
        lines.insert(0, f"--tables-only: nothing trained, {evaluated} rows evaluated, tables written to {figures}")
    elif trained == 0 and evaluated == 0:
        lines.insert(0, "nothing trained or evaluated: the work this call can do is done"
                     + (f" (what is left needs more than --max-seeds {cap})" if final.trainings and not deferred
                        else ""))
    if deferred:
        lines.append(f"--hours {hours:g}: not scheduled (a later call continues): {'; '.join(deferred)}")
    if failed:
        lines.append(f"{len(failed)} runs failed: " + "; ".join(f"{k}: {v}" for k, v in failed.items()))
    return {"preset": preset, "dry_run": False, "trained": trained, "evaluated": evaluated, "failed": failed,
            "deferred": deferred, "open": {n.claim: n.verdict for n in needs}, "lines": lines,
            "estimated_wall_h": round(final.minutes() / 60 / jobs, 2), "figures": str(figures)}
