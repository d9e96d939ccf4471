"""``python -m darom settle``: the open comparisons' seeds at the next interim, planned from the decisions so
far, run (real SUMO and SB3, smoke preset, cut down), resumed after a kill, and a second call that finds its
work done; the laptop dry run over the committed figures; bad flags."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from darom import cli
from darom.experiments.runs import resolve_config
from darom.results import campaign
from darom.results import claims as C

ROOT = Path(__file__).resolve().parents[1]
CUT = ["--set", "timesteps=150", "--set", "checkpoint_freq=50", "--set", "env.ego_time_limit_s=10.0"]


def _snapshot(folder):
    return {str(p): p.stat().st_mtime_ns for p in Path(folder).rglob("*") if p.is_file()}


def _scores(rows):
    """Per-seed scores as run_scores_*.csv holds them: {(method, profile): [success per seed]}."""
    out = []
    for (method, profile), values in rows.items():
        for seed, v in enumerate(values):
            out.append({"method": method, "difficulty": "hard", "delay_profile": profile,
                        "protocol": C.INDEPENDENT, "run": seed, "success_rate": float(v), "collision_rate": 0.0,
                        "avg_velocity": 25.0, "override_share": 5.0})
    return pd.DataFrame(out)


def test_the_interims_are_a_preset_key_and_not_part_of_a_runs_config():
    assert C.preset_interims("laptop") == C.INTERIMS == (5, 10)  # the pre-registered looks
    assert C.preset_interims("smoke") == (2, 3)  # test-only (docs/preregistration.md)
    assert "claims_interims" not in resolve_config("darom-gru", "hard", 0, "laptop")  # run hashes unchanged


def test_a_decided_comparison_needs_no_more_seeds_only_the_open_ones_do():
    # claim 2 at n = 5: DAROM-GRU far above No Encoder (decided), level with the other three (open)
    rng = np.random.default_rng(0)
    gru = [90, 94, 88, 96, 92]
    rows = {("darom-gru", "uniform"): gru, ("no-encoder", "uniform"): [0, 2, 1, 3, 0]}
    for m in ("drl-ormoc", "darom-mlp", "darom-transformer"):
        rows[(m, "uniform")] = list(np.clip(np.array(gru) + rng.normal(0, 8, 5), 0, 100))
    scores = _scores(rows)
    need = campaign.open_needs(scores, "laptop", [2])[0]
    assert need.verdict.startswith("open") and need.n == 10
    assert ("no-encoder", "uniform") not in need.rows  # stopped at the first look
    v = C.check_claim(2, scores)  # and the claims table's "To settle" says the same: the open rows, seeds 5-9
    assert v.verdict == need.verdict and set(v.trains) == {m for m, _ in need.rows}
    assert set(v.trains.values()) == {(5, 6, 7, 8, 9)} and "no-encoder" not in v.settle
    assert v.settle.startswith("`python -m darom settle --preset laptop` (to n = 10, trains darom-gru, ")
    assert set(need.rows) == {("darom-gru", "uniform"), ("drl-ormoc", "uniform"), ("darom-mlp", "uniform"),
                              ("darom-transformer", "uniform")}
    targets = campaign.row_targets([need], max_seeds=7)
    assert set(targets.values()) == {7}  # never beyond --max-seeds
    gs = campaign.groups(targets, scores)
    assert [(g.table, g.n) for g in gs] == [("main", 7)] and "no-encoder" not in gs[0].methods
    # a decided claim needs nothing; one whose rows are missing needs all of them at the first interim
    assert campaign.open_needs(_scores({("darom-gru", "uniform"): [100] * 5}), "laptop", [1])[0].n is None
    pending = campaign.open_needs(scores, "smoke", [3])[0]
    assert pending.n == 2 and set(pending.rows) == {("darom-gru", "uniform"), ("darom-gru-nosc", "uniform")}


def test_what_settle_prints_at_the_end_names_the_seeds_an_inconclusive_claim_would_need():
    needs = [campaign.Need(1, "inconclusive", None, [], 14), campaign.Need(2, C.PENDING_FIRST, 5,
                                                                          [("darom-gru", "uniform")])]
    lines = campaign.describe(needs, campaign.Work([], [], 0, []), 2, "compute_training.csv")
    assert lines[0] == "claim 1: inconclusive; a decision needs about n = 14 seeds per row (beyond the design)"
    assert lines[1] == f"claim 2: {C.PENDING_FIRST}; needs n = 5 of darom-gru"


def test_the_estimate_scales_the_measured_steps_per_second():
    compute = pd.read_csv(ROOT / "figures" / "compute_training.csv")
    done = compute[(compute["method"] == "darom-gru") & (compute["difficulty"] == "hard") & compute["complete"]]
    minutes = campaign.minutes_per_run(compute, "darom-gru", "hard", 20_000)
    assert minutes == pytest.approx(20_000 / done["steps_per_wall_s"].median() / 60)
    unmeasured = compute[compute["method"] != "delayed-only-sc"]  # a row not measured yet: its variant without -sc
    assert campaign.minutes_per_run(unmeasured, "delayed-only-sc", "hard", 20_000) == \
        campaign.minutes_per_run(compute, "delayed-only", "hard", 20_000)
    own = compute[(compute["method"] == "delayed-only-sc") & (compute["difficulty"] == "hard") & compute["complete"]]
    if not own.empty:  # measured (the campaign trained it): its own runs, not its variant's
        assert campaign.minutes_per_run(compute, "delayed-only-sc", "hard", 20_000) == \
            pytest.approx(20_000 / own["steps_per_wall_s"].median() / 60)
    assert campaign.minutes_per_run(None, "darom-gru", "hard", 100) is None


def test_laptop_dry_run_over_the_committed_figures_lists_the_first_interim_and_writes_nothing(
        tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(ROOT)
    monkeypatch.setenv("DAROM_OUTPUTS", str(tmp_path / "outputs"))
    before = _snapshot(ROOT / "figures")
    readme = (ROOT / "README.md").stat().st_mtime_ns
    scores = C.read_scores(ROOT / "figures")
    rows = {side for claim in C.STATEMENTS for s in C.claim_specs(claim)
            for side in [s.x] + ([s.y] if s.y is not None else [])}

    def dry_run() -> dict:
        assert cli.main(["settle", "--preset", "laptop", "--dry-run", "--runs", str(tmp_path / "runs"), "--json"]) == 0
        return json.loads(capsys.readouterr().out.strip().splitlines()[-1])

    # the committed archive's records from before complete keys are refused, so seeds 0-4 of every row are to
    # be trained but those the campaign has archived under complete keys (a done.json with its key)
    records = {d: "key" in json.loads(d.read_text())
               for d in (ROOT / "figures" / "laptop-episodes").glob("runs/*/hard/s*-*/done.json")}
    seed = {d: (d.parents[2].name, int(d.parent.name[1:].split("-")[0])) for d in records}
    current = {seed[d] for d, keyed in records.items() if keyed}
    # each row to the n of the next interim of the claims still reading it (5: first; 10: a claim open at n = 5),
    # taken from the committed verdicts as a reader would: n = 10 where table_claims.csv says "open"
    claims = pd.read_csv(ROOT / "figures" / "table_claims.csv")
    n_of = {int(c): 10 if str(v).startswith("open") else 5 for c, v in zip(claims["claim"], claims["verdict"])
            if not str(v).startswith(("reproduced", "not reproduced"))}
    target = {}
    for claim, n in n_of.items():
        for spec in C.claim_specs(claim):
            for side in [spec.x] + ([spec.y] if spec.y is not None else []):
                target[side[0]] = max(target.get(side[0], 0), n)
    every = {(method, s) for method, n in target.items() for s in range(n)}
    monkeypatch.delenv("DAROM_ACCEPT_ARCHIVED", raising=False)
    got = {(t["method"], t["seed"]) for t in dry_run()["training_runs"]}
    assert got == every - current
    column = {(m, s) for v in C.check_claims(ROOT / "figures") for m, seeds in v.trains.items() for s in seeds}
    open_rows = {m for v in C.check_claims(ROOT / "figures") for m in v.trains}
    # "To settle" names what settle trains for it, and the seeds trained and archived whose rows are not merged
    assert {(m, s) for m, s in got if m in open_rows} <= column and column - got <= current
    held = {(m, s) for m, p in rows for s in campaign.seeds_held(scores, (m, p))}
    assert held and not column & held  # never a seed of a row the campaign has evaluated (DAROM-GRU's)
    monkeypatch.setenv("DAROM_ACCEPT_ARCHIVED", "1")  # accepted: only the seeds no record holds
    result = dry_run()
    got = {(t["method"], t["seed"]) for t in result["training_runs"]}
    assert got == every - set(seed.values())  # the 2026-12-17 records stand in for seeds 0-2 of their rows
    legacy = set(seed.values()) - current  # the 2026-12-17 records: seeds 0-2 of rows without -sc
    assert {s for _, s in legacy} <= {0, 1, 2} and not any(m.endswith("-sc") for m, _ in legacy)
    assert not got & legacy and {(m, s) for m, s in every - current if m.endswith("-sc")} <= got
    assert (result["estimated_wall_h"] > 0) == bool(got)
    assert any("compute_training.csv" in line for line in result["lines"])
    assert _snapshot(ROOT / "figures") == before and (ROOT / "README.md").stat().st_mtime_ns == readme
    assert not (tmp_path / "runs").exists() and not (tmp_path / "outputs").exists()


@pytest.mark.parametrize("argv, needle", [
    (["--preset", "nope"], "unknown preset 'nope'"),
    (["--hours", "0"], "--hours must be a number of hours > 0"),
    (["--max-seeds", "0"], "--max-seeds must be an integer >= 1"),
    (["--claims", "7"], "unknown claim 7"),
    (["--claims", "a"], "--claims 'a'"),
    (["--backend", "slurm"], "backend"),
    (["--jobs", "0"], "--jobs must be an integer >= 1"),
    (["--tables-only", "--dry-run"], "--tables-only and --dry-run exclude each other"),
])
def test_bad_settle_flags_are_one_error_line_before_anything_is_written(argv, needle, tmp_path, capsys):
    code = cli.main(["settle", "--preset", "smoke", "--figures", str(tmp_path / "fig"), "--runs",
                     str(tmp_path / "runs"), *argv])  # the last --preset wins
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("error: ") and needle in err[0]
    assert not any(tmp_path.iterdir())


def test_settle_writes_a_presets_own_folders_and_refuses_anothers_before_any_work(tmp_path, capsys):
    """``settle --preset quick`` writes figures/quick/ (it wrote the headline's figures/ and failed at the end,
    after playing its chunks); a figures folder of another preset is one error line before anything runs."""
    assert campaign.defaults("quick")["figures"] == Path("figures") / "quick"
    assert campaign.defaults("quick")["readme"] is None and campaign.defaults("laptop")["figures"] == Path("figures")
    code = cli.main(["settle", "--preset", "quick", "--tables-only", "--figures", str(ROOT / "figures"), "--runs",
                     str(tmp_path / "runs"), "--archive", str(tmp_path / "archive")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("error: ") and "preset laptop" in err[0]
    assert not any(tmp_path.iterdir())


def test_hours_stops_scheduling_training_runs_the_estimate_does_not_fit(tmp_path, capsys):
    code = cli.main(["settle", "--preset", "smoke", "--claims", "1", "--hours", "0.0001", "--figures",
                     str(tmp_path / "fig"), "--runs", str(tmp_path / "runs"), "--readme", str(tmp_path / "R.md"),
                     *CUT, "--json"])
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert code == 0 and result["trained"] == 0 and result["deferred"] == ["darom-gru seeds 0 1"]
    assert any("--hours 0.0001: not scheduled" in line for line in result["lines"])
    assert not (tmp_path / "runs").exists()


def _settle(tmp, *extra, timeout=600):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "DAROM_OUTPUTS": str(tmp / "outputs")}
    return subprocess.run([sys.executable, "-m", "darom", "settle", "--preset", "smoke", "--claims", "1",
                           "--jobs", "1", "--figures", str(tmp / "fig"), "--runs", str(tmp / "runs"),
                           "--readme", str(tmp / "README.md"), *CUT, *extra], capture_output=True, text=True,
                          env=env, cwd=ROOT, timeout=timeout)


@pytest.mark.slow
@pytest.mark.sumo
def test_settle_smoke_from_nothing_killed_resumed_and_then_done(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "DAROM_OUTPUTS": str(tmp_path / "outputs")}
    cmd = [sys.executable, "-m", "darom", "settle", "--preset", "smoke", "--claims", "1", "--jobs", "1",
           "--figures", str(tmp_path / "fig"), "--runs", str(tmp_path / "runs"),
           "--readme", str(tmp_path / "README.md"), *CUT]
    # 1. from nothing, killed once its first training run has finished
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    deadline, first = time.time() + 300, []
    while time.time() < deadline and not first and proc.poll() is None:
        first = list((tmp_path / "runs").glob("darom-gru/hard/s*/done.json"))
        time.sleep(0.5)
    assert first and proc.poll() is None, "the first training run did not finish, or the call ended early"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(30)
    assert not (tmp_path / "fig" / "table_claims.csv").exists()
    stamp = first[0].stat().st_mtime_ns
    # 2. the rerun resumes: the finished run is kept, the other one is trained, the tables are written
    done = _settle(tmp_path, "--json")
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert first[0].stat().st_mtime_ns == stamp and result["trained"] == 1 and result["evaluated"] == 1
    assert "1 cached" in done.stderr
    scores = pd.read_csv(tmp_path / "fig" / "run_scores_main.csv")
    gru = scores[scores["method"] == "darom-gru"]
    assert sorted(gru["run"]) == [0, 1] and set(gru["protocol"]) == {C.INDEPENDENT}  # every seed there is
    claims = pd.read_csv(tmp_path / "fig" / "table_claims.csv").set_index("claim")
    assert claims.loc[1, "n"] == 2 and claims.loc[1, "interim"] == "1 of 2 (n = 2)"  # smoke's first look
    assert not claims.loc[1, "verdict"].startswith("pending")
    assert result["open"]["1"] == claims.loc[1, "verdict"]
    assert "not reproduced" in (tmp_path / "README.md").read_text() or claims.loc[1, "verdict"] in \
        (tmp_path / "README.md").read_text()  # the README's blocks carry the verdict
    # 3. a second call finds its work done: it trains nothing, plays nothing, writes nothing, and says so
    before = _snapshot(tmp_path)
    again = _settle(tmp_path)
    assert again.returncode == 0, again.stderr[-3000:]
    assert "nothing trained or evaluated" in again.stdout and "claim 1: " + claims.loc[1, "verdict"] in again.stdout
    assert _snapshot(tmp_path) == before
    # 4. the notebooks' tables read every seed that exists: smoke's preset trains seed 0 only, settle made 2
    from darom.results.seeds import existing_seeds, table_summaries

    cut = {"timesteps": 150, "checkpoint_freq": 50, "env.ego_time_limit_s": 10.0}
    assert existing_seeds("darom-gru", "hard", "smoke", tmp_path / "runs", cut) == [0, 1]
    [row] = table_summaries("delay_profiles", "smoke", tmp_path / "runs", 1, ("uniform",), cut,
                            log=open(os.devnull, "w"))
    assert row["n_seeds"] == 2 and sorted(row["key"]["seeds"]) == [0, 1]

    # 5. --tables-only with an archive, on a figures folder whose tables are gone but for the scores: it trains
    # nothing and writes the decided row back at n = 2, although bringing the archive's rows back merged the
    # preset's one seed (smoke: seed 0) again (it also plays the rows that need no training: the MPC's)
    def gru(name):
        df = pd.read_csv(tmp_path / "fig" / name)
        return df[(df["method"] == "darom-gru") & (df["protocol"] == C.INDEPENDENT)].reset_index(drop=True)

    def claim_1():  # the claim settled here (the archive's restore brings rows of other claims back too)
        return pd.read_csv(tmp_path / "fig" / "table_claims.csv").set_index("claim").loc[1].to_dict()

    claims_then, scores_then = claim_1(), gru("run_scores_main.csv")
    for p in (tmp_path / "fig").glob("*.csv"):
        if not p.name.startswith("run_scores_"):
            p.unlink()
    runs_before = {k: v for k, v in _snapshot(tmp_path / "runs").items() if "done.json" in k or k.endswith(".zip")}
    back = _settle(tmp_path, "--tables-only", "--json", "--archive", str(tmp_path / "archive"))
    assert back.returncode == 0, back.stderr[-3000:]
    assert json.loads(back.stdout.strip().splitlines()[-1])["trained"] == 0
    assert claim_1() == claims_then
    pd.testing.assert_frame_equal(gru("run_scores_main.csv"), scores_then, check_dtype=False)  # MPC rows: NaN steps
    assert gru("table_main_results.csv")["n_seeds"].tolist() == [2]
    assert {k: v for k, v in _snapshot(tmp_path / "runs").items() if k in runs_before} == runs_before


def test_held_rows_are_the_rows_a_table_reads_at_more_seeds_than_the_preset_trains():
    from darom.results.settling import held_rows

    scores = _scores({("darom-gru", "uniform"): [99, 98, 97, 99, 98], ("no-encoder", "uniform"): [90, 91, 92],
                      ("darom-mlp", "uniform"): [90, 91, 92, 93, 94]})
    scores.loc[(scores["method"] == "darom-mlp") & (scores["run"] == 1), "run"] = 7  # seeds 0, 2, 3, 4, 7
    assert held_rows(scores, 3) == {("darom-gru", "uniform"): 5}  # no-encoder holds only the preset's 3
    assert held_rows(scores, 0) == {("darom-gru", "uniform"): 5, ("no-encoder", "uniform"): 3,
                                    ("darom-mlp", "uniform"): 1}  # only an unbroken 0..n-1 counts
    assert held_rows(scores.assign(carried_from="the 2026-12-17 run"), 0) == {}  # carried seeds are not its own
