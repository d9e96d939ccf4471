"""Did training reproduce? ``python -m darom archive compare-legacy [--archive DIR] [--runs DIR] [--json]``.

The committed archive (``figures/laptop-episodes/runs/``) holds run records made before complete keys
(:mod:`darom.experiments.keys`): a ``done.json`` without a ``key``, a ``config.json`` that holds the
preset's env keys only and no ``safety``, under the run's old folder name
(:func:`darom.experiments.archive.legacy_run_name`), and no trained model. Training is deterministic,
so where such a run is trained again under complete keys (same method, difficulty, seed and preset
config), its learning curve and in-training evaluations should equal the archived ones, unless
something that decides training (code, data, a default, a library, the CPU's float kernels: on the laptop
archive it is the last, docs/decisions.md section 12) changed since. :func:`compare_legacy`
pairs each legacy record with its retrained run and measures that:

- **Pairing** (:func:`config_difference`): a finished run (its ``done.json`` has a complete key) of the
  same method, difficulty and seed, in the archive's ``runs/`` or the run folder, whose config equals the
  legacy one in every key but two: ``preset`` (the preset's *name*: in no key, a run equal but for it
  is the same run, :func:`darom.experiments.runs.equivalent_run`) and ``safety`` (not recorded before
  complete keys; a run's ``safety`` is always today's :class:`darom.agents.safety.SafetyConfig`, which
  no preset sets). ``env`` and ``train_env`` held the preset's keys only: they are resolved with
  today's code (:func:`darom.experiments.runs.resolved_env`) and compared with the new config's whole
  ones, the speed-only env keys left out (:data:`darom.experiments.keys.SPEED_ONLY_ENV`) as every key
  does. Everything else (``method``, ``difficulty``, ``seed``, ``timesteps``, ``sac``, ``n_envs``,
  ``delay_profile``, ``max_delay``, ``checkpoint_freq``, ``eval_freq``, ``eval_episodes``) is compared
  exactly: each decides the experience collected or the updates made.
- **Comparison** (:func:`compare_csv`): ``curves.csv`` (per training episode: env steps, so the episode
  lengths too, episode number, DAROM and training return, success, outcome, losses, entropy coefficient)
  and ``evals.csv`` (per in-training evaluation: env steps, success / collision / no-merge rates, mean
  return and velocity), row by row and field by field: integers and strings exactly, floats within
  :data:`FLOAT_RTOL` relative (NaN and an empty cell equal only themselves). A difference names the first
  differing row and field with both values, and the largest difference of each column.
- **The selected checkpoint**: the step of each side's ``best_model.json`` (what training kept, by the
  rule of its time: ``"return"`` before 2026-12-20) and the step each rule of interest
  (:data:`darom.experiments.played.LEGACY_RULE`, :func:`darom.experiments.played.table_rule`) picks from
  each side's evaluations.

A difference is a measurement, not an error: the CLI prints one line per pair and a summary, and exits 0.
Nothing is written (the archive and the run folder are only read).
"""
from __future__ import annotations

import csv
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

FLOAT_RTOL: float = 1e-9
"""Relative tolerance of a float cell: a deterministic retrain on one machine writes the same doubles (the
same text); float operations reordered move them in their last digits; a diverged training by whole units."""
FLOAT_ATOL: float = 1e-12  # a float at zero (a loss, a rate) is compared absolutely
IGNORED_KEYS: tuple[str, ...] = ("preset", "safety")
"""Config keys left out of the pairing (module docstring: why)."""
COMPARED_FILES: tuple[str, ...] = ("curves.csv", "evals.csv")


def _cell(text: str) -> Any:
    """A CSV cell as the value it writes: ``None`` (empty), an int, a float, or the string."""
    for kind in (int, float):
        try:
            return kind(text) if text != "" else None
        except ValueError:
            pass
    return text


def _equal(a: Any, b: Any) -> bool:
    """Integers and strings exactly, floats within :data:`FLOAT_RTOL` (an int and a float as floats: a CSV
    cell ``1`` against ``1.0``); the comparison of :func:`darom.experiments.verify._same`."""
    from darom.experiments.verify import _same

    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and (isinstance(a, float) or isinstance(b, float)):
        a, b = float(a), float(b)
    return _same(a, b, FLOAT_RTOL, FLOAT_ATOL)


def read_table(path: str | os.PathLike) -> tuple[list[str], list[list[Any]]]:
    """(header, rows of cells) of a CSV file, read as it is (never moved or rewritten).

    :raises ValueError: a missing or empty file, or a row with another number of fields than the header
    """
    path = Path(path)
    try:
        with path.open(newline="") as f:
            lines = list(csv.reader(f))
    except FileNotFoundError:
        raise ValueError(f"{path}: no such file") from None
    if not lines:
        raise ValueError(f"{path}: empty, not a CSV table")
    header, rows = lines[0], lines[1:]
    for i, row in enumerate(rows, 1):
        if len(row) != len(header):
            raise ValueError(f"{path}: row {i} has {len(row)} fields, its header {len(header)} (a torn file)")
    return header, [[_cell(c) for c in row] for row in rows]


@dataclass
class TableComparison:
    """One file of a legacy record against the same file of its retrained run.

    :param name: the file (``curves.csv``, ``evals.csv``)
    :param rows: (legacy rows, retrained rows)
    :param first: the first difference in a few words (``None``: equal)
    :param differing: column -> number of rows where it differs
    :param largest: column -> the largest absolute difference of a numeric column (0.0: none beyond
        the tolerance; ``None``: a non-numeric column, or one with a cell empty on one side only)
    """

    name: str
    rows: tuple[int, int]
    first: str | None = None
    differing: dict[str, int] = field(default_factory=dict)
    largest: dict[str, float | None] = field(default_factory=dict)

    @property
    def equal(self) -> bool:
        return self.first is None

    def describe(self) -> str:
        """``curves.csv equal (57 rows)`` or its first difference and the largest per differing column."""
        if self.equal:
            return f"{self.name} equal ({self.rows[0]} rows)"
        worst = ", ".join(f"{c} {n} rows" + (f" (largest |diff| {self.largest[c]:.3g})"
                                             if self.largest.get(c) is not None else "")
                          for c, n in self.differing.items())
        rows = "" if self.rows[0] == self.rows[1] else f" ({self.rows[0]} rows legacy, {self.rows[1]} retrained)"
        return f"{self.name} differs{rows}: {self.first}" + (f"; differing: {worst}" if worst else "")


def compare_csv(legacy: str | os.PathLike, retrained: str | os.PathLike, label: str = "env_steps") -> TableComparison:
    """Compare two CSV tables row by row (in order) and field by field (the module docstring's rule).

    :param legacy: the legacy record's file
    :param retrained: the retrained run's file
    :param label: a column that names a row in the first difference (its legacy value)
    :raises ValueError: a file that cannot be read as a table (:func:`read_table`)
    """
    (old_head, old), (new_head, new) = read_table(legacy), read_table(retrained)
    result = TableComparison(Path(legacy).name, (len(old), len(new)))
    if old_head != new_head:
        only_old = [c for c in old_head if c not in new_head]
        only_new = [c for c in new_head if c not in old_head]
        result.first = (f"columns differ: legacy {old_head}, retrained {new_head}" if not (only_old or only_new) else
                        f"columns only in the legacy file {only_old}, only in the retrained {only_new}")
    columns = [c for c in old_head if c in new_head]
    at = {c: (old_head.index(c), new_head.index(c)) for c in columns}
    for r, (a_row, b_row) in enumerate(zip(old, new), 1):
        for c in columns:
            a, b = a_row[at[c][0]], b_row[at[c][1]]
            if _equal(a, b):
                continue
            result.differing[c] = result.differing.get(c, 0) + 1
            numeric = all(isinstance(v, (int, float)) for v in (a, b)) and result.largest.get(c, 0.0) is not None
            result.largest[c] = max(result.largest.get(c, 0.0), abs(float(a) - float(b))) if numeric else None
            if result.first is None:
                name = f" ({label} {a_row[at[label][0]]})" if label in at and c != label else ""
                result.first = f"row {r}{name}, field {c!r}: legacy {a!r}, retrained {b!r}"
    if len(old) != len(new) and result.first is None:
        result.first = f"{len(old)} rows in the legacy file, {len(new)} retrained (the first {min(len(old), len(new))} equal)"
    return result


def config_difference(legacy: dict[str, Any], new: dict[str, Any]) -> str | None:
    """What differs between a legacy record's config and a retrained run's in the keys that decide
    training (the module docstring's pairing rule), e.g. ``timesteps (10000 -> 20000)``; ``None``: equal.

    :param legacy: the legacy ``config.json`` (the preset's env keys only, no ``safety``)
    :param new: the retrained run's ``config.json`` (resolved, every default included)
    """
    from darom.experiments.keys import config_changes, keyed_config
    from darom.experiments.runs import resolved_env

    want = {k: v for k, v in legacy.items() if k not in IGNORED_KEYS}
    want["env"], want["train_env"] = resolved_env(legacy.get("env") or {}, legacy.get("train_env") or {})
    have = {k: v for k, v in new.items() if k not in IGNORED_KEYS}
    a, b = keyed_config(want, ()), keyed_config(have, ())
    return None if a == b else (config_changes(a, b) or "config differs")


def _json(path: Path) -> Any:
    """A JSON file's value, read as it is (``None``: missing or not JSON; never moved aside)."""
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _name(run: Path) -> str:
    return "/".join(run.parts[-3:])


@dataclass
class Pair:
    """A legacy record and its retrained run, compared.

    :param legacy: the legacy record's folder
    :param retrained: the retrained run's folder (run folder or archive record)
    :param tables: one :class:`TableComparison` per file of :data:`COMPARED_FILES`
    :param best_steps: the ``env_steps`` of ``best_model.json`` (legacy, retrained; ``None``: none)
    :param picks: rule -> the step it picks from (legacy, retrained) ``evals.csv``
    :param lineage: how the legacy run was trained when not from step 0 in one go (``extended_from``)
    :param problem: a file that could not be compared, in a few words
    """

    legacy: Path
    retrained: Path
    tables: list[TableComparison] = field(default_factory=list)
    best_steps: tuple[int | None, int | None] = (None, None)
    picks: dict[str, tuple[int | None, int | None]] = field(default_factory=dict)
    lineage: str | None = None
    problem: str | None = None

    @property
    def equal(self) -> bool:
        """Training reproduced: every compared file equal (the checkpoint follows from ``evals.csv``)."""
        return self.problem is None and all(t.equal for t in self.tables)

    def checkpoint(self) -> str:
        """The selected checkpoints in a few words."""
        a, b = self.best_steps
        text = f"best_model.json step {a} both" if a == b else f"best_model.json step {a} legacy, {b} retrained"
        for rule, (x, y) in self.picks.items():
            text += f"; {rule!r} picks {x} both" if x == y else f"; {rule!r} picks {x} legacy, {y} retrained"
        return text

    def line(self) -> str:
        """One line: ``<legacy> vs <retrained>: equal (...)`` or the first difference of each file."""
        head = f"{_name(self.legacy)} vs {self.retrained}"
        if self.problem is not None:
            return f"{head}: not compared, {self.problem}"
        verdict = "equal" if self.equal else "DIFFERS"
        tables = "; ".join(t.describe() for t in self.tables)
        return (f"{head}: {verdict}: {tables}; checkpoint: {self.checkpoint()}"
                + (f"; legacy {self.lineage}" if self.lineage else ""))

    def to_dict(self) -> dict[str, Any]:
        return {"legacy": _name(self.legacy), "retrained": str(self.retrained), "equal": self.equal,
                "problem": self.problem, "lineage": self.lineage, "best_model_steps": list(self.best_steps),
                "picks": {k: list(v) for k, v in self.picks.items()},
                "files": {t.name: {"equal": t.equal, "rows": list(t.rows), "first": t.first,
                                   "differing_rows": t.differing, "largest_abs_diff": t.largest}
                          for t in self.tables}}


@dataclass
class LegacyComparison:
    """The result of :func:`compare_legacy`.

    :param archive: the archive folder
    :param runs: the run folder searched besides (``None``: none)
    :param legacy: the legacy records found
    :param pairs: the pairs compared
    :param unpaired: (legacy record, why it has no retrained run to compare: none yet, one still training,
        or finished ones under another config only)
    :param lines: one line per legacy record, in name order: a pair's :meth:`Pair.line`, or why it has no
        retrained run
    """

    archive: Path
    runs: Path | None
    legacy: list[Path] = field(default_factory=list)
    pairs: list[Pair] = field(default_factory=list)
    unpaired: list[tuple[Path, str]] = field(default_factory=list)
    lines: list[str] = field(default_factory=list)

    def summary(self, details: bool = False) -> dict[str, Any]:
        """The counts as the CLI prints them; with ``details`` also the lines, each pair's comparison and
        each unpaired record's reason (``--json``)."""
        counts = {"archive": str(self.archive), "runs": str(self.runs) if self.runs else None,
                  "legacy records": len(self.legacy), "pairs found": len(self.pairs),
                  "equal": sum(p.equal for p in self.pairs), "differing": sum(not p.equal for p in self.pairs),
                  "legacy records with no retrained run yet": len(self.unpaired)}
        if details:
            counts.update(lines=self.lines, pairs=[p.to_dict() for p in self.pairs],
                          unpaired=[{"legacy": _name(r), "why": why} for r, why in self.unpaired])
        return counts


def is_legacy(record: str | os.PathLike) -> bool:
    """Whether a folder is an archived run record made before complete keys: its ``curves.csv`` and
    ``done.json`` are there and the ``done.json`` holds no complete ``key`` (what
    :func:`darom.experiments.keys.differs` names "archived before complete keys")."""
    record = Path(record)
    done = _json(record / "done.json")
    return (record / "curves.csv").is_file() and isinstance(done, dict) and not _complete(done)


def _complete(done: Any) -> bool:
    key = done.get("key") if isinstance(done, dict) else None  # the parts keys.differs asks for
    return isinstance(key, dict) and all(k in key for k in ("config", "data", "code", "versions"))


def compare_pair(legacy: Path, retrained: Path) -> Pair:
    """Compare a legacy record with its retrained run (module docstring)."""
    from darom.experiments.played import LEGACY_RULE, picked_steps, table_rule

    pair = Pair(legacy, retrained)
    extended = _json(legacy / "extended_from.json")
    done = _json(legacy / "done.json") or {}
    if isinstance(extended, dict) and extended.get("run"):
        pair.lineage = (f"extended from {extended['run']} at step {extended.get('num_timesteps')} "
                        f"(resumed from {done.get('resumed_from')})")
    try:
        pair.tables = [compare_csv(legacy / name, retrained / name) for name in COMPARED_FILES]
        for rule in dict.fromkeys((LEGACY_RULE, table_rule())):
            pair.picks[rule] = (picked_steps(legacy, rule), picked_steps(retrained, rule))
    except Exception as exc:  # a damaged file of either side: said, the other pairs still compared
        pair.problem = " ".join(str(exc).split())
    best = [_json(d / "best_model.json") for d in (legacy, retrained)]
    pair.best_steps = tuple(int(b["env_steps"]) if isinstance(b, dict) and "env_steps" in b else None
                            for b in best)  # type: ignore[assignment]
    return pair


def _candidates(legacy: Path, bases: list[Path]) -> list[Path]:
    """Run folders of the legacy record's method, difficulty and seed under each base (``runs/`` of the
    archive, the run folder), in name order, the legacy record itself and other legacy records left out."""
    method, difficulty, name = legacy.parts[-3:]
    seed = name.rpartition("-")[0]
    found: list[Path] = []
    for base in bases:
        folder = base / method / difficulty
        for run in sorted(folder.glob(f"{seed}-*")) if folder.is_dir() else []:
            if run.is_dir() and run.resolve() != legacy.resolve() and not is_legacy(run):
                found.append(run)
    return found


def find_retrained(legacy: Path, bases: list[Path]) -> tuple[Path | None, str | None]:
    """(the finished retrained run of a legacy record, ``None``) or (``None``, why there is none).

    The first finished run of equal training config (:func:`config_difference`) in the order of
    ``bases``; else why not: one of equal config still training (its progress), finished ones of the same
    seed under another config (what differs), or none at all.
    """
    config = _json(legacy / "config.json")
    if not isinstance(config, dict):
        return None, "its config.json is missing or not JSON"
    training: list[str] = []
    others: list[str] = []
    for run in _candidates(legacy, bases):
        theirs = _json(run / "config.json")
        if not isinstance(theirs, dict):
            continue
        try:
            difference = config_difference(config, theirs)
        except ValueError as exc:  # a legacy env key today's code no longer knows
            return None, f"its env keys no longer resolve ({' '.join(str(exc).split())})"
        done = _json(run / "done.json")
        if difference is None and _complete(done):
            return run, None
        if difference is None:
            progress = _json(run / "progress.json") or {}
            at = f" at {progress.get('steps')}/{progress.get('total')} steps" if "steps" in progress else ""
            training.append(f"{run} failed (its failed.json)" if (run / "failed.json").exists() else
                            f"{run} still training{at}")
        elif _complete(done):
            others.append(f"{_name(run)} differs in {difference}")
    if training:
        return None, "; ".join(dict.fromkeys(training))
    if others:
        return None, "finished under another config only: " + "; ".join(others)
    return None, "none trained yet"


def compare_legacy(archive: str | os.PathLike, runs: str | os.PathLike | None = None,
                   on_pair: Any = None) -> LegacyComparison:
    """Pair every legacy run record of an archive with its retrained run and compare them (module docstring).

    :param archive: the archive folder (``figures/<preset>-episodes``; its records under ``runs/``)
    :param runs: a run folder to search for retrained runs besides the archive's records (searched first)
    :param on_pair: called with each line (:attr:`LegacyComparison.lines`) as it is made
    :raises ValueError: an archive or run folder that is not a folder, or an archive with no legacy record
    """
    archive = Path(archive)
    records = archive / "runs"
    if not archive.is_dir():
        raise ValueError(f"--archive {archive}: no such folder (an archive: figures/<preset>-episodes)")
    if runs is not None and not Path(runs).is_dir():
        raise ValueError(f"--runs {runs}: no such folder of training runs")
    result = LegacyComparison(archive, Path(runs) if runs is not None else None)
    result.legacy = sorted(r for r in records.glob("*/*/s*-*") if r.is_dir() and is_legacy(r))
    if not result.legacy:
        raise ValueError(f"--archive {archive}: no run record made before complete keys under {records} "
                         f"(a done.json without a key); nothing to compare")
    bases = ([Path(runs)] if runs is not None else []) + [records]
    for record in result.legacy:
        run, why = find_retrained(record, bases)
        if run is None:
            result.unpaired.append((record, why or "none trained yet"))
            line = f"{_name(record)}: no retrained run, {why}"
        else:
            result.pairs.append(compare_pair(record, run))
            line = result.pairs[-1].line()
        result.lines.append(line)
        if on_pair is not None:
            on_pair(line)
    return result
