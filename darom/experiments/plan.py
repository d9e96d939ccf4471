"""The plan of a grid: which training runs and evaluation chunks some tables need, and which of them
are already done (:func:`plan`). It decides and reads; it never writes: running the plan is
:mod:`darom.experiments.grid`'s, and copying to and from the archive is listed in the plan for it.

The preset is resolved once (:func:`darom.experiments.presets.resolve_preset`) into the config every
run and chunk receives. A training run with ``done.json`` under today's key
(:mod:`darom.experiments.keys`) is *cached*, and so is an evaluation whose ``summary.json`` holds the
same key (its ``provenance``: data, code, versions, part of the chunk folder's hash too); a stored key
that is not today's adds one line to ``Plan.notes`` and the work is done again. An evaluation is cut
into *chunks* (episodes ``[a, b)`` of one evaluation seed, one task each, under
``<row>/chunks/<key hash>/``), each after the training run it needs.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

TABLES = {"main": "main", "ablation": "ablation", "ablation_sc": "ablation_sc", "profiles": "delay_profiles",
          "delay_profiles": "delay_profiles"}  # ablation_sc: the ablations with the safety controller (claim 4)


@dataclass
class Task:
    """One unit of work: a training run or an evaluation chunk."""

    id: str
    kind: str  # "train" or "eval"
    job: dict[str, Any]
    deps: tuple[str, ...] = ()
    row: str | None = None  # the evaluation row of a chunk


@dataclass
class Row:
    """One evaluation of a table row (one :func:`darom.experiments.evaluation.evaluate` call)."""

    id: str
    key: dict[str, Any]
    out: Path
    cached: bool
    chunks: list[Task] = field(default_factory=list)
    partial: bool = False  # a seed is neither trained nor archived (``trained_only``): chunks run, no merge
    note: str | None = None  # archived episodes of another key stand in (``accept_archived``): says so


@dataclass
class Plan:
    """The work of a grid: what to train, what to play, what is cached, what the archive gives and takes."""

    trainings: list[Task]
    cached_trainings: list[str]
    rows: list[Row]
    skipped: list[str] = field(default_factory=list)  # training runs and rows left out (``trained_only``)
    archived: list[str] = field(default_factory=list)  # training runs no chunk needs, their record archived
    records: list[str] = field(default_factory=list)  # finished run folders whose records go to the archive
    to_store: list[dict[str, Any]] = field(default_factory=list)  # chunk jobs played here, for the archive
    to_restore: list[dict[str, Any]] = field(default_factory=list)  # chunk jobs the archive holds
    notes: list[str] = field(default_factory=list)  # one line per run or row whose stored key is not today's


def parse_tables(tables: str | Sequence[str]) -> list[str]:
    """Table names (``main``, ``ablation``, ``profiles``) -> table kinds of :func:`darom.experiments.jobs.table_cells`."""
    names = [t.strip() for t in (tables.split(",") if isinstance(tables, str) else tables) if t.strip()]
    bad = [t for t in names if t not in TABLES]
    if bad or not names:
        raise ValueError(f"unknown table {', '.join(bad) or repr(tables)}; allowed: main, ablation, ablation_sc, "
                         "profiles")
    return list(dict.fromkeys(TABLES[t] for t in names))


def parse_methods(methods: str | Sequence[str] | None) -> set[str] | None:
    """``"a,b"`` or a list -> a set of method names (``None``: every method); unknown names raise ``ValueError``."""
    from darom.agents.methods import METHODS

    if methods is None:
        return None
    names = [m.strip() for m in (methods.split(",") if isinstance(methods, str) else methods) if m.strip()]
    bad = [m for m in names if m not in METHODS]
    if bad or not names:
        raise ValueError(f"unknown method {', '.join(bad) or repr(methods)}; allowed: {', '.join(METHODS)}")
    return set(names)


def row_id(method: str, difficulty: str, profile: str) -> str:
    """A table row's id: the name of its evaluation in a plan (``eval M/D/P``)."""
    return f"eval {method}/{difficulty}/{profile}"


def _default_profiles(kind: str) -> tuple[str, ...]:
    from darom.delay import PROFILES

    return tuple(PROFILES) if kind == "delay_profiles" else ("uniform",)


def plan(tables: str | Sequence[str], preset: str | dict[str, Any], seeds: Sequence[int] | None = None,
         out: str | os.PathLike = "runs", overrides: dict[str, Any] | None = None, chunk_episodes: int = 50,
         profiles: dict[str, Sequence[str]] | None = None, trained_only: bool = False,
         archive: str | os.PathLike | None = None, methods: Sequence[str] | None = None,
         accept_archived: bool | None = None, difficulties: Sequence[str] | None = None) -> Plan:
    """List the work of a grid and what of it is cached. It only reads (the run folder, the archive):
    what is to be copied to and from the archive is listed in the plan (:func:`darom.experiments.grid.sync_archive`
    copies it). The preset is resolved once (:func:`darom.experiments.presets.resolve_preset`) and every run
    and evaluation receives that resolution.

    A finished run, a played chunk or an archived one is reused only when its whole key
    (:mod:`darom.experiments.keys`) is today's; each one that is not adds one line to ``Plan.notes``
    naming what differs, and is trained or played again.

    :param tables: e.g. ``"main,ablation,profiles"``
    :param preset: a preset's name, or a preset resolved once (then ``seeds`` and ``overrides`` are in it)
    :param seeds: training seeds (default: the preset's ``train_seeds``)
    :param chunk_episodes: evaluation episodes per task
    :param profiles: evaluation delay profiles per grid kind (default: all five for ``profiles``, else uniform)
    :param trained_only: train nothing: a training run that is neither finished nor reusable (an
        equivalent finished run, :func:`darom.experiments.runs.equivalent_run`, which its task only links) is
        skipped, and so is every row that needs it (``Plan.skipped``): such a row is ``partial``, the
        chunks of its other seeds run (and are kept), it is not merged; the rest is evaluated
    :param archive: a folder of evaluation chunks (:mod:`darom.experiments.archive`): every chunk file of the
        run folder is to go there (``Plan.to_store``), and a missing one it holds is to come from there
        (``Plan.to_restore``); a seed whose chunks are all there needs no training run. Finished runs'
        records (curves, evaluations) are to go there too (``Plan.records``), and a training run that no
        chunk needs and whose record is there is left out (``Plan.archived``): its figures read the record
    :param methods: only these methods' training runs and rows (default: every method of the tables)
    :param accept_archived: an archived chunk or record whose key is not today's (or that predates complete
        keys) stands in anyway; the rows it feeds carry a note saying so (``Row.note``, ``archived_note`` of
        their summaries, printed under every table); ``None``: ``$DAROM_ACCEPT_ARCHIVED`` = 1
    :param difficulties: only these difficulties' training runs and rows (default: every one of the tables;
        ``python -m darom settle`` asks for ``["hard"]``, where the claims are)
    """
    from darom.experiments.archive import archived_record, legacy_run_name, lookup, read_chunk
    from darom.experiments.evaluation import cached_summary, evaluation_key
    from darom.experiments.jobs import evaluation_jobs, training_jobs
    from darom.experiments.keys import archived_note
    from darom.experiments.presets import resolve_preset
    from darom.experiments.runs import (equivalent_run, is_done, read_done, run_dir_for, sibling_difference, stale,
                                        stale_line)
    from darom.utils import config_hash

    from darom.experiments.keys import accepting
    from darom.experiments.played import MissingCheckpoint, played, played_record, table_rule

    accept_archived = accepting(accept_archived)
    resolved = resolve_preset(preset, overrides, seeds)
    rule = table_rule()  # which kept checkpoint each learned chunk plays: part of the chunk's key
    kinds = parse_tables(tables)
    keep = parse_methods(methods)
    if difficulties is not None:
        from darom.agents.methods import check_difficulty

        difficulties = {check_difficulty(d) for d in difficulties}
    trainings, cached, skipped, by_dir, records, to_store, to_restore = [], [], [], {}, [], [], []
    notes: list[str] = []
    run_notes: dict[str, str] = {}
    legacy: dict[str, str] = {}  # run folder -> its name in an archive made before complete keys
    configs: dict[str, dict[str, Any]] = {}
    for j in training_jobs(kinds, resolved):
        if (keep is not None and j["method"] not in keep) or (difficulties is not None
                                                               and j["difficulty"] not in difficulties):
            continue
        config = j["config"]
        run_dir = run_dir_for(config, out)
        tid = f"train {j['method']}/{j['difficulty']}/s{j['seed']}"
        by_dir[str(run_dir)], configs[str(run_dir)] = tid, config
        legacy[str(run_dir)] = legacy_run_name(config, resolved)
        difference = stale(run_dir, config) if is_done(run_dir) else None
        retrain = False
        if is_done(run_dir) and difference is None:
            try:
                played(run_dir, rule)  # finished, and it keeps the checkpoint the rule picks (or policy/ is it)
                cached.append(tid)
                records.append(str(run_dir))
                continue
            except MissingCheckpoint as missing:  # finished under today's key, but the pick is gone: stale
                difference, retrain = missing.reason, True
        if difference is None and read_done(run_dir) is None and equivalent_run(config, out) is None:
            difference = sibling_difference(config, out)  # a run of another config made before: what changed
            if archive is not None and difference is None:
                entry, refused = archived_record(archive, config, out, resolved)
                if refused is not None and not (entry is not None and accept_archived):
                    difference = f"archived record refused, {refused}"
        if difference is not None and not trained_only:
            run_notes[tid] = stale_line(run_dir, config, difference, "retraining")
        if trained_only and equivalent_run(config, out) is None:
            skipped.append(tid)
        else:
            trainings.append(Task(tid, "train", {**j, "out": str(out), "run_dir": str(run_dir),
                                                 **({"retrain": True} if retrain else {})}))
    rows: dict[str, Row] = {}
    from_records: dict[str, str | None] = {}

    def from_record(run: str) -> str | None:
        """The archived record of a run not finished here when it keeps the checkpoint ``rule`` picks
        (one note when its ``policy/`` stands in, one stale line when it keeps neither: the run is trained)."""
        if run not in from_records:
            from_records[run] = None
            entry, difference = archived_record(archive, configs[run], out, resolved)
            if entry is not None and (difference is None or accept_archived):
                try:
                    pick = played_record(entry, rule)
                    from_records[run] = str(entry)
                    if pick.note:
                        notes.append(pick.note)
                except MissingCheckpoint as missing:
                    tid = by_dir[run]
                    run_notes[tid] = stale_line(Path(run), configs[run], f"archived record: {missing.reason}",
                                                "retraining")
        return from_records[run]

    for kind in kinds:
        for e in evaluation_jobs(kind, resolved, out, (profiles or {}).get(kind) or _default_profiles(kind)):
            if e["out"] in rows or (keep is not None and e["method"] not in keep) or \
                    (difficulties is not None and e["difficulty"] not in difficulties):
                continue
            runs = e["run"] if isinstance(e["run"], list) else [e["run"]] * len(e["seeds"])
            key = evaluation_key(e["method"], e["difficulty"], e["profile"], e["episodes"], e["seeds"], runs,
                                 env_config=e["env_config"], interval=e["interval"], episode_seeds=e["episode_seeds"],
                                 selection_rule=rule)
            rid = row_id(e["method"], e["difficulty"], e["profile"])

            def chunk_jobs(key: dict[str, Any]) -> list[list[dict[str, Any]]]:
                folder = Path(e["out"]) / "chunks" / config_hash(key)
                return [[{"method": e["method"], "difficulty": e["difficulty"], "profile": e["profile"],
                          "env_config": e["env_config"], "env_override": e["env_override"], "run": r,
                          "legacy_run": legacy.get(str(r)) if r else None, "eval_seed": s, "a": a,
                          "b": min(a + chunk_episodes, e["episodes"]),
                          "episode_seeds": seeds_of[a:min(a + chunk_episodes, e["episodes"])],
                          "path": str(folder / f"s{s}_{a:05d}-{min(a + chunk_episodes, e['episodes']):05d}.json"),
                          **({"selection_rule": rule} if r else {})}
                         for a in range(0, e["episodes"], chunk_episodes)]
                        for s, r, seeds_of in zip(e["seeds"], runs, key["episode_seeds"])]
            by_seed = chunk_jobs(key)
            found: list[list[tuple[Any, str | None]]] = [[(None, None)] * len(jobs) for jobs in by_seed]
            if archive is not None and cached_summary(e["out"], key) is None:
                found = [[lookup(j, out, archive) if read_chunk(j["path"]) is None else (None, None) for j in jobs]
                         for jobs in by_seed]
            differing = [(saved, d) for seed in found for saved, d in seed if saved is not None and d is not None]
            note = None
            if differing and accept_archived:  # another key stands in: the row is another evaluation, noted
                note = archived_note(differing[0][0].get("commit"), differing[0][1])
                key = {**key, "archived": note}
                by_seed = [[{**j, "accepted": d is not None} for j, (_, d) in zip(jobs, seed)]
                           for jobs, seed in zip(chunk_jobs(key), found)]
            elif differing:
                notes.append(f"{rid[5:]}: archived episodes refused, {differing[0][1]}; playing them again "
                             f"(--accept-archived uses them, noted under the table)")
            row = rows[e["out"]] = Row(rid, key, Path(e["out"]), cached_summary(e["out"], key) is not None)
            row.note = note
            for s, r, jobs, seed in zip(e["seeds"], runs, by_seed, found):
                here = [read_chunk(j["path"]) is not None for j in jobs]  # a damaged one is set aside
                kept = [not h and saved is not None and (d is None or accept_archived)
                        for h, (saved, d) in zip(here, seed)]
                if archive is not None:  # a chunk played here goes there, an archived one comes here
                    to_store += [j for j, h in zip(jobs, here) if h and not j.get("accepted")]
                    to_restore += [j for j, k in zip(jobs, kept) if k]
                have = all(h or k for h, k in zip(here, kept))
                if row.cached:
                    continue
                dep = by_dir.get(str(r))
                if not have and dep and dep not in cached and archive is not None:
                    record = from_record(str(r))  # its archived record keeps the pick: played from there
                    if record is not None:
                        jobs, have = [{**j, "play": record} for j in jobs], True
                if dep in skipped and not have:  # not trained here, not archived: the row waits for it
                    row.partial = True
                    continue
                deps = () if have or not dep or dep in cached else (dep,)
                row.chunks += [Task(f"{rid} s{s} [{j['a']}:{j['b']})", "eval", j, deps, row.id) for j in jobs]
            if row.partial:
                skipped.append(rid)
    archived = []
    if archive is not None:  # a run whose episodes and record are all archived is not trained again
        needed = {d for row in rows.values() for c in row.chunks for d in c.deps}
        for t in trainings:
            if t.id in needed:
                continue
            entry, difference = archived_record(archive, configs[t.job["run_dir"]], out, resolved)
            if entry is not None and (difference is None or accept_archived):
                archived.append(t.id)
        trainings = [t for t in trainings if t.id not in archived]
    notes = [run_notes[t.id] for t in trainings if t.id in run_notes] + notes
    return Plan(trainings, cached, list(rows.values()), skipped, archived,
                records if archive is not None else [], to_store, to_restore, notes)
