"""scripts/learnability_study.py: its summaries, its bad-input errors, and that it finds the laptop
preset's runs under the name they were first trained with (quick)."""
import importlib.util
import json
from pathlib import Path

import pandas as pd
import pytest

from darom.experiments.runs import resolve_config, run_dir_for

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "learnability_study.py"


@pytest.fixture(scope="module")
def study():
    spec = importlib.util.spec_from_file_location("learnability_study", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_summary_is_over_training_seeds(study):
    evals = pd.DataFrame({"method": ["m"] * 4, "variant": ["paper"] * 4, "seed": [0, 1, 0, 1],
                          "env_steps": [5000, 5000, 10000, 10000], "success_rate": [0.0, 20.0, 10.0, 50.0],
                          "collision_rate": [10.0, 0.0, 0.0, 0.0], "no_merge_rate": [90.0, 80.0, 90.0, 50.0]})
    table = study.summary(evals).set_index("env_steps")
    assert table.loc[10000, "success_mean"] == 30.0 and table.loc[10000, "success_min"] == 10.0
    assert table.loc[10000, "success_max"] == 50.0 and table.loc[5000, "seeds"] == 2
    assert table.loc[5000, "collision_mean"] == 5.0
    assert "| m        | paper     | 10 (0–20, 2) | 30 (10–50, 2) |" in study.summary_markdown(study.summary(evals))


@pytest.mark.parametrize("argv,message", [
    (["--steps", "0"], "error: --steps"),
    (["--methods", "mpc", "--collect-only"], "error: --methods mpc"),
    (["--methods", "warp-drive", "--collect-only"], "error: --methods warp-drive"),
])
def test_bad_input_is_one_error_line(study, argv, message, capsys, tmp_path):
    assert study.main(argv + ["--figures", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(message)
    assert not list(tmp_path.iterdir())  # nothing written


def test_collect_finds_a_run_trained_under_the_quick_name(study, tmp_path):
    overrides = study._overrides("paper", 30000, 5000)
    laptop = resolve_config("no-encoder", "hard", 0, study.PRESET, overrides=overrides)
    quick = resolve_config("no-encoder", "hard", 0, "quick", overrides=overrides)
    assert {k: v for k, v in laptop.items() if k != "preset"} == {k: v for k, v in quick.items() if k != "preset"}
    run = run_dir_for(quick, tmp_path / "runs")
    assert run != run_dir_for(laptop, tmp_path / "runs")
    run.mkdir(parents=True)
    (run / "config.json").write_text(json.dumps(quick))
    (run / "done.json").write_text(json.dumps({"num_timesteps": quick["timesteps"]}))
    pd.DataFrame({"env_steps": [5000, 10000], "success_rate": [10.0, 40.0], "collision_rate": [0.0, 10.0],
                  "no_merge_rate": [90.0, 50.0], "avg_return": [-50.0, 10.0], "avg_velocity": [9.0, 12.0]}
                 ).to_csv(run / "evals.csv", index=False)
    pd.DataFrame({"env_steps": [400, 5400], "outcome": ["no_merge", "success"], "train_return": [-90.0, 60.0]}
                 ).to_csv(run / "curves.csv", index=False)
    figures = tmp_path / "figures"
    assert study.main(["--collect-only", "--steps", "30000", "--methods", "no-encoder", "--seeds", "0", "--out", str(tmp_path / "runs"),
                       "--figures", str(figures)]) == 0
    table = pd.read_csv(figures / "learnability_summary.csv")
    assert table["success_mean"].tolist() == [10.0, 40.0] and table["method"].unique().tolist() == ["no-encoder"]
    train = pd.read_csv(figures / "learnability_train.csv")
    assert train["env_steps"].tolist() == [5000, 10000] and train["success"].tolist() == [0.0, 100.0]
    assert (figures / "fig_learnability.png").stat().st_size > 0
    # a longer run of the same config grown from it (--extend) carries its evaluations and shows more
    longer = resolve_config("no-encoder", "hard", 0, study.PRESET, overrides=study._overrides("paper", 50000, 5000))
    grown = run_dir_for(longer, tmp_path / "runs")
    grown.mkdir(parents=True)
    (grown / "config.json").write_text(json.dumps(longer))  # still training: no done.json
    pd.concat([pd.read_csv(run / "evals.csv"), pd.DataFrame({"env_steps": [15000], "success_rate": [70.0],
               "collision_rate": [0.0], "no_merge_rate": [30.0], "avg_return": [50.0], "avg_velocity": [15.0]})]
              ).to_csv(grown / "evals.csv", index=False)
    assert study.main(["--collect-only", "--steps", "30000", "--methods", "no-encoder", "--seeds", "0", "--out", str(tmp_path / "runs"),
                       "--figures", str(figures)]) == 0
    assert pd.read_csv(figures / "learnability_summary.csv")["success_mean"].tolist() == [10.0, 40.0, 70.0]


def test_carry_keeps_the_seeds_that_have_no_run_here(study, tmp_path):
    figures = tmp_path / "figures"
    figures.mkdir()
    row = {"variant": "paper", "success_rate": 0.0, "collision_rate": 0.0, "no_merge_rate": 100.0}
    pd.DataFrame([{**row, "method": "m", "seed": s, "env_steps": 5000} for s in (0, 1)]
                 + [{**row, "method": "other", "seed": 0, "env_steps": 5000}]).to_csv(
        figures / "learnability_evals.csv", index=False)
    here = pd.DataFrame([{**row, "method": "m", "seed": 1, "env_steps": k, "success_rate": 50.0}
                         for k in (5000, 10000)])
    wanted = {("m", "paper", 0), ("m", "paper", 1)}
    evals, train = study.carry_rows(figures, here, pd.DataFrame(), wanted)
    got = {(r.seed, r.env_steps): (r.success_rate, r.carried) for r in evals.itertuples()}
    # seed 0 has no run here: carried; seed 1 was trained here: its new rows replace the old; "other" not wanted
    assert got == {(0, 5000): (0.0, True), (1, 5000): (50.0, False), (1, 10000): (50.0, False)}
    assert len(train) == 0
    # without earlier files there is nothing to carry
    evals, _ = study.carry_rows(tmp_path / "none", here, pd.DataFrame(), wanted)
    assert evals["carried"].tolist() == [False, False]


def test_seeds_block_has_one_number_per_seed(study, tmp_path):
    evals = pd.DataFrame({"method": ["darom-gru"] * 3 + ["no-encoder"], "variant": ["paper"] * 4,
                          "seed": [0, 1, 0, 2], "env_steps": [5000, 5000, 10000, 5000],
                          "success_rate": [10.0, 40.0, 80.0, 100.0], "collision_rate": [0.0, 20.0, 0.0, 0.0],
                          "no_merge_rate": [90.0, 40.0, 20.0, 0.0]})
    block = study.seeds_markdown(evals)
    assert "| DAROM-GRU | 10 / 40 / – | 80 / – / – |" in block      # seed 2 never ran DAROM-GRU
    assert "| No Encoder | – / – / 100 | – / – / – |" in block
    assert "| DAROM-GRU | 0 / 20 / – |" in block                    # the collisions table
    page = tmp_path / "page.md"
    page.write_text("intro\n<!-- seeds:start -->\nold\n<!-- seeds:end -->\noutro\n")
    assert study.write_seeds_block(page, evals)
    text = page.read_text()
    assert "old" not in text and text.startswith("intro\n") and text.endswith("outro\n") and block in text
    assert not study.write_seeds_block(tmp_path / "none.md", evals)


def test_committed_seeds_block_is_the_committed_evaluations(study):
    """docs/learning_curves.md's per-seed block is what the study writes from figures/learnability_evals.csv."""
    root = SCRIPT.parents[1]
    text = (root / "docs" / "learning_curves.md").read_text()
    start, end = study.SEEDS_BLOCK
    committed = text.split(start, 1)[1].split(end, 1)[0].strip()
    assert committed == study.seeds_markdown(pd.read_csv(root / "figures" / "learnability_evals.csv")).strip()
