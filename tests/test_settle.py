"""``settle --dry-run`` plans only what the open comparisons need at the next interim, with compute from the
measured runs; decided claims and stopped comparisons need nothing."""
import json

import pandas as pd

from darom import cli
from darom.results import claims
from darom.results.settle import settle_plan

from tests.test_claims import _scores


def _folder(tmp_path, scores):
    scores.to_csv(tmp_path / "run_scores_main.csv", index=False)
    pd.DataFrame([{"method": m, "difficulty": "hard", "seed": 0, "road": "paper", "preset": "laptop",
                   "env_steps": 20000, "run": "r", "wall_s": w, "cpu_s": w, "sittings": 1, "steps_per_wall_s": 1.0,
                   "complete": True} for m, w in (("darom-gru", 1000.0), ("delayed-only", 600.0),
                                                  ("no-encoder", 400.0))]).to_csv(tmp_path / "compute_training.csv",
                                                                                  index=False)
    return tmp_path


def test_pending_claims_need_seeds_3_and_4_of_their_rows(tmp_path):
    plan = settle_plan(_folder(tmp_path, _scores(n=3)), "laptop")
    assert all(c["next_n"] == claims.INTERIMS[0] for c in plan["claims"].values())
    gru = [t["seed"] for t in plan["training"] if t["method"] == "darom-gru"]
    assert gru == [3, 4]  # one training run per seed, shared by the five profile rows
    sc = [t for t in plan["training"] if t["method"] == "delayed-only-sc"]
    assert [t["seed"] for t in sc] == [3, 4] and sc[0]["wall_s"] == 600.0  # its variant without SC's compute
    assert {e["delay_profile"] for e in plan["evaluations"] if e["method"] == "darom-gru"} == \
        {"uniform", *claims.PROFILES}
    assert plan["hours"] > 0


def test_decided_and_stopped_comparisons_need_nothing(tmp_path):
    # claim 1 decided at n = 5; claim 2: three comparisons decided, the one against DAROM-MLP open
    high = [99.0, 100.0, 98.5, 99.5, 100.0]
    low = [20.0, 22, 18, 21, 19]
    scores = _scores(n=5, success={"darom-gru": high, "no-encoder": low, "drl-ormoc": low, "darom-transformer": low,
                                   "darom-mlp": [90.0, 100, 95, 85, 100]}, collision_rate={"darom-gru": [0.0]})
    plan = settle_plan(_folder(tmp_path, scores), "laptop")
    assert plan["claims"][1]["verdict"] == claims.REPRODUCED and plan["claims"][1]["next_n"] is None
    two = plan["claims"][2]
    assert two["verdict"].startswith("open") and two["next_n"] == 10
    assert two["rows"] == ["darom-gru/uniform", "darom-mlp/uniform"]  # No Encoder etc. have stopped
    assert "--seeds 0 1 2 3 4 5 6 7 8 9" in two["command"]


def test_cli_dry_run_and_its_errors(tmp_path, capsys):
    folder = _folder(tmp_path, _scores(n=3))
    assert cli.main(["settle", "--preset", "laptop", "--figures", str(folder), "--dry-run", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["training runs"] > 0 and "claim 4" in out
    assert cli.main(["settle", "--figures", str(folder)]) == 2
    assert "error: settle runs only with --dry-run" in capsys.readouterr().err
    assert cli.main(["settle", "--preset", "huge", "--figures", str(folder), "--dry-run"]) == 2
    assert "error: unknown preset 'huge'" in capsys.readouterr().err
