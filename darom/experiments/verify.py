"""The archive verified, not trusted: ``python -m darom archive verify [--sample K] [--seed S] [--archive DIR]``.

An archived evaluation chunk (:mod:`darom.experiments.archive`) is the episodes a table row's
training run played, kept so that a fresh machine need not train. :func:`verify_archive` plays
``K`` of them again (chosen with ``random.Random(seed)`` among the chunks of today's format that can be replayed) with
today's code and compares every field of every episode with the archived one:

- a learned method's chunk plays the policy its run record ships (``runs/<run>/policy/``,
  :mod:`darom.agents.policy_file`: the same float32 actor, so the same actions bit for bit); a chunk
  whose run record has no policy, or none of the checkpoint its ``selection_rule`` picks
  (:mod:`darom.experiments.played`), is *unverifiable* (counted, never replayed: the archive written
  before policies were shipped has only those);
- an MPC (controller) chunk needs no policy and is always replayable;
- integers, outcomes and every other non-float field are compared exactly; floats within a
  relative 1e-6 (:data:`FLOAT_RTOL`, the measurement behind it there), or bit for bit with
  ``--exact``. The archive stores floats as JSON (``repr``, which reads back the same double), a
  policy file keeps the weights as they were and an episode is deterministic, so on the machine
  and code that wrote a chunk its replay is equal bit for bit (the tests check it exactly); a
  refactor that reorders float operations (the MPC's L-BFGS-B solutions) or another CPU moves
  floats in their last digits, a change of what the code computes (a reward constant, the safety
  controller, the env) by far more. The summary says the largest float difference it let pass.

A mismatch names the chunk (its archive file), the episode (its env seed) and the first field that
differs with both values; the CLI prints one ``error:`` line per failed chunk and exits non-zero.
"""
from __future__ import annotations

import json
import math
import os
import random
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from darom.agents.policy_file import find_policy


@dataclass
class Verification:
    """The result of :func:`verify_archive`.

    :param archive: the archive folder
    :param chunks: archived chunks found
    :param replayable: of which can be replayed (a controller's, or a run record with a policy)
    :param unverifiable: archive files of chunks whose run record ships no policy
    :param other_machine: archive files of the sampled chunks played on another kind of machine (or on an
        unrecorded one) than this (:func:`darom.experiments.keys.machine`): float kernels differ across CPUs,
        so a difference there may be the machine's, not the code's (docs/decisions.md section 12)
    :param elsewhere: with ``same_machine``, archive files of the replayable chunks played on another kind of
        machine, never sampled
    :param superseded: archive files of chunks of an older evaluation format (keyed before complete keys:
        no table reads them unless ``--accept-archived`` says so, and today's code cannot stand in for
        theirs), never sampled
    :param verified: archive files of the sampled chunks that replayed equal
    :param failures: (archive file, what differs) of the sampled chunks that did not
    :param deviation: the largest relative float difference in the chunks that replayed equal
    """

    archive: Path
    chunks: int = 0
    replayable: int = 0
    unverifiable: list[str] = field(default_factory=list)
    superseded: list[str] = field(default_factory=list)
    other_machine: list[str] = field(default_factory=list)
    elsewhere: list[str] = field(default_factory=list)
    verified: list[str] = field(default_factory=list)
    failures: list[tuple[str, str]] = field(default_factory=list)
    deviation: float = 0.0

    def summary(self) -> dict[str, Any]:
        """The counts as the CLI prints them."""
        return {"archive": str(self.archive), "chunks": self.chunks, "replayable": self.replayable,
                "sampled": len(self.verified) + len(self.failures), "verified": len(self.verified),
                "failed": len(self.failures), "unverifiable (no shipped policy)": len(self.unverifiable),
                "superseded (older format, not sampled)": len(self.superseded),
                "sampled from another machine kind": len(self.other_machine),
                "not sampled: another machine kind (--same-machine)": len(self.elsewhere),
                "largest float difference (relative)": self.deviation}


FLOAT_RTOL: float = 1e-6
"""The relative tolerance of a float field (``--exact``: none). Integers, outcomes and every other
non-float field are compared exactly. Measured: the committed laptop archive's MPC chunks (played on
2026-12-17, before the layout move reordered some of the MPC's float operations), replayed on this
machine with today's code, have the same outcomes, steps and overrides in all 68 episodes checked, and
floats within 4.4e-7 relative (abs_jerk; return 2.9e-8, velocity 2.3e-8): the L-BFGS-B solutions
move in their last digits. A one-line change of the reward (c_exist 0.3 -> 0.31) moves a return
by about 1e-3 relative, 2,000 times more. Five other committed MPC chunks moved more (returns up to
4.5e-4, mean |jerk| up to 4e-3) and fail: docs/decisions.md, row 4."""
FLOAT_ATOL: float = 1e-9  # a float near zero (a mean jerk) is compared absolutely


def first_difference(archived: list[dict[str, Any]], replayed: list[dict[str, Any]], rtol: float = FLOAT_RTOL,
                     atol: float = FLOAT_ATOL) -> str | None:
    """The first difference between two chunks' episodes (``None``: equal), field by field in the
    archived episode's order: non-float fields exactly (same JSON type and value), floats within
    ``rtol`` / ``atol`` (``0, 0``: bit for bit; NaN equals NaN).

    :param archived: the archived episodes
    :param replayed: the episodes played again, as the archive would store them (JSON round trip)
    :param rtol: relative tolerance of a float
    :param atol: absolute tolerance of a float
    """
    if len(archived) != len(replayed):
        return f"{len(replayed)} episodes replayed, {len(archived)} archived"
    for i, (old, new) in enumerate(zip(archived, replayed)):
        where = f"episode {i} (env seed {old.get('seed')})"
        for key in list(old) + [k for k in new if k not in old]:
            if key not in new or key not in old:
                return f"{where}: field {key!r} is {'not replayed' if key not in new else 'not archived'}"
            if not _same(old[key], new[key], rtol, atol):
                return f"{where}: field {key!r} archived {old[key]!r}, replayed {new[key]!r}"
    return None


def float_deviation(archived: list[dict[str, Any]], replayed: list[dict[str, Any]]) -> float:
    """The largest relative difference of a float field between two equal-length chunks (0: bit for bit)."""
    worst = 0.0
    for old, new in zip(archived, replayed):
        for key, a in old.items():
            b = new.get(key)
            if isinstance(a, float) and isinstance(b, float) and not (math.isnan(a) and math.isnan(b)) and a != b:
                worst = max(worst, abs(a - b) / max(abs(a), abs(b)))
    return worst


def _same(a: Any, b: Any, rtol: float, atol: float) -> bool:
    """Equal: the same JSON type and value; floats within the tolerances (NaN equals NaN)."""
    if isinstance(a, float) and isinstance(b, float):
        if math.isnan(a) or math.isnan(b):
            return math.isnan(a) and math.isnan(b)
        return a == b or math.isclose(a, b, rel_tol=rtol, abs_tol=atol)
    return type(a) is type(b) and a == b


def _kind(m: dict[str, str] | None) -> str:
    """A machine kind in a few words (``an unrecorded machine`` for a chunk archived before it was kept)."""
    return "/".join(str(m.get(k)) for k in ("arch", "torch_cpu_capability", "cpu_model", "cpu_flags")) if m else \
        "an unrecorded machine"


def replay_job(ident: dict[str, Any], archive: str | os.PathLike,
               env_override: dict[str, Any] | None = None) -> dict[str, Any] | None:
    """The chunk job that plays an archived chunk again (:func:`darom.experiments.episodes.play_chunk`),
    or ``None`` when its run record ships no policy of the checkpoint the chunk's ``selection_rule`` picks
    (:data:`darom.experiments.played.LEGACY_RULE` for a chunk keyed before it named one).

    The env config is the one today's code resolves from the preset's env keys the entry stores
    (``env_override``): a changed default (a reward constant, say) is today's code and must show in the
    replay. An entry without them replays its stored resolved config.

    :param ident: the chunk's identity (:func:`darom.experiments.archive.identity`)
    :param env_override: the preset's env keys the chunk was played with (the entry's ``env_override``)
    """
    run = None
    if ident.get("run"):
        from darom.experiments.played import LEGACY_RULE, MissingCheckpoint, played

        record = Path(archive) / "runs" / ident["run"]
        if find_policy(record) is None:
            return None
        try:  # the checkpoint the chunk's selection rule picks: the record's policy/ when it is that one
            played(record, ident.get("selection_rule") or LEGACY_RULE)
        except MissingCheckpoint:
            return None
        run = str(record)
    env_config = ident["env_config"]
    if env_override is not None:
        from darom.experiments.runs import resolved_env

        env_config = resolved_env(env_override)[0]
    return {"method": ident["method"], "difficulty": ident["difficulty"], "profile": ident["profile"],
            "env_config": env_config, "run": run, "eval_seed": ident["eval_seed"],
            "a": ident["a"], "b": ident["b"], "episode_seeds": ident.get("episode_seeds"),
            **({"selection_rule": ident.get("selection_rule") or LEGACY_RULE} if run else {})}


def verify_archive(archive: str | os.PathLike, sample: int | None = 5, seed: int = 0, exact: bool = False,
                   on_chunk: Any = None, same_machine: bool = False) -> Verification:
    """Replay a seeded random sample of an archive's chunks and compare them (module docstring).

    :param archive: the archive folder (``figures/<preset>-episodes``)
    :param sample: chunks to replay (``None``: every replayable one)
    :param seed: the seed of the sample's ``random.Random``
    :param exact: floats bit for bit too (else within :data:`FLOAT_RTOL`)
    :param on_chunk: called with (archive file, difference or ``None``) after each replay
    :param same_machine: sample only chunks played on this kind of machine (the others count as unverifiable
        here); without it a chunk of another kind is replayed and a difference says where each was played
    :raises ValueError: a bad ``sample`` or ``seed``, an archive that is not a folder of chunks, or
        one with no replayable chunk, before anything is played
    """
    from darom.experiments.archive import _read_entry, entry_path
    from darom.experiments.evaluation import EVALUATION_FORMAT
    from darom.experiments.keys import machine
    from darom.experiments.played import play_chunk
    from darom.validation import check_number

    if sample is not None:
        sample = check_number("--sample", sample, integer=True, low=1)
    seed = check_number("--seed", seed, integer=True, low=0)
    archive = Path(archive)
    if not archive.is_dir():
        raise ValueError(f"--archive {archive}: no such folder of archived chunks")
    result = Verification(archive)
    candidates: list[tuple[Path, dict[str, Any], dict[str, Any]]] = []
    for path in sorted(archive.glob("*.json")):
        entry = _read_entry(path)
        if entry is None:
            continue
        result.chunks += 1
        if entry["identity"].get("format") != EVALUATION_FORMAT:
            result.superseded.append(path.name)
            continue
        job = replay_job(entry["identity"], archive, entry.get("env_override"))
        if job is None:
            result.unverifiable.append(path.name)
        elif same_machine and entry.get("machine") != machine():
            result.elsewhere.append(path.name)
        else:
            candidates.append((path, entry, job))
    result.replayable = len(candidates)
    if not candidates:
        raise ValueError(f"--archive {archive}: none of its {result.chunks} chunks can be replayed "
                         f"({len(result.unverifiable)} without a shipped policy, {len(result.superseded)} of an older "
                         f"format, {len(result.elsewhere)} played on another machine kind)")
    chosen = candidates if sample is None or sample >= len(candidates) else \
        sorted(random.Random(seed).sample(candidates, sample), key=lambda c: c[0].name)
    for path, entry, job in chosen:
        ident = entry["identity"]
        problem: str | None = None
        if entry_path(archive, ident).name != path.name:
            problem = "its file name is not the one its identity gives (an edited entry)"
        else:
            replayed = json.loads(json.dumps(play_chunk(job)))  # as the archive stores it
            problem = first_difference(entry["episodes"], replayed, *((0.0, 0.0) if exact else ()))
            if problem is None:
                result.deviation = max(result.deviation, float_deviation(entry["episodes"], replayed))
        if entry.get("machine") != machine():
            result.other_machine.append(path.name)
            if problem is not None:
                problem += (f" (played on {_kind(entry.get('machine'))}, replayed on {_kind(machine())}: float "
                            f"kernels differ across CPUs)")
        (result.verified.append(path.name) if problem is None else result.failures.append((path.name, problem)))
        if on_chunk is not None:
            on_chunk(path.name, problem)
    return result
