"""Bad input to every command and every notebook: one ``error:`` line, exit status 2, no
traceback, nothing written (issue 12, item 3).

The CLI cases run in this process through :func:`darom.cli.main` (an import of SB3 costs
seconds per subprocess); a few run as real ``python -m darom`` subprocesses. Every notebook
parameter is checked against the notebook's own validation cell here; tests/test_notebooks.py
runs bad parameters under real papermill. Then: kill anywhere (item 8).
"""
from __future__ import annotations

import contextlib
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from darom.cli import main
from darom.results.notebook import ParameterError

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
SMOKE = ["--preset", "smoke"]


def cli_cases(tmp: Path) -> list[tuple[list[str], str]]:
    """(argv, a fragment the error line must contain) for every flag of every command."""
    a_file = tmp / "a_file.txt"
    under_file = str(a_file / "x")
    bad_csv = tmp / "not_ngsim.csv"
    train = ["train", "--method", "darom-gru", "--difficulty", "easy", *SMOKE, "--out", str(tmp / "runs")]
    evaluate = ["evaluate", "--method", "mpc", "--difficulty", "easy", "--episodes", "1", "--seeds", "0",
                "--out", str(tmp / "eval")]
    cases = [
        # train: every flag
        (["train", "--method", "darom-lstm"], "unknown method 'darom-lstm'"),
        (["train", "--method", "mpc"], "controller, not a learned agent"),
        ([*train, "--difficulty", "extreme"], "unknown difficulty 'extreme'"),
        ([*train, "--seed", "-1"], "seed must be an integer >= 0"),
        ([*train, "--seed", "two"], "invalid int value: 'two'"),
        ([*train, "--seed", "nan"], "invalid int value: 'nan'"),
        ([*train, "--timesteps", "-5"], "timesteps must be an integer >= 1"),
        ([*train, "--timesteps", "0"], "timesteps must be an integer >= 1"),
        ([*train, "--preset", "huge"], "unknown preset 'huge'"),
        ([*train, "--delay-profile", "bogus"], "unknown delay profile 'bogus'"),
        ([*train, "--delay-profile", str(tmp / "missing.csv")], "not found"),
        ([*train, "--delay-profile", "[0, 3, 99]"], "outside [0, Ω_max=20]"),
        ([*train, "--delay-profile", "[0, 3"], "not a JSON list"),
        ([*train, "--max-delay", "-2"], "must be >= 0 steps"),
        ([*train, "--max-delay", "x"], "invalid int value"),
        ([*train, "--out", "/dev/null/x"], "'/dev/null' is not a folder"),
        ([*train, "--out", under_file], "is not a folder"),
        ([*train, "--set", "sac.learning_rate=abc"], "sac.learning_rate must be a number > 0, got str 'abc'"),
        ([*train, "--set", "sac.learning_rate=NaN"], "sac.learning_rate must be a finite number"),
        ([*train, "--set", "sac.learning_rate=-1e-4"], "sac.learning_rate must be a number > 0"),
        ([*train, "--set", "sac.bogus=1"], "unknown config key 'sac.bogus'"),
        ([*train, "--set", "sac.batch_size=-1"], "sac.batch_size must be an integer >= 1"),
        ([*train, "--set", "sac.batch_size=2.5"], "sac.batch_size must be an integer"),
        ([*train, "--set", "sac.gamma=1.5"], "sac.gamma must be a number in [0, 1]"),
        ([*train, "--set", "sac.ent_coef=auto_x"], "sac.ent_coef initial value"),
        ([*train, "--set", "sac.use_sde=maybe"], "sac.use_sde must be true or false"),
        ([*train, "--set", "bogus=1"], "unknown config key 'bogus'"),
        ([*train, "--set", "timesteps=-1"], "timesteps must be an integer >= 1"),
        ([*train, "--set", "checkpoint_freq=abc"], "checkpoint_freq must be an integer"),
        ([*train, "--set", "env.bogus=1"], "unknown config key 'bogus'"),
        ([*train, "--set", "env.warmup_s=NaN"], "'warmup_s' must be a finite number > 0"),
        ([*train, "--set", "env.collision_action=explode"], "unknown collision_action 'explode'"),
        ([*train, "--set", "sac=3"], "sac must be a dict"),
        ([*train, "--set", "novalue"], "--set expects key=value"),
        ([*train, "--device", "gpu0"], "unknown device 'gpu0'"),
        ([*train, "--bogus"], "unrecognized arguments: --bogus"),
        # evaluate: every flag
        (["evaluate", "--method", "darom-lstm"], "unknown method 'darom-lstm'"),
        ([*evaluate, "--difficulty", "extreme"], "unknown difficulty 'extreme'"),
        ([*evaluate, "--delay-profile", "gaussian"], "unknown delay profile 'gaussian'"),
        ([*evaluate, "--delay-profile", "[5, -1]"], "outside [0, Ω_max=20]"),
        ([*evaluate, "--episodes", "-1"], "episodes must be an integer >= 1"),
        ([*evaluate, "--episodes", "nan"], "invalid int value: 'nan'"),
        ([*evaluate, "--seeds", "-3"], "evaluation seed must be an integer >= 0"),
        ([*evaluate, "--seeds", "a"], "invalid int value: 'a'"),
        (["evaluate", "--method", "darom-gru", "--run", str(tmp / "nope")], "not a training run"),
        (["evaluate", "--method", "darom-gru"], "pass a training run directory"),
        ([*evaluate, "--workers", "0"], "workers must be an integer >= 1"),
        ([*evaluate, "--workers", "-2"], "workers must be an integer >= 1"),
        ([*evaluate, "--max-delay", "-1"], "must be >= 0 steps"),
        ([*evaluate, "--out", "/dev/null/x"], "'/dev/null' is not a folder"),
        ([*evaluate, "--out", under_file], "is not a folder"),
        ([*evaluate, "--env", "bogus=1"], "unknown config key 'bogus'"),
        ([*evaluate, "--env", "ego_time_limit_s=NaN"], "must be a finite number > 0"),
        ([*evaluate, "--env", "ego_time_limit_s=-4"], "must be a number > 0"),
        ([*evaluate, "--env", "reward.events.goal=abc"], "'reward.events.goal' must be a number"),
        ([*evaluate, "--json", "--bogus"], "unrecognized arguments: --bogus"),
        # bench
        (["bench", "gpu"], "unknown bench target 'gpu'"),
        (["bench", "env", "--difficulty", "x"], "unknown difficulty 'x'"),
        (["bench", "env", "--steps", "-5"], "--steps must be an integer >= 1"),
        (["bench", "env", "--steps", "nan"], "invalid int value: 'nan'"),
        (["bench", "mpc", "--episodes", "0"], "--episodes must be an integer >= 1"),
        (["bench", "train", "--seed", "-1"], "--seed must be an integer >= 0"),
        (["bench", "env", "--bogus", "1"], "unrecognized arguments"),
        # ngsim
        (["ngsim", str(tmp / "missing.csv")], "not found"),
        (["ngsim", str(bad_csv)], "lacks NGSIM column"),
        (["ngsim", str(a_file)], "lacks NGSIM column"),
        (["ngsim", str(bad_csv), "--out", "/dev/null/x.json"], "'/dev/null' exists and is not a folder"),
        (["ngsim", str(bad_csv), "--out", str(tmp)], "is a folder"),
        (["ngsim"], "the following arguments are required: csv"),
        # build-network
        (["build-network", "--out", "/dev/null/x"], "'/dev/null' is not a folder"),
        (["build-network", "--out", under_file], "is not a folder"),
        (["build-network", "--bogus"], "unrecognized arguments"),
        # report, claims, publish-notebooks
        (["report", "--preset", "bogus"], "unknown preset 'bogus'"),
        (["report", "--readme", "/dev/null/x"], "does not exist"),
        (["claims", "--figures", str(tmp / "missing")], "does not exist"),
        (["publish-notebooks", str(tmp / "missing"), str(tmp / "dst")], "no executed notebooks"),
        # preset keys of budgets and table protocols
        ([*train, "--set", "table_protocol=bogus"], "unknown table_protocol 'bogus'"),
        ([*train, "--set", 'timesteps={"hard": -1}'], "timesteps['hard'] must be an integer >= 1"),
        ([*train, "--set", 'timesteps_by_method={"darom-lstm": 5}'], "unknown method 'darom-lstm'"),
        # export-policy, archive verify
        (["export-policy", "--run", str(tmp)], "not a training run folder"),
        (["export-policy"], "the following arguments are required: --run"),
        (["archive", "verify", "--archive", str(tmp / "missing")], "no such folder of archived chunks"),
        (["archive", "verify", "--sample", "-1"], "--sample (0: every replayable chunk) must be an integer >= 0"),
        (["archive", "verify", "--seed", "-2", "--archive", str(tmp)], "--seed must be an integer >= 0"),
        (["archive", "verify", "--archive", str(tmp)], "none of its 0 chunks can be replayed"),
        (["archive", "check"], "invalid choice: 'check'"),
        # no or unknown command
        ([], "the following arguments are required: command"),
        (["frobnicate"], "invalid choice: 'frobnicate'"),
    ]
    return cases


def _run_in_process(argv: list[str]) -> tuple[int, str, str]:
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


def _files_under(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*")}


def test_every_cli_flag_rejects_bad_input_with_one_error_line(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # default outputs (./runs) would land here
    (tmp_path / "a_file.txt").write_text("not a folder\n")
    (tmp_path / "not_ngsim.csv").write_text("a,b\n1,2\n")
    before = _files_under(tmp_path)
    failures = []
    for argv, fragment in cli_cases(tmp_path):
        rc, out, err = _run_in_process(argv)
        lines = [line for line in err.splitlines() if line.strip()]
        if not (rc == 2 and len(lines) == 1 and lines[0].startswith("error:") and fragment in lines[0]
                and "Traceback" not in err and not out.strip()):
            failures.append(f"{argv}: rc={rc} stderr={err!r} stdout={out[:200]!r}")
    assert not failures, "\n".join(failures)
    assert _files_under(tmp_path) == before  # nothing written: no run, evaluation or network folder


def test_help_still_exits_zero():
    rc, out, err = _run_in_process(["train", "--help"])
    assert rc == 0 and "--delay-profile" in out and not err


@pytest.mark.parametrize("args,fragment", [
    (["train", "--method", "darom-gru", *SMOKE, "--set", "sac.learning_rate=abc"], "sac.learning_rate"),
    (["train", "--method", "darom-gru", *SMOKE, "--set", "sac.bogus=1"], "unknown config key 'sac.bogus'"),
    (["train", "--method", "darom-gru", *SMOKE, "--seed", "x"], "invalid int value: 'x'"),
    (["evaluate", "--method", "mpc", "--out", "/dev/null/x"], "'/dev/null' is not a folder"),
])
def test_real_cli_subprocess_prints_one_error_line(args, fragment, tmp_path):
    out = tmp_path / "runs"
    if args[0] == "train":
        args = [*args, "--out", str(out)]
    proc = subprocess.run([sys.executable, "-m", "darom", *args], capture_output=True, text=True, timeout=120,
                          cwd=tmp_path)
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert lines[0].startswith("error:") and fragment in lines[0] and "Traceback" not in proc.stderr
    assert not out.exists() and not any(tmp_path.iterdir())


# ----------------------------------------------------------------------------- notebooks
def _cells(path: Path) -> tuple[str, str]:
    """(the parameters cell, the cell after it that validates them) of a notebook."""
    cells = json.loads(path.read_text())["cells"]
    i = next(i for i, c in enumerate(cells) if "parameters" in c["metadata"].get("tags", []))
    return "".join(cells[i]["source"]), "".join(cells[i + 1]["source"])


def _bad_values(name: str, default: object) -> list[object]:
    bad: list[object] = [float("nan"), [1]]  # a NaN and a list are wrong for every parameter
    if isinstance(default, bool):
        bad.append("yes")
    elif isinstance(default, int):
        bad += ["two", -1, 2.5]
    elif isinstance(default, str):
        bad += [5, "/dev/null/x" if name.endswith("_DIR") else "bogus"]
    elif isinstance(default, dict):
        bad += ["{}"]
    return bad


def _validate_with(params_src: str, check_src: str, injected: str) -> None:
    ns: dict[str, object] = {}
    exec(params_src, ns)
    exec(injected, ns)
    ns["_ih"] = ["", params_src, injected]  # what IPython records of the cells run so far
    exec(check_src, ns)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_every_notebook_parameter_rejects_bad_values(path, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    params_src, check_src = _cells(path)
    defaults: dict[str, object] = {}
    exec(params_src, defaults)
    names = [n for n in defaults if n.isupper()]
    dirs = [n for n in names if n.endswith("_DIR")]
    redirect = "".join(f"{n} = {str(tmp_path / n.lower())!r}\n" for n in dirs)
    # input files (*_CSV) are relative to the notebooks' folder, papermill's working directory
    redirect += "".join(f"{n} = {str((path.parent / defaults[n]).resolve())!r}\n" for n in names if n.endswith("_CSV"))
    _validate_with(params_src, check_src, redirect)  # the defaults pass
    cases = [("BOGUS_PARAMETER = 1\n", "unknown parameter BOGUS_PARAMETER")]
    for name in names:
        cases += [(f"{name} = {value!r}\n".replace(" nan", " float('nan')"), f"parameter {name}")
                  for value in _bad_values(name, defaults[name])]
    failures = []
    for injected, fragment in cases:
        try:
            _validate_with(params_src, check_src, redirect + injected)
            failures.append(f"accepted: {injected.strip()}")
        except (ParameterError, ValueError) as exc:
            if fragment not in str(exc):
                failures.append(f"{injected.strip()}: message {exc!r} lacks {fragment!r}")
    assert not failures, "\n".join(failures)
    assert not any(tmp_path.iterdir())  # the output folders were never created


# ----------------------------------------------------------------------------- kill anywhere (item 8)
def _wait_for(path: Path, proc: subprocess.Popen, timeout: float = 240.0) -> None:
    import time

    deadline = time.monotonic() + timeout
    while not path.exists():
        if proc.poll() is not None:
            raise AssertionError(f"process ended (rc={proc.returncode}) before {path.name} appeared: "
                                 f"{proc.stderr.read() if proc.stderr else ''}")
        if time.monotonic() > deadline:
            proc.kill()
            raise AssertionError(f"{path} did not appear within {timeout} s")
        time.sleep(0.2)


@pytest.mark.sumo
@pytest.mark.slow
def test_a_run_killed_while_writing_a_checkpoint_resumes_from_the_previous_one(tmp_path):
    from darom.experiments import sac_run as _sac
    from darom.experiments.training import train
    from darom.experiments.runs import resolve_config, run_dir_for

    marker, out = tmp_path / "paused", tmp_path / "runs"
    kwargs = dict(method="no-encoder", difficulty="easy", seed=7, preset="smoke", overrides={"checkpoint_freq": 100})
    argv = [sys.executable, "-m", "darom", "train", "--method", "no-encoder", "--difficulty", "easy", "--seed", "7",
            "--preset", "smoke", "--set", "checkpoint_freq=100", "--out", str(out), "--no-progress"]
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT),
                                 "DAROM_TEST_PAUSE_IN_CHECKPOINT": f"200:{marker}"})
    _wait_for(marker, proc)
    proc.kill()  # SIGKILL: no handler runs, half of checkpoint step-200 is on disk
    proc.wait(timeout=30)
    run_dir = run_dir_for(resolve_config(**kwargs), out)
    half = run_dir / "checkpoint" / f"step-{200:012d}"
    assert (half / "replay_buffer.pkl").exists() and not (half / "checkpoint.json").exists()
    assert _sac.latest_checkpoint(run_dir).name == f"step-{100:012d}"
    assert not (run_dir / "done.json").exists() and not (run_dir / "failed.json").exists()
    train(**kwargs, out=out, progress_bar=False)
    done = json.loads((run_dir / "done.json").read_text())
    assert done["resumed_from"] == 100 and done["num_timesteps"] == 300
    assert [p.name for p in (run_dir / "checkpoint").glob("step-*")] == [f"step-{300:012d}"]


@pytest.mark.sumo
@pytest.mark.slow
def test_an_evaluation_killed_mid_way_keeps_its_finished_episodes(tmp_path):
    from darom.experiments.evaluation import evaluate

    out = tmp_path / "eval"
    argv = [sys.executable, "-m", "darom", "evaluate", "--method", "mpc", "--difficulty", "easy", "--episodes", "4",
            "--seeds", "0", "--env", "ego_time_limit_s=10", "--out", str(out)]
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    partial = out / "episodes.partial.json"
    _wait_for(partial, proc)
    proc.kill()
    proc.wait(timeout=30)
    kept = json.loads(partial.read_text())["rows"]
    assert 1 <= len(kept) < 4 and not (out / "summary.json").exists()
    kwargs = dict(method="mpc", difficulty="easy", episodes=4, seeds=[0], env_config={"ego_time_limit_s": 10})
    resumed = evaluate(**kwargs, out=out)
    assert resumed["resumed_episodes"] == len(kept) and not partial.exists()
    episodes = pd.read_csv(out / "episodes.csv")
    assert len(episodes) == 4 and episodes["seed"].is_unique
    fresh = evaluate(**kwargs)  # the same four episodes, none kept: the kill changed nothing
    assert fresh["resumed_episodes"] == 0
    for key in ("success_rate", "avg_return", "avg_velocity", "avg_jerk"):
        assert resumed[key]["mean"] == pytest.approx(fresh[key]["mean"])


STUB_CELL = """
import os, pathlib, time
pathlib.Path(OUTPUT_DIR, "ran.txt").open("a").write({name!r} + "\\n")
if os.environ.get("STUB_BLOCK_AT") == {name!r} and not pathlib.Path(OUTPUT_DIR, "unblock").exists():
    parent = os.getppid()
    pathlib.Path(OUTPUT_DIR, "blocked").write_text("1")
    while os.getppid() == parent:  # until killed with papermill (then the kernel ends itself)
        time.sleep(0.2)
"""


def _stub_notebooks(folder: Path, names: list[str]) -> None:
    import nbformat

    folder.mkdir()
    for name in names:
        params = nbformat.v4.new_code_cell('PRESET = "quick"\nJOBS = 1\nRUNS_DIR = ""\nFIGURES_DIR = ""\n'
                                           'OUTPUT_DIR = ""\nMETHOD = ""\nDIFFICULTY = ""')
        params.metadata["tags"] = ["parameters"]
        nb = nbformat.v4.new_notebook(cells=[params, nbformat.v4.new_code_cell(STUB_CELL.format(name=name))])
        nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
        nbformat.write(nb, folder / f"{name}.ipynb")


@pytest.mark.slow
def test_run_all_killed_between_notebooks_skips_the_finished_ones(tmp_path):
    """The real run_all.sh and real papermill on stub notebooks (DAROM_NOTEBOOK_DIR), three of six."""
    import signal

    venv = Path(sys.prefix)
    if not (venv / ".darom-stamp").exists():
        pytest.skip("run_all.sh needs the bootstrapped venv")
    names = ["00_formulation", "01_environment", "03_main_results"]
    _stub_notebooks(tmp_path / "nb", names)
    outputs = tmp_path / "outputs"
    env = {**os.environ, "DAROM_VENV": str(venv), "DAROM_NOTEBOOK_DIR": str(tmp_path / "nb"),
           "DAROM_OUTPUTS": str(outputs), "DAROM_RUNS": str(tmp_path / "runs"), "DAROM_NOTEBOOKS": " ".join(names),
           "PYTHONPATH": str(ROOT), "STUB_BLOCK_AT": "01_environment"}
    cmd = ["bash", str(ROOT / "run_all.sh"), "--preset", "smoke", "--jobs", "1"]
    out = outputs / "smoke"
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    _wait_for(out / "blocked", proc)
    os.killpg(proc.pid, signal.SIGKILL)  # the script, papermill and tee (our own session)
    proc.wait(timeout=30)
    assert (out / "00_formulation.ipynb").exists() and not (out / "01_environment.ipynb").exists()
    assert (out / "ran.txt").read_text().split() == ["00_formulation", "01_environment"]
    (out / "unblock").write_text("1")
    rerun = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stdout + rerun.stderr
    assert "00_formulation: done in an earlier run, skipped" in rerun.stdout
    assert (out / "ran.txt").read_text().split() == ["00_formulation", "01_environment", "01_environment",
                                                     "03_main_results"]
    assert all((out / f"{n}.ipynb").exists() for n in names)
    assert "02_training" not in rerun.stdout  # DAROM_NOTEBOOKS leaves the others out


def _recording_venv(folder: Path, real: Path) -> Path:
    """A venv whose python records ``-m darom grid`` calls (and prints the grid's JSON line) and
    ``-m papermill`` calls (and writes an empty executed notebook); anything else goes to the real
    interpreter."""
    (folder / "bin").mkdir(parents=True)
    py = folder / "bin" / "python"
    py.write_text(f"""#!/usr/bin/env bash
if [ "$1" = -m ] && [ "$2" = darom ] && [ "$3" = grid ]; then
  echo "$@" >> "{folder}/grid_args.txt"; echo '{{"failed": 0, "failed_runs": []}}'; exit 0
fi
if [ "$1" = -m ] && [ "$2" = papermill ]; then
  echo "$@" >> "{folder}/papermill_args.txt"; touch "$4"; exit 0
fi
exec "{real}" "$@"
""")
    py.chmod(0o755)
    return folder


@pytest.mark.parametrize("preset,extra,archived", [("quick", [], True), ("laptop", [], True),
                                                   ("laptop", ["--no-archive"], False), ("smoke", [], False),
                                                   ("laptop", ["--accept-archived"], True)])
def test_run_all_grid_uses_the_committed_archive(tmp_path, preset, extra, archived):
    """run_all.sh hands the grid and the notebooks figures/<preset>-episodes (a fresh machine gets the
    committed rows, curves and toy runs), except for smoke and with --no-archive."""
    venv = Path(sys.prefix)
    if not (venv / ".darom-stamp").exists():
        pytest.skip("run_all.sh needs the bootstrapped venv")
    fake = _recording_venv(tmp_path / "venv", Path(sys.executable))
    env = {**os.environ, "DAROM_VENV": str(fake), "DAROM_OUTPUTS": str(tmp_path / "outputs"),
           "DAROM_RUNS": str(tmp_path / "runs"),
           "DAROM_NOTEBOOKS": "grid 00_formulation 02_training 03_main_results 04_ablations 05_delay_profiles"}
    proc = subprocess.run(["bash", str(ROOT / "run_all.sh"), "--preset", preset, "--jobs", "1", *extra],
                          env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    args = (fake / "grid_args.txt").read_text().split()
    assert args[args.index("--preset") + 1] == preset and args[args.index("--out") + 1] == str(tmp_path / "runs")
    calls = [line.split() for line in (fake / "papermill_args.txt").read_text().splitlines()]
    assert [Path(c[2]).stem for c in calls] == ["00_formulation", "03_main_results", "02_training", "04_ablations",
                                               "05_delay_profiles"]
    assert ("--accept-archived" in args) == ("--accept-archived" in extra)  # only when asked: tables then say so
    if archived:
        assert args[args.index("--archive") + 1] == str(ROOT / "figures" / f"{preset}-episodes")
        assert all(c[c.index("ARCHIVE_DIR") + 1] == str(ROOT / "figures" / f"{preset}-episodes") for c in calls)
    else:
        assert "--archive" not in args and not any("ARCHIVE_DIR" in c for c in calls)


def test_run_all_rejects_an_unknown_option():
    proc = subprocess.run(["bash", str(ROOT / "run_all.sh"), "--archive-please"], capture_output=True, text=True)
    assert proc.returncode == 2 and "unknown option '--archive-please'" in proc.stderr and "--no-archive" in proc.stderr
