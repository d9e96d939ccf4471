"""The played checkpoint: which kept checkpoint of a training run an evaluation plays, chosen at
*evaluation* time by a model-selection rule (:mod:`darom.experiments.selection`).

Training keeps what every in-training evaluation scored (``evals.csv``) and that checkpoint's actor
(``policies/step-<n>/``, :func:`darom.experiments.sac_run.policy_dir`). Which of them a table plays is
decided here, from those two, by a rule (:func:`table_rule`: an evaluation's ``selection_rule``, else
:data:`darom.experiments.selection.DEFAULT_RULE`), never by what training wrote as its best
(``best_model.zip``, the run's ``policy/`` as training left it: kept for SB3 users). So the rule is part
of an evaluation's key (the chunk identity's and :func:`darom.experiments.evaluation.evaluation_key`'s
``selection_rule``) and ``selection.py`` and this module are in a learned chunk's code fingerprint
(:data:`darom.experiments.keys.SELECTION_CODE`), never in a training run's: deciding the rule anew
plays the chunks of the new pick again and retrains nothing.

A run that lacks the kept checkpoint the rule picks (an archived run record ships only ``policy/``,
the pick of the rule it was stored under; a run trained before checkpoints were kept):

- when its ``policy/`` *is* that checkpoint (the same ``env_steps``), it is played, and
  :attr:`Played.note` says so in one line;
- otherwise :class:`MissingCheckpoint` (one line): the plan retrains the run (training is
  deterministic, :func:`darom.experiments.plan.plan`).
"""
from __future__ import annotations

import functools
import os
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from darom.agents.policy_file import SPEC_FILE, WEIGHTS_FILE, find_policy, read_spec, write_folder
from darom.experiments import selection
from darom.validation import check_choice


LEGACY_RULE = "return"
"""The rule of a chunk keyed before its identity named one: every chunk until then played the checkpoint
training kept by ``"return"`` (``best_model.zip``), the only rule there was."""


class MissingCheckpoint(LookupError):
    """A run lacks the kept checkpoint policy its selection rule picks (the message is one line).

    :param reason: what is missing, without what to do (the plan's stale line adds "retraining")
    """

    def __init__(self, reason: str) -> None:
        super().__init__(f"{reason}: it must be retrained (training is deterministic)")
        self.reason = reason


@dataclass(frozen=True)
class Played:
    """What an evaluation of a run plays.

    :param path: a policy folder (``policies/step-<n>/`` or ``policy/``), or the run itself (a run
        without in-training evaluations plays its final model, :func:`darom.experiments.episodes.model_file`)
    :param env_steps: the env step of the picked checkpoint (``None``: the run's final model)
    :param note: one line when the run's ``policy/`` stands in for a missing ``policies/step-<n>/``
    """

    path: Path
    env_steps: int | None
    note: str | None = None


def table_rule(rule: str | None = None) -> str:
    """The selection rule a table plays by: ``rule``, else :data:`darom.experiments.selection.DEFAULT_RULE`
    (read at call time). No preset key names it: a preset's keys are its runs' config, and the rule must
    stay out of every training run's key.

    :raises ValueError: a name that is not one of :data:`darom.experiments.selection.RULES`
    """
    rule = rule or selection.DEFAULT_RULE
    check_choice("selection rule", rule, tuple(selection.RULES))
    return rule


def _name(run: Path) -> str:
    return "/".join(run.parts[-3:])


def picked_steps(run: str | os.PathLike, rule: str | None = None) -> int | None:
    """The env step of the checkpoint ``rule`` picks from a run's ``evals.csv`` (``None``: none evaluated)."""
    from darom.experiments.runs import load_evals

    rows = load_evals(run).to_dict("records")
    return int(selection.select(rows, table_rule(rule))["env_steps"]) if rows else None


def played(run: str | os.PathLike, rule: str | None = None) -> Played:
    """The checkpoint an evaluation of ``run`` plays under ``rule`` (module docstring).

    :param run: a training run folder, an archived run record, or a policy folder (played as it is)
    :param rule: a name of :data:`darom.experiments.selection.RULES` (default :func:`table_rule`)
    :raises MissingCheckpoint: the run keeps neither ``policies/step-<n>/`` of the pick nor a ``policy/`` of it
    """
    from darom.experiments.sac_run import policy_dir

    run, rule = Path(run), table_rule(rule)
    if find_policy(run) == run:  # a policy folder: exactly that actor
        steps = read_spec(run).get("env_steps")
        return Played(run, int(steps) if steps is not None else None)
    n = picked_steps(run, rule)
    if n is None:  # no in-training evaluations: the final model
        return Played(run, None)
    kept = policy_dir(run, n)
    if find_policy(kept) == kept:
        return Played(kept, n)
    shipped = find_policy(run)
    have = read_spec(shipped).get("env_steps") if shipped is not None else None
    if have is not None and int(have) == n:
        return Played(shipped, n, f"run {_name(run)} keeps no {kept.parent.name}/{kept.name}/ (selection rule "
                                  f"{rule!r} picks step {n}): its policy/ is that checkpoint, played")
    what = f"its policy/ is step {have}" if have is not None else "it ships no policy/"
    raise MissingCheckpoint(f"run {_name(run)} keeps no {kept.parent.name}/{kept.name}/ (selection rule {rule!r} "
                            f"picks step {n}) and {what}")


def played_record(record: str | os.PathLike, rule: str | None = None) -> Played:
    """:func:`played` of an archived run record (no SB3 model): a record without in-training evaluations
    plays its ``policy/`` (its final model), and one without that is :class:`MissingCheckpoint` too."""
    pick = played(record, rule)
    if pick.env_steps is None and find_policy(record) is None:
        raise MissingCheckpoint(f"run {_name(Path(record))} has no in-training evaluations and its record ships "
                                f"no policy/")
    return pick


def play_chunk(job: dict[str, Any]) -> list[dict[str, Any]]:
    """Play an evaluation chunk (:func:`darom.experiments.episodes.play_chunk`) from the checkpoint its
    ``selection_rule`` picks of its run (``job["play"]``, an archived record standing in, else ``job["run"]``)."""
    from darom.experiments.episodes import play_chunk as play

    source = job.get("play") or job.get("run")
    if not source:
        return play(job)
    pick = played(source, job.get("selection_rule"))
    if pick.note:
        print(pick.note, file=sys.stderr, flush=True)
    return play({**job, "run": str(pick.path)})


def reselect(run_dir: str | os.PathLike, rule: str | None = None) -> Path | None:
    """Make a run's ``policy/`` the checkpoint ``rule`` picks (copied from ``policies/step-<n>/`` when it
    differs: the run is *re-selected*); returns ``policy/``, or ``None`` when the run keeps no checkpoint of
    the pick (then ``policy/`` is left as it is)."""
    run_dir = Path(run_dir)
    try:
        pick = played(run_dir, rule)
    except MissingCheckpoint:
        return None
    target = run_dir / "policy"
    if pick.env_steps is None or pick.path == target:
        return find_policy(run_dir)
    current = find_policy(target)
    if current == target and read_spec(target).get("env_steps") == pick.env_steps:
        return target
    return write_folder(target, {f: functools.partial(shutil.copyfile, pick.path / f) for f in (WEIGHTS_FILE,
                                                                                             SPEC_FILE)})

