"""A shared run folder (issue 25): one writer per run, damaged caches named or rebuilt, a full disk.

The fast cases need no SUMO; the rest use real SUMO and real SB3 at the smoke preset with tiny
step counts: one short training run (module fixture) whose files are damaged one at a time,
two real ``python -m darom train`` / ``evaluate`` processes on one folder, and two grid drivers
on one run folder over one local Ray.
"""
from __future__ import annotations

import contextlib
import errno
import io
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from darom import artifacts, locks
from darom.cli import main
from darom.utils import DiskFull, atomic_write

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
TRAIN = ["train", "--method", "no-encoder", "--difficulty", "easy", "--preset", "smoke", "--timesteps", "100",
         "--set", "checkpoint_freq=50", "--set", "env.ego_time_limit_s=5", "--no-progress"]
EVAL_ENV = ["--env", "ego_time_limit_s=5"]


def _cli(argv: list[str]) -> tuple[int, str, str]:
    """``python -m darom`` in this process: (exit status, stdout, stderr)."""
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


def _darom(*args: str, **kwargs) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "darom", *args], cwd=ROOT, env=ENV, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, **kwargs)


def _one_error(rc: int, err: str, *fragments: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err and all(f in lines[0] for f in fragments), lines[0]
    return lines[0]


def _race(argv: list[str], files) -> tuple[subprocess.Popen, subprocess.Popen, dict, dict]:
    """Start two ``python -m darom`` processes with the same argv at once; returns (the one that
    wrote, the one that waited, their outputs, the mtimes of ``files()`` when the first one ended)."""
    procs = [_darom(*argv), _darom(*argv)]
    while all(p.poll() is None for p in procs):
        time.sleep(0.05)
    stamps = {str(p): p.stat().st_mtime_ns for p in files()}
    outputs = {}
    for p in procs:
        outputs[p.pid] = p.communicate(timeout=600)
        assert p.returncode == 0, outputs[p.pid][1][-3000:]
    waited = [p for p in procs if "waiting: " in outputs[p.pid][1]]
    assert len(waited) == 1, [o[1][-2000:] for o in outputs.values()]
    wrote = next(p for p in procs if p is not waited[0])
    return wrote, waited[0], outputs, stamps


def _wait_for(check, what: str, timeout: float = 240.0, procs: tuple = ()) -> None:
    deadline = time.monotonic() + timeout
    while not check():
        for p in procs:
            if p.poll() is not None:
                text = p.stderr.read()[-3000:] if p.stderr else ""
                raise AssertionError(f"a process ended (rc={p.returncode}) before {what}: {text}")
        if time.monotonic() > deadline:
            raise AssertionError(f"{what} did not happen within {timeout} s")
        time.sleep(0.1)


# ----------------------------------------------------------------------------- one writer (no SUMO)
HOLD = ("import sys, time\nfrom darom.locks import writer\nwith writer(sys.argv[1]):\n"
        "    open(sys.argv[2], 'w').write('held')\n    time.sleep(600)\n")


def _holder_process(folder: Path, marker: Path) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", HOLD, str(folder), str(marker)], env=ENV,
                            stderr=subprocess.PIPE, text=True)
    _wait_for(marker.exists, "the lock was taken", 60, (proc,))
    return proc


def test_a_second_writer_is_told_who_holds_the_folder_and_takes_over_from_a_killed_one(tmp_path, capsys):
    folder, marker = tmp_path / "run", tmp_path / "held"
    proc = _holder_process(folder, marker)
    try:
        holder = locks.busy(folder)
        assert holder["pid"] == proc.pid and holder["host"] == socket.gethostname()
        with pytest.raises(locks.Busy, match=f"is being written by pid {proc.pid} on host {socket.gethostname()}"):
            with locks.writer(folder, wait=False):
                pass
    finally:
        proc.send_signal(signal.SIGKILL)  # no handler runs: its holder record stays behind
        proc.wait(timeout=30)
    assert locks.busy(folder) is None and locks.holder(folder)["pid"] == proc.pid  # the kernel freed the lock
    with locks.writer(folder, wait=False):
        assert locks.holder(folder)["pid"] == os.getpid()
    err = capsys.readouterr().err
    assert f"warning: taking over {folder}: its last writer, pid {proc.pid} on host" in err
    assert locks.holder(folder) is None and locks.busy(folder) is None


def test_a_waiting_writer_says_whom_it_waits_for_and_goes_on_when_it_ends(tmp_path):
    folder, marker = tmp_path / "run", tmp_path / "held"
    proc = _holder_process(folder, marker)
    log = tmp_path / "waiter.err"
    with open(log, "w") as errors:
        waiter = subprocess.Popen([sys.executable, "-c", "import sys\nfrom darom.locks import writer\n"
                                   "with writer(sys.argv[1]):\n    print('got it')\n", str(folder)],
                                  env=ENV, stdout=subprocess.PIPE, stderr=errors, text=True)
    deadline = time.time() + 120  # until it says that it waits (its start is slow on a loaded machine)
    while "waiting:" not in log.read_text() and time.time() < deadline and waiter.poll() is None:
        time.sleep(0.2)
    assert waiter.poll() is None  # it waits
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    out, _ = waiter.communicate(timeout=60)
    err = log.read_text()
    assert waiter.returncode == 0 and out.strip() == "got it"
    assert f"waiting: {folder} is being written by pid {proc.pid} on host {socket.gethostname()}" in err
    assert "warning: taking over" in err


# ----------------------------------------------------------------------------- damaged files (no SUMO)
def test_the_json_reader_names_the_file_what_is_wrong_and_the_fix(tmp_path, capsys):
    path = tmp_path / "summary.json"
    path.write_text('{\n  "a": 1,\n  "b": [1, 2],\n')
    with pytest.raises(artifacts.DamagedArtifact) as info:
        artifacts.read_json(path, fix="rm it")
    assert str(info.value).startswith(f"{path} is damaged (cut off after ") and str(info.value).endswith("; to fix it: rm it")
    assert artifacts.read_json(tmp_path / "missing.json", fix="rm it") is None
    path.write_text('{"a": 1}')
    with pytest.raises(artifacts.DamagedArtifact, match="lacks 'key'"):
        artifacts.read_json(path, fix="x", check=artifacts.has_keys("key"))
    path.write_text("[1, 2")  # a rebuildable file: moved aside with a warning, then treated as missing
    assert artifacts.read_json(path, fix=None) is None and not path.exists()
    (aside,) = tmp_path.glob("summary.json.damaged-*")
    assert aside.read_text() == "[1, 2"
    assert f"warning: {path} is damaged (cut off after 5 bytes" in capsys.readouterr().err


def test_a_cut_off_csv_and_a_broken_zip_are_named(tmp_path):
    csv = tmp_path / "curves.csv"
    pd.DataFrame({"env_steps": [1, 2]}).to_csv(csv, index=False)
    assert list(artifacts.read_csv(csv, fix="f", columns=("env_steps",))["env_steps"]) == [1, 2]
    csv.write_bytes(csv.read_bytes()[:-1])
    with pytest.raises(artifacts.DamagedArtifact, match="cut off: its last line"):
        artifacts.read_csv(csv, fix="f")
    from darom.experiments.training import load_evals  # a run's in-training evaluations, read when it resumes

    (tmp_path / "evals.csv").write_text("env_steps,success_rate\n100,0")
    with pytest.raises(artifacts.DamagedArtifact, match=f"{tmp_path / 'evals.csv'} is damaged .*rm -r {tmp_path}"):
        load_evals(tmp_path)
    model = tmp_path / "model.zip"
    model.write_bytes(b"PK\x03\x04 not really")
    with pytest.raises(artifacts.DamagedArtifact, match=r"model.zip is damaged \(not a zip file"):
        artifacts.load_checked(model, lambda p: p, fix="f")


def test_a_torn_warm_state_is_moved_aside_and_built_again(tmp_path, capsys):
    from darom.scenario import warmstate as ws

    cache = ws.WarmStateCache(tmp_path)
    whole = '<?xml version="1.0"?>\n<snapshot>\n  <vehicle id="a"/>\n</snapshot>\n'
    built = []
    path = cache.get("k", lambda p: (built.append(p), Path(p).write_text(whole)))
    path.write_text(whole[:40])  # a copy cut short
    again = cache.get("k", lambda p: (built.append(p), Path(p).write_text(whole)))
    assert again == path and path.read_text() == whole and len(built) == 2
    assert "does not end with </snapshot>" in capsys.readouterr().err
    assert len(list(tmp_path.glob("warm-k.xml.damaged-*"))) == 1


def test_a_damaged_chunk_or_archive_entry_is_played_again(tmp_path, capsys):
    from darom.experiments.archive import read_chunk, restore, store

    job = {"method": "mpc", "difficulty": "easy", "profile": "uniform", "env_config": {}, "run": None,
           "eval_seed": 0, "a": 0, "b": 1, "episode_seeds": [1_000_003],
           "path": str(tmp_path / "out" / "s0_00000-00001.json")}
    Path(job["path"]).parent.mkdir()
    Path(job["path"]).write_text('[{"seed": 1, "outcome": "success"}, {"seed"')
    assert read_chunk(job["path"]) is None and not Path(job["path"]).exists()
    assert store(job, tmp_path / "out", tmp_path / "archive") is None  # nothing damaged is archived
    Path(job["path"]).write_text('[{"seed": 1, "outcome": "success"}]')
    entry = store(job, tmp_path / "out", tmp_path / "archive")
    Path(job["path"]).unlink()
    entry.write_text(entry.read_text()[:30])
    assert restore(job, tmp_path / "out", tmp_path / "archive") is False and not entry.exists()
    assert capsys.readouterr().err.count("warning: ") == 2


def test_a_torn_interim_folder_to_carry_is_named_with_its_fix(tmp_path):
    from darom.results.interim import read_carry

    (tmp_path / "interim.json").write_text('{"preset": "laptop", "over')
    with pytest.raises(artifacts.DamagedArtifact, match=f"interim.json is damaged .*git checkout -- {tmp_path}"):
        read_carry(tmp_path, "laptop")


# ----------------------------------------------------------------------------- a full disk
def _fail_half_way(tmp: str) -> None:
    with open(tmp, "w") as fh:
        fh.write("half of it")
    raise OSError(errno.ENOSPC, "No space left on device")


def test_a_write_that_runs_out_of_space_leaves_nothing_and_names_the_file(tmp_path):
    target = tmp_path / "runs" / "summary.json"
    with pytest.raises(DiskFull, match=f"no space left on the device to write {target} "):
        atomic_write(target, _fail_half_way)
    assert list((tmp_path / "runs").iterdir()) == []


def test_a_checkpoint_or_model_cut_short_by_a_full_disk_leaves_nothing(tmp_path):
    from darom.experiments import sac_run as _sac

    class Model:  # SB3's save methods as a full disk leaves them: part of the file, then ENOSPC
        num_timesteps = 50

        def save(self, path: str) -> None:
            _fail_half_way(path)

        def save_replay_buffer(self, path: str) -> None:
            Path(path).write_bytes(b"buffer")

    curves = _sac.CurvesCallback()
    with pytest.raises(DiskFull, match="model.zip"):
        _sac.save_checkpoint(Model(), tmp_path, curves)
    assert not (tmp_path / "checkpoint" / f"step-{50:012d}").exists()
    with pytest.raises(DiskFull, match="best_model.zip"):
        _sac._save_model(Model(), tmp_path / "best_model.zip")
    assert [p.name for p in tmp_path.rglob("*") if p.is_file()] == []


@pytest.fixture
def full_disk(tmp_path):
    """A real 1 MiB tmpfs, filled up (skipped where this process may not mount one)."""
    disk = tmp_path / "disk"
    disk.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(disk)],
                                           capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root); the monkeypatched cases above still run")
    try:
        (disk / "eval").mkdir()
        with contextlib.suppress(OSError), open(disk / "filler", "wb", buffering=0) as fh:
            while True:
                fh.write(b"x" * 4096)
        os.truncate(disk / "filler", (os.path.getsize(disk / "filler") // 4096 - 1) * 4096)  # one page free
        yield disk
    finally:
        subprocess.run(["umount", "-l", str(disk)], check=False)


@pytest.mark.sumo
def test_an_evaluation_into_a_full_disk_ends_with_one_line_naming_the_file(full_disk):
    out = full_disk / "eval"  # one page free: the lock's record fits, the episodes do not
    rc, _, err = _cli(["evaluate", "--method", "mpc", "--difficulty", "easy", "--episodes", "1", "--seeds", "0",
                       "--out", str(out), *EVAL_ENV])
    line = _one_error(rc, err, "error: no space left on the device to write ", str(out))
    assert "nothing of it was written" in line
    assert {p.name for p in out.iterdir()} <= {locks.LOCK_NAME}  # no partial artifact, no temp file, no record


# ----------------------------------------------------------------------------- real runs
@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """One finished smoke run (100 steps, checkpoints at 50 and 100) and its evaluation folder."""
    out = tmp_path_factory.mktemp("runs")
    proc = _darom(*TRAIN, "--out", str(out), "--json")
    stdout, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 0, stderr[-3000:]
    run_dir = Path(json.loads(stdout.strip().splitlines()[-1])["run_dir"])
    return out, run_dir


def _copy_run(trained, tmp_path: Path) -> tuple[Path, Path]:
    """A copy of the trained run folder to damage, and its run directory."""
    out, run_dir = trained
    shutil.copytree(out, tmp_path / "runs")
    return tmp_path / "runs", tmp_path / "runs" / run_dir.relative_to(out)


def _cut(path: Path, keep: int) -> None:
    path.write_bytes(path.read_bytes()[:keep])


@pytest.mark.sumo
@pytest.mark.slow
@pytest.mark.parametrize("name,keep,fragment", [
    ("config.json", 5, "config.json is damaged (cut off after 5 bytes"),
    ("done.json", 20, "done.json is damaged (cut off after 20 bytes"),
])
def test_a_damaged_run_file_is_one_error_line_with_its_fix(trained, tmp_path, name, keep, fragment):
    out, run_dir = _copy_run(trained, tmp_path)
    _cut(run_dir / name, keep)
    rc, _, err = _cli([*TRAIN, "--out", str(out)])
    _one_error(rc, err, f"{run_dir}/{fragment}", f"to fix it: rm -r {run_dir}, then run the same")


@pytest.mark.sumo
@pytest.mark.slow
def test_a_corrupt_model_is_named_before_an_episode_is_played(trained, tmp_path):
    out, run_dir = _copy_run(trained, tmp_path)
    _cut(run_dir / "model.zip", 3000)
    rc, _, err = _cli(["evaluate", "--method", "no-encoder", "--difficulty", "easy", "--episodes", "1",
                       "--seeds", "0", "--run", str(run_dir), "--out", str(tmp_path / "eval"), *EVAL_ENV])
    line = _one_error(rc, err, f"{run_dir / 'model.zip'} is damaged (not a zip file", f"rm -r {run_dir}")
    assert "Error: " not in line and not (tmp_path / "eval" / "summary.json").exists()


@pytest.mark.sumo
@pytest.mark.slow
@pytest.mark.parametrize("name", ["model.zip", "replay_buffer.pkl", "checkpoint.json", "curves.csv"])
def test_a_damaged_checkpoint_is_named_when_a_run_resumes(trained, tmp_path, name):
    out, run_dir = _copy_run(trained, tmp_path)
    (run_dir / "done.json").unlink()  # an unfinished run: it resumes from its last checkpoint, step 100
    ckpt = run_dir / "checkpoint" / f"step-{100:012d}"
    _cut(ckpt / name, 20)
    rc, _, err = _cli([*TRAIN, "--out", str(out)])
    _one_error(rc, err, f"{ckpt / name} is damaged (", f"to fix it: rm -r {ckpt}, then run the same")
    assert not (run_dir / "done.json").exists() and not (run_dir / "failed.json").exists()  # still resumable


def _evaluate_argv(run_dir: Path, out: Path) -> list[str]:
    """``python -m darom evaluate`` of the trained No Encoder run into ``out`` (2 Easy episodes)."""
    return ["evaluate", "--method", "no-encoder", "--difficulty", "easy", "--episodes", "2", "--seeds", "0",
            "--run", str(run_dir), "--out", str(out), "--json", *EVAL_ENV]


@pytest.mark.sumo
@pytest.mark.slow
def test_a_damaged_summary_is_rebuilt_from_its_episodes_and_a_damaged_partial_file_replayed(trained, tmp_path):
    _, run_dir = trained
    out = tmp_path / "eval"
    argv = _evaluate_argv(run_dir, out)
    rc, first, err = _cli(argv)
    assert rc == 0, err
    summary = json.loads((out / "summary.json").read_text())
    _cut(out / "summary.json", 40)  # the case: "Expecting property name ... (char 40)"
    rc, again, err = _cli(argv)
    assert rc == 0 and json.loads(again.splitlines()[-1]) == json.loads(first.splitlines()[-1]), err
    assert f"warning: {out / 'summary.json'} is damaged (cut off after 40 bytes" in err
    assert json.loads((out / "summary.json").read_text()) == summary  # rebuilt from episodes.csv, nothing played
    assert len(list(out.glob("summary.json.damaged-*"))) == 1

    (out / "summary.json").unlink()
    (out / "episodes.csv").unlink()
    (out / "episodes.partial.json").write_text('{"key": {"method": "no-en')
    rc, replayed, err = _cli(argv)
    assert rc == 0 and "episodes.partial.json is damaged" in err
    assert json.loads(replayed.splitlines()[-1]) == json.loads(first.splitlines()[-1])


@pytest.mark.sumo
@pytest.mark.slow
def test_two_train_processes_on_one_run_train_it_once(tmp_path):
    out = tmp_path / "runs"
    files = lambda: [*out.glob("*/*/*/done.json"), *out.glob("*/*/*/model.zip")]  # noqa: E731
    wrote, waited, outputs, stamps = _race([*TRAIN, "--out", str(out), "--json"], files)
    run_dir = Path(json.loads(outputs[wrote.pid][0].splitlines()[-1])["run_dir"])
    assert len(stamps) == 2  # the first to end had trained the run
    assert (f"waiting: {run_dir} is being written by pid {wrote.pid} on host {socket.gethostname()}"
            in outputs[waited.pid][1])
    assert json.loads(outputs[waited.pid][0].splitlines()[-1])["run_dir"] == str(run_dir)
    assert {str(p): p.stat().st_mtime_ns for p in files()} == stamps  # the second reused it, wrote nothing
    assert locks.busy(run_dir) is None and locks.holder(run_dir) is None


@pytest.mark.sumo
@pytest.mark.slow
def test_two_evaluate_processes_into_one_folder_play_it_once(trained, tmp_path):
    _, run_dir = trained
    out = tmp_path / "eval"
    argv = _evaluate_argv(run_dir, out)
    files = lambda: [p for p in (out / "summary.json", out / "episodes.csv") if p.exists()]  # noqa: E731
    wrote, waited, outputs, stamps = _race(argv, files)
    assert {Path(p).name for p in stamps} == {"summary.json", "episodes.csv"}
    assert f"waiting: {out} is being written by pid {wrote.pid}" in outputs[waited.pid][1]
    assert json.loads(outputs[waited.pid][0].splitlines()[-1]) == json.loads(outputs[wrote.pid][0].splitlines()[-1])
    assert {str(p): p.stat().st_mtime_ns for p in files()} == stamps  # the second reused it, wrote nothing


# ----------------------------------------------------------------------------- two grid drivers, one Ray
CUT = {"timesteps": 100, "checkpoint_freq": 50, "env.ego_time_limit_s": 5.0, "table_episodes": 1}
GRID = ["grid", "--preset", "smoke", "--tables", "profiles", "--seeds", "0", "--backend", "ray",
        "--progress-interval", "1", "--json", *[a for k, v in CUT.items() for a in ("--set", f"{k}={v}")]]


@pytest.fixture(scope="module")
def ray_address(tmp_path_factory):
    """A local Ray whose tasks pause a training run at its step-50 checkpoint until a go file exists
    (``_sac._pause_for_tests``): (its address, the marker a paused run writes, the go file)."""
    ray = pytest.importorskip("ray")
    folder = tmp_path_factory.mktemp("pause")
    marker, go = folder / "paused", folder / "go"
    os.environ["DAROM_TEST_PAUSE_IN_CHECKPOINT"] = f"50:{marker}:{go}"  # the workers inherit it
    try:
        ctx = ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    finally:
        del os.environ["DAROM_TEST_PAUSE_IN_CHECKPOINT"]
    yield ctx.address_info["gcs_address"], marker, go
    ray.shutdown()


@pytest.mark.sumo
@pytest.mark.slow
def test_two_grid_drivers_on_one_run_folder_train_each_run_once_and_agree(ray_address, tmp_path):
    from darom.experiments.evaluation import evaluate
    from darom.experiments.plan import plan
    from darom.results.tables import summaries_frame

    address, paused, go = ray_address
    out = tmp_path / "runs"
    args = [*GRID, "--address", address, "--out", str(out)]
    first = _darom(*args)
    _wait_for(paused.exists, "the first driver's training reached step 50", 300, (first,))  # and waits there
    holder = locks.holder(next(out.glob("darom-gru/hard/s0-*")))
    log = tmp_path / "second.log"
    with open(log, "w") as fh:
        second = subprocess.Popen([sys.executable, "-m", "darom", *args], cwd=ROOT, env=ENV, text=True,
                                  stdout=subprocess.PIPE, stderr=fh)
        _wait_for(lambda: "running elsewhere" in log.read_text(), "the second driver found the run taken", 300,
                  (second,))
        go.write_text("go")  # the first driver's training goes on
        out1, err1 = first.communicate(timeout=600)
        out2, _ = second.communicate(timeout=600)
    err2 = log.read_text()
    assert first.returncode == 0 and second.returncode == 0, err1[-3000:] + err2[-3000:]
    a, b = (json.loads(o.strip().splitlines()[-1]) for o in (out1, out2))
    assert a["failed"] == b["failed"] == 0 and a["training"]["done"] == 1 and b["training"]["done"] == 0
    assert (f"running elsewhere: train darom-gru/hard/s0 is being trained by pid {holder['pid']} "
            f"on host {holder['host']}") in err2
    assert "done train darom-gru/hard/s0 (trained elsewhere)" in err2 and "done train" not in err2.replace(
        "done train darom-gru/hard/s0 (trained elsewhere)", "")
    table_a, table_b = (summaries_frame(json.loads(Path(p).read_text()) for p in r["summaries"]) for r in (a, b))
    pd.testing.assert_frame_equal(table_a, table_b)
    # what one driver gives: each row evaluated in one process (the grid's merge equals it, tests/test_grid.py)
    rows = plan("profiles", "smoke", [0], out, CUT).rows
    single = [evaluate("darom-gru", "hard", r.key["delay_profile"], 1, r.key["seeds"], r.key["runs"],
                       env_config={"ego_time_limit_s": 5.0},
                       **({"interval": r.key["interval"]} if "interval" in r.key else {})) for r in rows]
    pd.testing.assert_frame_equal(table_a, summaries_frame(single))


def test_covered_steps_stop_at_a_sitting_that_was_never_recorded():
    from darom.experiments.compute import covered_steps

    def sitting(a, b):
        return {"steps_from": a, "steps_to": b}
    assert covered_steps([]) == 0
    assert covered_steps([sitting(0, 5000), sitting(5000, 10000)]) == 10000
    assert covered_steps([sitting(5000, 10000), sitting(0, 5000)]) == 10000  # order of the entries
    assert covered_steps([sitting(0, 5000), sitting(10000, 20000)]) == 5000  # a SIGKILLed sitting between
    assert covered_steps([sitting(0, 6000), sitting(5000, 10000)]) == 10000  # steps redone after a resume


def test_compute_rejects_a_bad_road_and_a_missing_folder(tmp_path, capsys):
    from darom.cli import main

    assert main(["compute", "--runs", str(tmp_path), "--road", "motorway"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: unknown --road 'motorway'; allowed: paper, steady"]
    assert main(["compute", "--runs", str(tmp_path / "nowhere")]) == 2
    assert "nowhere" in capsys.readouterr().err
    assert main(["compute", "--runs", str(tmp_path), "--archive", str(tmp_path / "no-archive")]) == 2
    assert capsys.readouterr().err.strip().splitlines() == \
        [f"error: --archive {tmp_path / 'no-archive'}: no such folder of evaluation chunks"]


def test_an_evaluation_is_named_by_its_runs_whatever_the_spelling_of_the_run_folder(tmp_path, monkeypatch):
    # chain of the bug: `grid --out runs` stored relative run paths, `run_all.sh` passes an absolute
    # --out, and every learned row of the quick tables was played again
    import json

    from darom.experiments.evaluation import cached_summary, evaluation_key

    monkeypatch.chdir(tmp_path)
    rel = "runs/darom-gru/hard/s0-0123456789"
    args = ("darom-gru", "hard", "uniform", 10, [0, 1])
    relative, absolute = evaluation_key(*args, [rel, rel]), evaluation_key(*args, [tmp_path / rel] * 2)
    assert relative == absolute and absolute["runs"] == [str(tmp_path / rel)] * 2
    assert evaluation_key(*args, [None, None])["runs"] == [None, None]  # a method without a run
    out = tmp_path / "eval"
    out.mkdir()
    stored = {**absolute, "runs": [rel, rel]}  # a summary written before the runs were absolute
    (out / "summary.json").write_text(json.dumps({"key": stored, "success_rate": {"mean": 50.0}}))
    assert cached_summary(out, absolute)["success_rate"]["mean"] == 50.0
    other = evaluation_key(*args, ["runs/darom-gru/hard/s0-9999999999"] * 2)
    assert cached_summary(out, other) is None  # another run is another evaluation


def test_a_waiter_that_comes_before_the_holders_record_still_names_it(tmp_path, capsys):
    """The writer takes the lock, then writes its record: a second writer in between names it anyway."""
    import threading

    from filelock import FileLock

    folder = tmp_path / "eval"
    folder.mkdir()
    taken = threading.Event()

    def writer_without_record_yet():  # holds the lock, writes its record 0.3 s later, ends 0.3 s after
        lock = FileLock(str(folder / locks.LOCK_NAME))
        lock.acquire()
        taken.set()
        time.sleep(0.3)
        (folder / locks.HOLDER_NAME).write_text(json.dumps({"pid": 4242, "host": "elsewhere", "started": 0}))
        time.sleep(0.3)
        (folder / locks.HOLDER_NAME).unlink()
        lock.release()
    helper = threading.Thread(target=writer_without_record_yet)
    helper.start()
    assert taken.wait(10)
    with locks.writer(folder):
        pass
    helper.join()
    assert "is being written by pid 4242 on host elsewhere" in capsys.readouterr().err
