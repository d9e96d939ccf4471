"""The grid (``python -m darom grid``) on the local backend and on a local Ray,
with real SUMO and real SB3 at a cut-down smoke preset; worker thread pools."""
import io
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from darom import cli
from darom.experiments.evaluation import evaluate
from darom.experiments.grid import run_grid, sync_archive
from darom.experiments.plan import plan
from darom.results.tables import summaries_frame
from darom.utils import config_hash
from darom.workers import THREAD_ENV_VARS

pytestmark = [pytest.mark.sumo, pytest.mark.slow]
ROOT = Path(__file__).resolve().parents[1]
# two runs (DAROM-GRU, Hard, seeds 0 and 1) and the delay-profile table's 5 rows x 2 seeds x 2 episodes
CUT = {"timesteps": 150, "checkpoint_freq": 50, "env.ego_time_limit_s": 10.0}
GRID = dict(tables="profiles", preset="smoke", seeds=[0, 1], overrides=CUT)
CLI_GRID = ["grid", "--preset", "smoke", "--tables", "profiles", "--seeds", "0", "1",
            *[a for k, v in CUT.items() for a in ("--set", f"{k}={v}")]]


def _darom(*args, timeout=300):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "darom", *args], capture_output=True, text=True, env=env,
                          cwd=ROOT, timeout=timeout)


def _table(result):
    return summaries_frame(json.loads(Path(p).read_text()) for p in result["summaries"])


def _stamps(folder):
    return {str(p): p.stat().st_mtime_ns for p in Path(folder).rglob("*") if p.name in ("done.json", "summary.json")}


@pytest.fixture(scope="module")
def ray_session():
    ray = pytest.importorskip("ray")
    ctx = ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ctx.address_info["gcs_address"]
    ray.shutdown()


@pytest.fixture(scope="module")
def local_grid(tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    proc = _darom(*CLI_GRID, "--jobs", "2", "--out", str(out), "--progress-interval", "1", "--json")
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out, json.loads(proc.stdout.strip().splitlines()[-1]), proc.stderr


def test_local_grid_trains_then_evaluates_and_reports_counts(local_grid):
    out, result, log = local_grid
    assert result["training"] == {"total": 2, "done": 2, "cached": 0, "failed": 0, "archived": 0}
    assert result["evaluation"] == {"total": 5, "done": 5, "cached": 0, "failed": 0, "partial": 0}
    table = _table(result)
    assert list(table["delay_profile"]) == ["uniform", "bimodal", "bursty", "triangular", "exponential"]
    assert set(table["n_seeds"]) == {2} and set(table["protocol"]) == {"independent training seeds"}
    assert len(list(out.glob("darom-gru/hard/s*/done.json"))) == 2
    # grid runs are the runs train() and evaluate() name: the notebooks find them cached
    assert plan("profiles", "smoke", [0, 1], out, CUT).trainings == []


def test_the_grid_reports_each_runs_progress(local_grid):
    out, _, log = local_grid
    for path in out.glob("darom-gru/hard/s*/progress.json"):
        p = json.loads(path.read_text())
        assert p["state"] == "finished" and p["steps"] == p["total"] == 150 and p["steps_per_s"] > 0
        assert p["episodes"] >= 1 and 0 <= p["success_last20"] <= 100
    assert len(list(out.glob("darom-gru/hard/s*/progress.json"))) == 2
    assert re.search(r"training: \d+ done, \d+ running, \d+ queued, \d+ waiting, \d+ cached, \d+ failed", log)
    assert re.search(r"darom-gru/hard/s[01] +\[#* *\] +\d+/150 steps +[\d.]+/s ETA", log), log[-2000:]
    assert "done train darom-gru/hard/s0" in log and "done eval darom-gru/hard/bursty (merged 2 chunks)" in log


def test_ray_grid_equals_local_grid_and_a_second_run_does_nothing(local_grid, ray_session, tmp_path):
    result = run_grid(**GRID, backend="ray", out=tmp_path, chunk_episodes=1)
    assert result["failed"] == 0 and result["done"] == 7, result
    pd.testing.assert_frame_equal(_table(result), _table(local_grid[1]))
    stamps = _stamps(tmp_path)
    again = run_grid(**GRID, backend="ray", out=tmp_path, chunk_episodes=1)
    assert (again["done"], again["cached"], again["failed"]) == (0, 7, 0)
    assert _stamps(tmp_path) == stamps


def test_merged_chunks_equal_a_single_process_evaluation(local_grid, tmp_path):
    out, _, _ = local_grid
    overrides = {**CUT, "table_episodes": 3}  # new evaluations of the same (cached) runs, 2 chunks per seed
    result = run_grid("profiles", "smoke", [0, 1], out=out, overrides=overrides, chunk_episodes=2, jobs=2,
                      profiles={"delay_profiles": ["bursty"]})
    assert result["training"]["cached"] == 2 and result["evaluation"]["done"] == 1
    row = plan("profiles", "smoke", [0, 1], out, overrides, 2, {"delay_profiles": ["bursty"]}).rows[0]
    merged = json.loads((row.out / "summary.json").read_text())
    assert len(list((row.out / "chunks" / config_hash(row.key)).glob("*.json"))) == 4
    single = evaluate("darom-gru", "hard", "bursty", 3, [0, 1], row.key["runs"], workers=2,
                      env_config={"ego_time_limit_s": 10.0}, out=tmp_path, episode_seeds=row.key["episode_seeds"])
    assert json.dumps(single, sort_keys=True) == json.dumps(merged, sort_keys=True)
    pd.testing.assert_frame_equal(pd.read_csv(row.out / "episodes.csv"), pd.read_csv(tmp_path / "episodes.csv"))


def test_a_killed_grid_resumes_with_only_the_missing_work(ray_session, tmp_path):
    args = [*CLI_GRID, "--backend", "ray", "--address", ray_session, "--out", str(tmp_path), "--json"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "darom", *args], cwd=ROOT, env=env, start_new_session=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    deadline = time.time() + 600  # a loaded machine (training beside the suite) takes minutes per run
    while not list(tmp_path.glob("darom-gru/hard/s*/done.json")) and time.time() < deadline:
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGKILL)  # the driver dies mid-grid; Ray drops its tasks
    proc.wait()
    finished = _stamps(tmp_path)
    checkpoints = {p.parents[2].name: json.loads(p.read_text())["num_timesteps"]
                   for p in tmp_path.glob("darom-gru/hard/s*/checkpoint/step-*/checkpoint.json")
                   if not (p.parents[2] / "done.json").exists()}
    assert 0 < len(finished) < 7, "the grid was not killed mid-way"
    rerun = _darom(*args, timeout=900)  # loaded (the campaign beside it): training runs ~1 step/s, beyond 300 s
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    result = json.loads(rerun.stdout.strip().splitlines()[-1])
    assert result["failed"] == 0 and result["cached"] == len(finished)
    assert result["done"] == 7 - len(finished)
    assert {p: t for p, t in _stamps(tmp_path).items() if p in finished} == finished  # finished work not redone
    for name, steps in checkpoints.items():  # a run killed mid-way resumed from its checkpoint
        assert json.loads((tmp_path / "darom-gru" / "hard" / name / "done.json").read_text())["resumed_from"] >= steps


def test_an_interrupted_grid_has_archived_each_run_it_finished(tmp_path):
    """A run joins the archive when it finishes, not at the grid's end: a grid killed after its first
    run (``--jobs 1``) leaves the record and policy of each run it said it finished in the archive, which a
    fresh machine restores instead of training it again, and no run it had not finished.

    The kill races the second run (150 steps take seconds, and the worker starts it while the grid is
    still archiving the first), so the test compares what the grid said with what it archived rather than
    assuming the second run was still training (CI at stop 47 saw it finish first)."""
    from darom.agents.policy_file import find_policy
    from darom.experiments.archive import archived_run

    out, archive = tmp_path / "runs", tmp_path / "archive"
    args = [*CLI_GRID, "--jobs", "1", "--out", str(out), "--archive", str(archive), "--progress-interval", "1"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "darom", *args], cwd=ROOT, env=env, start_new_session=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline, said, done = time.time() + 600, [], re.compile(r"done train (darom-gru/hard/s\d)")
    try:
        for line in proc.stdout:  # progress lines every second, so the deadline is looked at
            said += done.findall(line)
            if said or time.time() > deadline:
                break
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the grid dies before its end-of-grid archiving
        said += done.findall(proc.stdout.read())  # said before it died
        proc.wait()
    assert said, "no training run finished"
    assert proc.returncode == -signal.SIGKILL, "the grid ended before the kill: nothing was interrupted"
    entries = sorted(archive.glob("runs/darom-gru/hard/s*-*"))
    assert sorted(f"darom-gru/hard/{e.name.split('-')[0]}" for e in entries) == sorted(said)
    for entry in entries:  # each a finished run, with what a fresh machine restores
        assert (out / "darom-gru" / "hard" / entry.name / "done.json").exists()
        assert archived_run(entry) is not None and find_policy(entry) is not None


def test_a_failed_run_is_counted_and_named_and_the_grid_goes_on(local_grid):
    out, _, _ = local_grid
    (task,) = plan("profiles", "smoke", [0, 2], out, CUT).trainings  # seed 0 is cached, seed 2 is new
    bad = Path(task.job["run_dir"])
    ckpt = bad / "checkpoint" / f"step-{100:012d}"  # the layout of darom.experiments.sac_run.save_checkpoint
    ckpt.mkdir(parents=True)
    from darom.experiments.training import KEY_FILE, _key_record

    (bad / KEY_FILE).write_text(json.dumps(_key_record(task.job["config"])))  # started under today's key
    (ckpt / "checkpoint.json").write_text('{"num_timesteps": 100}')
    (ckpt / "model.zip").write_text("not a model")  # resuming from it fails
    result = run_grid("profiles", "smoke", [0, 2], out=out, overrides=CUT, jobs=2,
                      profiles={"delay_profiles": ["uniform"]})
    assert result["training"] == {"total": 2, "done": 0, "cached": 1, "failed": 1, "archived": 0}
    assert result["evaluation"] == {"total": 1, "done": 0, "cached": 0, "failed": 1, "partial": 0}
    assert set(result["failed_runs"]) == {"train darom-gru/hard/s2", "eval darom-gru/hard/uniform"}
    assert result["failed_runs"]["train darom-gru/hard/s2"]  # the error, in words
    assert result["summaries"] == [] and not (bad / "done.json").exists()
    # the other seed's chunk of the row ran and is kept for the rerun
    row = plan("profiles", "smoke", [0, 2], out, CUT, profiles={"delay_profiles": ["uniform"]}).rows[0]
    assert [Path(c.job["path"]).exists() for c in row.chunks] == [True, False]


def test_trained_only_evaluates_the_finished_rows_and_interim_tables_show_them(local_grid, tmp_path):
    from darom.results.interim import write_interim

    out, _, _ = local_grid  # DAROM-GRU, Hard, seeds 0 and 1 trained; the delay-profile rows evaluated
    runs_before = sorted(p.parent for p in out.glob("*/*/s*/config.json"))
    result = run_grid("main", "smoke", [0, 1], out=out, overrides=CUT, jobs=1, trained_only=True)
    assert sorted(p.parent for p in out.glob("*/*/s*/config.json")) == runs_before  # nothing trained
    assert result["training"]["done"] == 0 and result["failed"] == 0
    assert "train no-encoder/hard/s0" in result["skipped"] and "eval no-encoder/hard/uniform" in result["skipped"]
    assert "eval darom-gru/hard/uniform" not in result["skipped"]  # its runs are trained (and it is evaluated)
    table = _table(result)
    assert sorted(zip(table["method"], table["difficulty"])) == [
        ("darom-gru", "hard"), ("mpc", "easy"), ("mpc", "hard"), ("mpc", "medium")]

    folder = tmp_path / "interim"
    (folder).mkdir()
    (folder / "table_ablation.csv").write_text("stale")  # an earlier call's file must not survive
    interim = write_interim("smoke", out, folder, CUT, [0, 1])
    main = pd.read_csv(folder / "table_main_results.csv")
    assert sorted(main["method"]) == ["darom-gru", "mpc", "mpc", "mpc"]
    ablation = pd.read_csv(folder / "table_ablation.csv")
    assert list(ablation["label"]) == ["Full Augmented State"]  # the one ablation row evaluated
    # the profile rows still evaluated with this key (another test here re-evaluates one with other settings)
    cached = [r.id for r in plan("profiles", "smoke", [0, 1], out, CUT).rows if r.cached]
    assert len(pd.read_csv(folder / "table_delay_profiles.csv")) == len(cached) >= 1
    assert len(interim["tables"]["table_delay_profiles"]["missing"]) == 5 - len(cached)
    missing = interim["tables"]["table_main_results"]["missing"]
    assert "eval no-encoder/hard/uniform" in missing and "eval mpc/hard/uniform" not in missing
    claims = pd.read_csv(folder / "table_claims.csv").set_index("claim")
    assert "missing" in claims.loc[2, "test"]  # No Encoder's row is not there
    assert "missing" not in claims.loc[1, "test"]  # DAROM-GRU's row is there: 2 seeds, smoke's first look
    assert claims.loc[1, "n"] == 2 and claims.loc[1, "interim"] == "1 of 2 (n = 2)"  # test-only interims 2, 3
    assert (folder / "fig_reliable_hard.png").exists()  # DAROM-GRU against the MPC on Hard
    assert (folder / "fig_run_scores_hard.png").stat().st_size > 10_000  # every seed of every row (strips)
    assert set(pd.read_csv(folder / "run_scores_main.csv")["method"]) == {"darom-gru", "mpc"}  # evaluated rows only
    assert json.loads((folder / "interim.json").read_text())["claims"]["1"] == claims.loc[1, "verdict"]


def test_trained_only_keeps_the_runs_an_equivalent_finished_run_gives(local_grid, monkeypatch):
    import copy

    from darom.experiments.presets import PRESETS

    out, _, _ = local_grid
    monkeypatch.setitem(PRESETS, "smoke-copy", copy.deepcopy(PRESETS["smoke"]))  # equal but for its name
    p = plan("profiles", "smoke-copy", [0, 1, 2], out, CUT, trained_only=True)
    assert [t.id for t in p.trainings] == ["train darom-gru/hard/s0", "train darom-gru/hard/s1"]  # linked, not trained
    assert p.skipped[0] == "train darom-gru/hard/s2" and p.skipped[1:] == [r.id for r in p.rows]  # all need s2
    assert len(p.rows) == 5 and all(r.partial and not r.cached for r in p.rows)
    # the trained seeds' episodes are still played (and kept for the day seed 2 is trained)
    assert {c.job["eval_seed"] for r in p.rows for c in r.chunks} == {0, 1}
    assert all(set(c.deps) <= {t.id for t in p.trainings} for r in p.rows for c in r.chunks)  # only the links


def test_an_archive_brings_a_grids_rows_to_a_machine_that_lacks_its_runs(local_grid, tmp_path):
    from darom.experiments.archive import identity, restore
    from darom.results.interim import write_interim

    out, first, _ = local_grid
    archive = tmp_path / "archive"
    profiles = {"delay_profiles": ["uniform", "triangular"]}  # rows no other test re-evaluates
    p = plan("profiles", "smoke", [0, 1], out, CUT, profiles=profiles, archive=archive)
    assert not archive.exists()  # the plan only reads: it lists what the archive is to get
    assert len(p.to_store) == 4 and p.to_restore == [] and len(p.records) == 2
    sync_archive(p, out, archive)  # stores, plays nothing
    assert len(list(archive.glob("*.json"))) == 4  # 2 rows x 2 seeds, one chunk each
    # each entry keeps what playing it took (written beside the chunk by the grid), summed per row
    from darom.cli import main as darom_main
    from darom.experiments.compute import evaluation_compute

    spent = evaluation_compute(archive).set_index("profile")
    assert list(spent.index) == ["triangular", "uniform"] and (spent["chunks"] == 2).all()
    assert (spent["wall_s"] > 0).all() and (spent["cpu_s"] > 0).all() and (spent["episodes_unmeasured"] == 0).all()
    assert (spent["env_steps"] > spent["episodes"]).all() and (spent["hosts"] != "").all()
    assert darom_main(["compute", "--runs", str(out), "--archive", str(archive), "--eval-out",
                       str(tmp_path / "eval.csv"), "--json"]) == 0
    assert len(pd.read_csv(tmp_path / "eval.csv")) == 2
    # the finished runs' records went there too: curves and evaluations, never a model
    records = sorted(archive.glob("runs/darom-gru/hard/s*-*"))
    assert [r.name.split("-")[0] for r in records] == ["s0", "s1"]
    assert {p.name for p in records[0].iterdir()} >= {"config.json", "done.json", "curves.csv"}
    assert not list(archive.rglob("*.zip"))
    fresh = tmp_path / "fresh"  # another machine: no training run at all, a run folder at another path
    result = run_grid("profiles", "smoke", [0, 1], out=fresh, overrides=CUT, jobs=1,
                      profiles=profiles, archive=archive)  # not trained_only: no chunk needs a run, none trains
    assert result["training"] == {"total": 2, "done": 0, "cached": 0, "failed": 0, "archived": 2}
    assert not list(fresh.glob("*/*/s*/config.json"))
    # the learning curves and notebook 02's run come from the archive on that machine
    from darom.experiments.archive import record_or_train
    from darom.experiments.grid import load_grid_curves
    from darom.experiments.runs import load_curves

    (run0,) = out.glob("darom-gru/hard/s0-*")
    curves = load_grid_curves("delay_profiles", "smoke", fresh, CUT, archive=archive)
    pd.testing.assert_frame_equal(curves[("darom-gru", "hard")], load_curves(run0))
    assert load_grid_curves("delay_profiles", "smoke", fresh, CUT) == {}  # without the archive: none
    assert record_or_train("darom-gru", "hard", 0, None, "smoke", fresh, CUT, archive) == records[0]
    assert not list(fresh.glob("*/*/s*/config.json"))
    assert result["evaluation"] == {"total": 2, "done": 2, "cached": 0, "failed": 0, "partial": 0}
    before = _table(first).set_index("delay_profile").loc[["uniform", "triangular"]].reset_index()
    pd.testing.assert_frame_equal(_table(result)[before.columns], before)  # the same rows, from the archive

    # an archive holding one seed of a row: the row stays partial and writes no summary
    for f in archive.glob("*_s1_*.json"):
        f.unlink()
    other = tmp_path / "other"
    needs = plan("profiles", "smoke", [0, 1], other, CUT, profiles=profiles, archive=archive)
    (record1,) = archive.glob("runs/darom-gru/hard/s1-*")  # its chunks are gone, its record ships its policy:
    assert needs.trainings == [] and sorted(needs.archived) == ["train darom-gru/hard/s0", "train darom-gru/hard/s1"]
    assert {c.job.get("play") for r in needs.rows for c in r.chunks if "/s1-" in str(c.job["run"])} == {str(record1)}
    shutil.rmtree(record1 / "policy")  # ... played from there (darom.experiments.played); without it, it trains
    needs = plan("profiles", "smoke", [0, 1], other, CUT, profiles=profiles, archive=archive)
    assert [t.id for t in needs.trainings] == ["train darom-gru/hard/s1"]
    assert needs.archived == ["train darom-gru/hard/s0"]
    part = run_grid("profiles", "smoke", [0, 1], out=other, overrides=CUT, jobs=1, trained_only=True,
                    profiles=profiles, archive=archive)
    assert part["evaluation"]["partial"] == 2 and part["summaries"] == []
    assert not list(other.rglob("summary.json")) and len(list(other.rglob("s0_*.json"))) == 2
    interim = write_interim("smoke", other, tmp_path / "interim", CUT, [0, 1])
    assert "eval darom-gru/hard/triangular" in interim["tables"]["table_delay_profiles"]["missing"]

    # an entry is named by what decides its episodes (no path); one that lies about it is refused
    (entry,) = archive.glob("darom-gru_hard_uniform_s0_*.json")
    saved = json.loads(entry.read_text())
    assert saved["identity"]["run"].startswith("darom-gru/hard/s0-") and str(out) not in entry.read_text()
    job = {**saved["identity"], "run": str(fresh / saved["identity"]["run"]), "path": str(tmp_path / "a.json")}
    assert identity(job, fresh) == saved["identity"] and restore(job, fresh, archive)
    assert json.loads((tmp_path / "a.json").read_text()) == saved["episodes"]
    entry.write_text(json.dumps({**saved, "identity": {**saved["identity"], "eval_seed": 7}}))
    with pytest.raises(ValueError, match="does not hold the chunk"):
        restore({**job, "path": str(tmp_path / "b.json")}, fresh, archive)
    assert not (tmp_path / "b.json").exists()


def test_interim_carries_an_earlier_folders_rows_to_a_fresh_run_folder(local_grid, tmp_path):
    from darom.results.interim import write_interim

    out, _, _ = local_grid
    folder = tmp_path / "interim"
    write_interim("smoke", out, folder, CUT, [0, 1])
    before = {f.name: f.read_text() for f in folder.glob("*.csv")}
    assert "table_delay_profiles.csv" in before and "run_scores_delay_profiles.csv" in before
    fresh = tmp_path / "fresh"
    fresh.mkdir()
    alone = write_interim("smoke", fresh, tmp_path / "alone", CUT, [0, 1])  # without carry: nothing
    assert not list((tmp_path / "alone").glob("table_delay_profiles.*"))
    assert alone["tables"]["table_delay_profiles"]["carried"] == []
    again = write_interim("smoke", fresh, folder, CUT, [0, 1], carry=folder)  # into the folder it carries from
    after = {f.name: f.read_text() for f in folder.glob("*.csv")}
    for name in ("table_delay_profiles.csv", "run_scores_delay_profiles.csv", "table_ablation.csv"):
        old, new = pd.read_csv(io.StringIO(before[name])), pd.read_csv(io.StringIO(after[name]))
        pd.testing.assert_frame_equal(new.drop(columns=["label", "carried_from"]), old.drop(columns=["label"]))
        assert list(new["label"]) == [f"{x} †" for x in old["label"]]  # the numbers as they were, the rows marked
        assert set(new["carried_from"]) == {f"carried from {folder}"}  # its interim.json has no note: the path
    twice = write_interim("smoke", fresh, folder, CUT, [0, 1], carry=folder)  # a marked row is not marked twice
    assert twice["tables"] == again["tables"]
    assert pd.read_csv(folder / "table_delay_profiles.csv")["label"].tolist() == \
        pd.read_csv(io.StringIO(after["table_delay_profiles.csv"]))["label"].tolist()
    evaluated = json.loads((folder / "interim.json").read_text())
    assert again["tables"]["table_delay_profiles"]["evaluated"] == [] and evaluated["carried_from"] == str(folder)
    carried = again["tables"]["table_delay_profiles"]["carried"]
    assert len(carried) == len(pd.read_csv(folder / "table_delay_profiles.csv")) >= 1
    with pytest.raises(ValueError, match="preset 'smoke'"):
        write_interim("laptop", fresh, tmp_path / "x", None, None, carry=folder)
    with pytest.raises(ValueError, match="no interim.json"):
        write_interim("smoke", fresh, tmp_path / "y", CUT, [0, 1], carry=tmp_path / "alone" / "nothing")


def test_methods_narrow_a_grid_to_their_runs_and_rows(tmp_path):
    every = plan("main,ablation", "smoke", [0], tmp_path, CUT)
    some = plan("main,ablation", "smoke", [0], tmp_path, CUT, methods="mpc,linear-predictor")
    assert {r.id.split("/")[0] for r in some.rows} == {"eval mpc", "eval linear-predictor"}
    assert [t.id for t in some.trainings] == ["train linear-predictor/hard/s0"]
    assert [r.id for r in every.rows if r.id.startswith(("eval mpc/", "eval linear-"))] == [r.id for r in some.rows]
    assert len(every.trainings) > len(some.trainings) and not tmp_path.joinpath("eval").exists()


def test_interim_refuses_a_missing_run_folder(tmp_path, capsys):
    assert cli.main(["interim", "--preset", "laptop", "--runs", str(tmp_path / "nowhere")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and "nowhere" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("argv, needle", [
    (["--tables", "main,bogus"], "bogus"), (["--backend", "spark"], "spark"), (["--jobs", "0"], "jobs"),
    (["--seeds", "-1"], "-1"), (["--preset", "huge"], "huge"), (["--address", "auto"], "--backend ray"),
    (["--chunk-episodes", "0"], "chunk_episodes"), (["--set", "bogus=1"], "bogus"),
    (["--gpus-per-run", "-0.5"], "gpus_per_run"), (["--archive", "/dev/null/chunks"], "--archive"),
    (["--methods", "mpc,darom-gpt"], "darom-gpt"),
])
def test_bad_grid_input_is_one_error_line_before_anything_is_written(argv, needle, tmp_path, capsys):
    out = tmp_path / "runs"
    assert cli.main(["grid", "--preset", "smoke", "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and needle in err[0], err
    assert not out.exists()


def test_an_unwritable_run_folder_is_refused(capsys):
    assert cli.main(["grid", "--preset", "smoke", "--out", "/dev/null/runs"]) == 2
    assert capsys.readouterr().err.startswith("error: run folder '/dev/null/runs'")


def test_a_local_ray_without_the_gpus_asked_for_is_refused(tmp_path):
    proc = _darom(*CLI_GRID, "--backend", "ray", "--jobs", "1", "--gpus-per-run", "64", "--out", str(tmp_path / "r"))
    assert proc.returncode == 2 and "error: a task asks for 1.0 CPUs and 64.0 GPUs" in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr and not (tmp_path / "r").exists()


def test_the_package_never_imports_ray():
    code = ("import sys, darom, darom.experiments.grid, darom.experiments.jobs, darom.cli, darom.experiments.evaluation, darom.experiments.training, "
            "darom.workers, darom.experiments.progress; print('ray' in sys.modules)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.stdout.strip() == "False", proc.stderr


def test_workers_size_their_thread_pools_from_their_share_of_the_cores():
    code = """
import json
from darom.workers import cpu_count, thread_report, thread_share, worker_pool
for n in (1, 2):
    with worker_pool(n) as pool:
        print(json.dumps({"n": n, "share": thread_share(n), "reports": [r for r in pool.map(thread_report, [0] * n)]}))
"""
    env = {k: v for k, v in os.environ.items() if k not in THREAD_ENV_VARS}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                          env={**env, "PYTHONPATH": str(ROOT)}, timeout=120)
    assert proc.returncode == 0, proc.stderr
    for line in proc.stdout.strip().splitlines():
        got = json.loads(line)
        assert got["share"] == max(1, len(os.sched_getaffinity(0)) // got["n"])
        for report in got["reports"]:
            assert report["torch"] == got["share"]
            assert set(report["threadpoolctl"].values()) == {got["share"]}, report
            assert report["env"]["OMP_NUM_THREADS"] == str(got["share"])


def test_a_collection_worker_built_by_env_factory_sizes_its_threads():
    code = """
import json
from darom.agents.stack import env_factory
from darom.workers import thread_report
env = env_factory("mpc", "easy", threads=1)()
env.close()
print(json.dumps(thread_report()))
"""
    env = {k: v for k, v in os.environ.items() if k not in THREAD_ENV_VARS}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                          env={**env, "PYTHONPATH": str(ROOT)}, timeout=120)
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert report["env"]["OMP_NUM_THREADS"] == "1" and report["torch"] == 1
    assert set(report["threadpoolctl"].values()) == {1}, report


def test_a_pool_worker_exits_when_its_parent_is_killed():
    code = """
import os, time
from darom.workers import worker_pool
with worker_pool(1) as pool:
    print(pool.submit(os.getpid).result(), flush=True)  # the worker's pid
    pool.submit(time.sleep, 600)
    time.sleep(600)
"""
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, cwd=ROOT,
                              env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        worker = int(parent.stdout.readline())
        os.kill(worker, 0)  # alive while its parent is
        parent.kill()  # SIGKILL: no clean-up code of the parent runs
        parent.wait(timeout=30)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            try:  # gone, or a zombie that nobody has reaped yet (state Z)
                if Path(f"/proc/{worker}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z":
                    break
            except (FileNotFoundError, ProcessLookupError):
                break
            time.sleep(0.2)
        else:
            os.kill(worker, 9)
            pytest.fail("the pool worker outlived its killed parent by 30 s")
    finally:
        parent.kill()
