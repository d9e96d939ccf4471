"""Issue 35 item 2: the played checkpoint is chosen at evaluation time by the selection rule, from the
run's ``evals.csv`` and its kept ``policies/step-<n>/``, so deciding the rule anew re-selects a run's
played model without retraining it (:mod:`darom.experiments.played`).

One DAROM-GRU Hard smoke run (real SB3, real SUMO) with in-training evaluations is trained once by the
grid, with an archive. Then ``selection.DEFAULT_RULE`` is changed (monkeypatched in this process: the
chunk jobs carry the rule to their workers): the training key is unchanged, the chunk key is not, the plan
trains nothing, the grid replays the row from the new pick (its ``model_env_steps``), the run's files
are untouched, and the archive's record ships the new pick. A machine with only the archive plays the
record's ``policy/`` when it is the pick (one note), and retrains the run when it is not (one stale line).
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

pytestmark = [pytest.mark.sumo, pytest.mark.slow]
CUT = {"timesteps": 200, "checkpoint_freq": 200, "eval_freq": 40, "eval_episodes": 1,
       "env.ego_time_limit_s": 10.0}
GRID = dict(tables="ablation", preset="smoke", methods=["darom-gru"], jobs=1, overrides=CUT)


def _plan(out: Path, archive: Path):
    from darom.experiments.plan import plan

    return plan(GRID["tables"], GRID["preset"], out=out, overrides=CUT, methods=GRID["methods"], archive=archive)


def _files(run_dir: Path) -> dict[str, int]:
    """The mtime of every file training wrote (the policy/ the archive ships is re-selected: left out)."""
    return {p.relative_to(run_dir).as_posix(): p.stat().st_mtime_ns for p in run_dir.rglob("*")
            if p.is_file() and p.relative_to(run_dir).parts[0] not in ("policy", "logs")}


def _summary(p) -> dict:
    return json.loads((p.rows[0].out / "summary.json").read_text())


def test_a_new_rule_reselects_the_played_checkpoint_without_retraining(tmp_path, monkeypatch):
    from darom.agents.policy_file import read_spec
    from darom.experiments import selection
    from darom.experiments.archive import run_entry
    from darom.experiments.grid import run_grid
    from darom.experiments.played import MissingCheckpoint, played
    from darom.experiments.runs import load_evals, run_key

    out, archive = tmp_path / "runs", tmp_path / "archive"
    first = run_grid(out=out, archive=archive, **GRID)
    assert first["training"]["done"] == 1 and first["failed"] == 0
    p0 = _plan(out, archive)
    run_dir = Path(p0.rows[0].key["runs"][0])
    config = json.loads((run_dir / "config.json").read_text())
    evals = load_evals(run_dir).to_dict("records")
    assert len(evals) == 5 and len(list((run_dir / "policies").glob("step-*"))) == 5  # every checkpoint kept
    old_rule = selection.DEFAULT_RULE
    old_pick = int(selection.select(evals, old_rule)["env_steps"])
    assert _summary(p0)["model_env_steps"] == str(old_pick)
    assert read_spec(run_entry(archive, run_dir, out) / "policy")["env_steps"] == old_pick  # the record ships it
    others = [r for r in selection.RULES if int(selection.select(evals, r)["env_steps"]) != old_pick]
    assert others, f"every rule picks step {old_pick} of {evals}: the run cannot show a re-selection"
    new_rule = others[0]
    new_pick = int(selection.select(evals, new_rule)["env_steps"])
    old_key, old_row = run_key(config), p0.rows[0].key
    trained = _files(run_dir)

    monkeypatch.setattr(selection, "DEFAULT_RULE", new_rule)
    p1 = _plan(out, archive)
    assert run_key(config) == old_key  # the training key does not hold the rule
    assert p1.trainings == [] and len(p1.cached_trainings) == 1
    assert not [n for n in p1.notes if n.startswith("run ")], p1.notes  # no run is stale
    assert p1.rows[0].key != old_row and p1.rows[0].key["selection_rule"] == new_rule and not p1.rows[0].cached
    assert {c.job["selection_rule"] for c in p1.rows[0].chunks} == {new_rule}
    again = run_grid(out=out, archive=archive, **GRID)
    assert again["training"] == {"total": 1, "done": 0, "cached": 1, "failed": 0, "archived": 0}
    assert _summary(p1)["model_env_steps"] == str(new_pick)  # the row plays the new rule's pick
    assert _files(run_dir) == trained  # nothing trained, nothing of training rewritten
    assert read_spec(run_dir / "policy")["env_steps"] == new_pick  # the run re-selected
    record = run_entry(archive, run_dir, out)
    assert read_spec(record / "policy")["env_steps"] == new_pick  # the archive ships the new pick

    # a fresh machine with only the archive: the record's policy/ is the pick -> played from it, saying so
    fresh = tmp_path / "fresh"
    for chunk in archive.glob("darom-gru_*.json"):
        chunk.unlink()  # the row's episodes must be played again
    p2 = _plan(fresh, archive)
    assert p2.trainings == [] and p2.archived and all(c.job.get("play") == str(record) for c in p2.rows[0].chunks)
    assert any("its policy/ is that checkpoint, played" in n for n in p2.notes), p2.notes
    assert played(record, new_rule).path == record / "policy"
    # ... and when it is not (the old rule's pick): one line, and the run is trained again
    monkeypatch.setattr(selection, "DEFAULT_RULE", old_rule)
    with pytest.raises(MissingCheckpoint, match=f"picks step {old_pick}"):
        played(record)
    p3 = _plan(fresh, archive)
    assert len(p3.trainings) == 1 and not p3.archived
    assert any(f"picks step {old_pick}) and its policy/ is step {new_pick}; retraining" in n for n in p3.notes), \
        p3.notes
    # a finished run here that lost the pick's policies/step-<n>/ is stale too: trained again (set aside first)
    from darom.experiments.sac_run import policy_dir

    shutil.rmtree(policy_dir(run_dir, old_pick))
    shutil.rmtree(out / "eval")  # (else the old rule's chunks played at first are here: nothing needs the run)
    p4 = _plan(out, archive)
    assert [t.job.get("retrain") for t in p4.trainings] == [True] and p4.cached_trainings == []
    assert any(n.startswith("run darom-gru/hard/") and n.endswith("; retraining") and "keeps no policies/step-" in n
               for n in p4.notes), p4.notes


def test_a_run_without_the_picked_checkpoint_cannot_be_played(tmp_path):
    """A run that kept no ``policies/step-<n>/`` of the pick (nor a ``policy/`` of it) cannot be played:
    one line naming the missing checkpoint, the pick and what the run ships."""
    from darom.experiments.played import MissingCheckpoint, played
    from darom.experiments.sac_run import policy_dir
    from darom.experiments.selection import DEFAULT_RULE, select

    run = tmp_path / "darom-gru" / "hard" / "s0-abc"
    run.mkdir(parents=True)
    (run / "evals.csv").write_text("env_steps,success_rate,collision_rate,avg_return\n40,0,100,-1000\n"
                                   "80,100,0,-300\n")
    assert int(select([{"env_steps": 40, "success_rate": 0, "collision_rate": 100, "avg_return": -1000},
                       {"env_steps": 80, "success_rate": 100, "collision_rate": 0, "avg_return": -300}],
                      DEFAULT_RULE)["env_steps"]) == 80
    with pytest.raises(MissingCheckpoint, match="keeps no policies/step-000000000080/.*ships no policy/"):
        played(run)
    policy_dir(run, 80).mkdir(parents=True)  # an empty folder is no policy
    with pytest.raises(MissingCheckpoint):
        played(run)
