"""``python -m darom archive compare-legacy`` (darom.experiments.legacy): a smoke run, trained with real
SUMO and real SB3, made into a record as the archive of 2026-12-17 held it (no complete key in its
``done.json``, the preset's env keys only and no ``safety`` in its ``config.json``, its old folder name,
no policy), then trained again in another run folder: the two pair and compare equal, and a value
perturbed in the legacy files is named by row and field."""
from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from darom.experiments.legacy import compare_csv, compare_legacy, config_difference

ROOT = Path(__file__).resolve().parents[1]
CUT = {"timesteps": 200, "checkpoint_freq": 100, "eval_freq": 100, "eval_episodes": 1,
       "env.ego_time_limit_s": 10.0}


def _darom(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "darom", *args], capture_output=True, text=True, env=env, cwd=cwd,
                          timeout=300)


def make_legacy(run: Path, archive: Path, preset: dict) -> Path:
    """A finished run's record as the archive held it before complete keys: under its old folder name
    (:func:`darom.experiments.archive.legacy_run_name`), its config with the preset's env keys only and no
    ``safety``, its ``done.json`` without ``key``, ``commit`` and ``format``, no policy and no model."""
    from darom.experiments.archive import legacy_run_name

    config = json.loads((run / "config.json").read_text())
    old = {k: v for k, v in config.items() if k != "safety"}
    old.update(env=preset.get("env") or {}, train_env=preset.get("train_env") or {})
    dst = archive / "runs" / legacy_run_name(config, preset)
    dst.mkdir(parents=True)
    for name in ("curves.csv", "evals.csv", "best_model.json", "compute.json"):
        shutil.copyfile(run / name, dst / name)
    (dst / "config.json").write_text(json.dumps(old, indent=2, sort_keys=True))
    done = json.loads((run / "done.json").read_text())
    (dst / "done.json").write_text(json.dumps({k: v for k, v in done.items() if k not in ("key", "commit", "format")}))
    return dst


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """(legacy archive, run folder of the retrained run): DAROM-GRU Hard seed 0 trained twice."""
    from darom.experiments.presets import resolve_preset
    from darom.experiments.training import train

    base = tmp_path_factory.mktemp("legacy")
    preset = resolve_preset("smoke", CUT)
    first = train("darom-gru", "hard", 0, None, preset, base / "first", progress_bar=False)
    archive = base / "archive"
    make_legacy(first, archive, preset)
    shutil.rmtree(first)  # the run behind the archived record is gone
    train("darom-gru", "hard", 0, None, preset, base / "second", progress_bar=False)  # retrained
    return archive, base / "second"


def _rows(path: Path) -> list[dict]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def _perturb(path: Path, row: int, column: str, value: str) -> None:
    rows = _rows(path)
    rows[row - 1][column] = value
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


@pytest.mark.sumo
@pytest.mark.slow
def test_a_retrained_run_pairs_with_its_legacy_record_and_compares_equal(trained):
    archive, runs = trained
    proc = _darom("archive", "compare-legacy", "--archive", str(archive), "--runs", str(runs), "--json")
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["legacy records"] == 1 and result["pairs found"] == 1
    assert result["equal"] == 1 and result["differing"] == 0 and result["legacy records with no retrained run yet"] == 0
    (pair,) = result["pairs"]
    (retrained,) = runs.glob("darom-gru/hard/s0-*")
    assert pair["retrained"] == str(retrained) and pair["legacy"] != "darom-gru/hard/" + retrained.name  # old name
    curves, evals = pair["files"]["curves.csv"], pair["files"]["evals.csv"]
    assert curves["rows"][0] == curves["rows"][1] >= 2 and evals["rows"] == [2, 2]  # not a vacuous comparison
    assert pair["best_model_steps"][0] == pair["best_model_steps"][1] in (100, 200)
    assert ": equal: curves.csv equal" in result["lines"][0]
    text = _darom("archive", "compare-legacy", "--archive", str(archive), "--runs", str(runs))
    assert text.returncode == 0 and text.stdout.splitlines()[0] == result["lines"][0]
    assert "pairs found: 1" in text.stdout and "differing: 0" in text.stdout


@pytest.mark.sumo
@pytest.mark.slow
def test_a_perturbed_legacy_value_is_named_by_row_and_field(trained, tmp_path):
    archive, runs = trained
    copy = tmp_path / "archive"
    shutil.copytree(archive, copy)
    (legacy,) = copy.glob("runs/darom-gru/hard/s0-*")
    curves = _rows(legacy / "curves.csv")
    ret = float(curves[1]["episode_return"])
    _perturb(legacy / "curves.csv", 2, "episode_return", repr(ret * (1 + 1e-12)))  # within 1e-9 relative
    assert compare_legacy(copy, runs).pairs[0].equal
    _perturb(legacy / "curves.csv", 2, "episode_return", repr(ret + 0.25))
    _perturb(legacy / "evals.csv", 1, "collision_rate", "50.0")
    result = compare_legacy(copy, runs)
    (pair,) = result.pairs
    assert not pair.equal and result.summary()["differing"] == 1
    c, e = pair.tables
    assert c.first == (f"row 2 (env_steps {curves[1]['env_steps']}), field 'episode_return': "
                       f"legacy {ret + 0.25!r}, retrained {ret!r}")
    assert c.differing == {"episode_return": 1} and c.largest["episode_return"] == pytest.approx(0.25)
    assert e.first.startswith("row 1 (env_steps 100), field 'collision_rate': legacy 50.0, retrained ")
    assert "DIFFERS: curves.csv differs: row 2" in result.lines[0] and "evals.csv differs: row 1" in result.lines[0]
    # an integer is compared exactly: one env step off is a difference, and names the env-step column
    _perturb(legacy / "curves.csv", 2, "episode_return", repr(ret))
    _perturb(legacy / "curves.csv", 1, "env_steps", str(int(curves[0]["env_steps"]) + 1))
    c = compare_legacy(copy, runs).pairs[0].tables[0]
    assert c.first.startswith("row 1, field 'env_steps': ") and c.differing == {"env_steps": 1}


@pytest.mark.sumo
@pytest.mark.slow
def test_unpaired_records_say_why(trained, tmp_path):
    archive, runs = trained
    (retrained,) = runs.glob("darom-gru/hard/s0-*")
    assert compare_legacy(archive).unpaired[0][1] == "none trained yet"  # the archive alone has no new run
    busy = tmp_path / "busy" / "darom-gru" / "hard" / retrained.name
    shutil.copytree(retrained, busy, ignore=shutil.ignore_patterns("done.json", "policies", "checkpoint"))
    (busy / "progress.json").write_text(json.dumps({"steps": 120, "total": 200}))
    result = compare_legacy(archive, tmp_path / "busy")
    assert result.lines == [f"{result.unpaired[0][0].relative_to(archive / 'runs')}: no retrained run, {busy} "
                            f"still training at 120/200 steps"]
    (busy / "failed.json").write_text("{}")
    assert compare_legacy(archive, tmp_path / "busy").unpaired[0][1] == f"{busy} failed (its failed.json)"
    copy = tmp_path / "archive"
    shutil.copytree(archive, copy)
    (legacy,) = copy.glob("runs/darom-gru/hard/s0-*")
    config = json.loads((legacy / "config.json").read_text())
    (legacy / "config.json").write_text(json.dumps({**config, "timesteps": 100}))
    (why,) = [w for _, w in compare_legacy(copy, runs).unpaired]
    assert why == f"finished under another config only: darom-gru/hard/{retrained.name} differs in timesteps (100 -> 200)"
    summary = compare_legacy(copy, runs).summary()
    assert summary["pairs found"] == 0 and summary["legacy records with no retrained run yet"] == 1


@pytest.mark.sumo
@pytest.mark.slow
def test_bad_input_is_one_error_line(trained, tmp_path):
    archive, runs = trained
    for args, what in ((["--archive", str(tmp_path / "nope")], "error: --archive"),
                       (["--archive", str(archive), "--runs", str(tmp_path / "nope")], "error: --runs"),
                       (["--archive", str(runs)], "error: --archive"),  # a folder with no legacy record
                       (["--archive", str(archive), "--runs", str(runs), "--sample", "x"], "error: ")):
        proc = _darom("archive", "compare-legacy", *args)
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2 and len(lines) == 1 and lines[0].startswith(what), proc.stderr
        assert "Traceback" not in proc.stderr and not proc.stdout


def _table(path: Path, header: str, *rows: str) -> Path:
    path.write_text("\n".join((header, *rows)) + "\n")
    return path


def test_compare_csv_rules(tmp_path):
    head = "env_steps,episode_return,outcome,critic_loss"
    a = _table(tmp_path / "a.csv", head, "345,-115.63155784042878,success,", "579,-194.6679095246025,collision,0.5")
    assert compare_csv(a, a).equal and compare_csv(a, a).rows == (2, 2)
    b = _table(tmp_path / "b.csv", head, "345,-115.63155784042878,success,", "579,-194.6679095246025,timeout,0.5")
    assert compare_csv(a, b).first == "row 2 (env_steps 579), field 'outcome': legacy 'collision', retrained 'timeout'"
    assert compare_csv(a, b).largest == {"outcome": None}
    c = _table(tmp_path / "c.csv", head, "345,-115.63155784042878,success,0.0", "579,-194.6679095246025,collision,0.5")
    assert "field 'critic_loss': legacy None, retrained 0.0" in compare_csv(a, c).first  # empty is not zero
    d = _table(tmp_path / "d.csv", head, "345,-115.63155784042878,success,")
    assert compare_csv(a, d).first == "2 rows in the legacy file, 1 retrained (the first 1 equal)"
    e = _table(tmp_path / "e.csv", "env_steps,episode_return,outcome", "345,-115.63155784042878,success")
    assert compare_csv(a, e).first.startswith("columns only in the legacy file ['critic_loss']")
    f = _table(tmp_path / "f.csv", head, "345,-115.631557840,success,", "579,-194.6679095246025,collision,0.5")
    assert compare_csv(a, f).equal  # 4.3e-10 apart, 3.7e-12 relative: within 1e-9
    g = _table(tmp_path / "g.csv", head, "345,-115.63155,success,", "579,-194.6679095246025,collision,0.5")
    assert compare_csv(a, g).differing == {"episode_return": 1}  # 4.2e-8 relative
    assert compare_csv(a, g).largest["episode_return"] == pytest.approx(7.84042878e-6, rel=1e-6)
    h = _table(tmp_path / "h.csv", head, "346,-115.63155784042878,success,", "579,-194.6679095246025,collision,0.5")
    assert compare_csv(a, h).first == "row 1, field 'env_steps': legacy 345, retrained 346"  # ints exactly
    torn = _table(tmp_path / "torn.csv", head, "345,-115.6")
    with pytest.raises(ValueError, match="row 1 has 2 fields"):
        compare_csv(a, torn)


def test_config_difference_resolves_the_legacy_env_keys():
    from darom.experiments.presets import resolve_preset
    from darom.experiments.runs import resolve_config

    preset = resolve_preset("smoke", CUT)
    config = resolve_config("darom-gru", "hard", 0, preset)
    old = {k: v for k, v in config.items() if k != "safety"}
    old.update(env=preset["env"], train_env=preset["train_env"])
    assert config_difference(old, config) is None
    assert config_difference({**old, "preset": "laptop"}, config) is None  # the preset's name decides nothing
    assert config_difference(old, {**config, "env": {**config["env"], "backend": "traci"}}) is None  # speed only
    assert config_difference({**old, "sac": {**old["sac"], "batch_size": 64}}, config) == "sac.batch_size (64 -> 32)"
    changed = {**old, "env": {**old["env"], "reward": {"step_cost": 0.31}}}
    assert config_difference(changed, config) == "env.reward.step_cost (0.31 -> 0.3)"
