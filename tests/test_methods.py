"""The method registry and presets: every row of the paper's tables is defined once."""
import pytest

from darom.delay.layout import VIEWS
from darom.experiments.jobs import table_cells
from darom.agents.methods import ABLATION_METHODS, ABLATION_SC_METHODS, MAIN_METHODS, METHODS, get_method, reward_weights
from darom.experiments.presets import PRESETS, apply_overrides, get_preset, parse_set

ABLATION_ROWS = ("delayed-only", "delayed-delay", "delayed-actions", "linear-predictor")
PAPER_ROWS = {"mpc", "drl-ormoc", "no-encoder", "darom-mlp", "darom-gru-nosc", "darom-gru", "darom-transformer",
              *ABLATION_ROWS}


def test_registry_names_every_row_of_the_papers_tables():
    assert set(METHODS) == PAPER_ROWS | {f"{m}-sc" for m in ABLATION_ROWS}
    assert set(MAIN_METHODS) == PAPER_ROWS - set(ABLATION_ROWS)
    assert ABLATION_METHODS == (*ABLATION_ROWS, "darom-gru")  # the full augmented state closes the table


def test_ablations_run_without_the_safety_controller_by_default():
    """The paper's ablation rows ran without the controller; the -sc twins are the option."""
    assert [get_method(m).safety for m in ABLATION_METHODS] == [False] * 4 + [True]
    assert ABLATION_SC_METHODS == (*(f"{m}-sc" for m in ABLATION_ROWS), "darom-gru")
    for name in ABLATION_ROWS:
        plain, sc = get_method(name), get_method(f"{name}-sc")
        assert (sc.view, sc.encoder, sc.reward, sc.safety) == (plain.view, plain.encoder, plain.reward, True)
        assert sc.label == plain.label + " + SC"
    assert [m for m, _ in table_cells("ablation")] == list(ABLATION_METHODS)
    assert [m for m, _ in table_cells("ablation_sc")] == list(ABLATION_SC_METHODS)
    with pytest.raises(ValueError, match="ablation_sc"):
        table_cells("ablations")


@pytest.mark.parametrize("name,view,encoder,safety", [
    ("darom-gru", "full", "gru", True), ("darom-gru-nosc", "full", "gru", False),
    ("no-encoder", "full", "none", True), ("drl-ormoc", "delayed_only", "none", True),
    ("delayed-only", "delayed_only", "gru", False), ("delayed-delay", "delay", "gru", False),
    ("delayed-actions", "actions", "gru", False), ("linear-predictor", "linear_predictor", "gru", False),
    ("mpc", "delay", None, False)])
def test_recipes_match_the_paper(name, view, encoder, safety):
    m = get_method(name)
    assert (m.view, m.encoder, m.safety) == (view, encoder, safety)
    assert m.view in VIEWS
    assert m.learned == (encoder is not None)


def test_unknown_method_names_the_allowed_ones():
    with pytest.raises(ValueError, match="unknown method 'darom-lstm'.*darom-gru"):
        get_method("darom-lstm")
    with pytest.raises(ValueError, match="unknown reward"):
        reward_weights("nope")


def test_drl_ormoc_trains_on_its_own_reward_weights():
    assert reward_weights("drl-ormoc") and reward_weights("darom") == {}


def test_presets_scale_the_budget_and_paper_is_the_papers():
    from darom.experiments.presets import steps_for

    assert set(PRESETS) == {"smoke", "quick", "laptop", "paper"}
    paper = get_preset("paper")
    assert paper["timesteps"] == 7_000_000
    assert paper["sac"]["learning_rate"] == 3e-5 and paper["sac"]["batch_size"] == 512
    assert paper["eval_freq"] == 100_000 and paper["eval_episodes"] == 51 and paper["table_episodes"] == 500
    for d in ("easy", "medium", "hard"):
        budgets = [steps_for(get_preset(p), "darom-gru", d) for p in ("smoke", "quick", "laptop", "paper")]
        assert budgets == sorted(budgets) and len(set(budgets)) >= 3, (d, budgets)
    with pytest.raises(ValueError, match="unknown preset 'huge'"):
        get_preset("huge")


def test_quick_spends_more_on_hard_laptop_the_same_on_every_difficulty_three_seeds_and_100_episodes():
    from darom.experiments.presets import steps_for, table_seeds

    quick = get_preset("quick")
    assert steps_for(quick, "darom-gru", "hard") > steps_for(quick, "darom-gru", "easy")
    laptop = get_preset("laptop")  # issue 37: a column compares difficulties, not budgets
    assert {steps_for(laptop, "darom-gru", d) for d in ("easy", "medium", "hard")} == {20_000}
    for cfg in (quick, laptop):
        assert steps_for(cfg, "no-encoder", "medium") == steps_for(cfg, "darom-gru", "medium")
    train, evals, protocol = table_seeds(laptop)
    assert train == evals == [0, 1, 2] and protocol == "training_seeds"
    assert laptop["table_episodes"] * len(evals) >= 100
    assert laptop["sac"] == get_preset("quick")["sac"]  # laptop only adds seeds, episodes and steps


def test_steps_for_resolves_method_then_difficulty_and_rejects_bad_budgets():
    from darom.experiments.presets import steps_for

    cfg = {"timesteps": {"easy": 10, "medium": 20, "hard": 30},
           "timesteps_by_method": {"darom-gru": {"hard": 99}, "no-encoder": 7}}
    assert steps_for(cfg, "darom-gru", "hard") == 99
    assert steps_for(cfg, "darom-gru", "easy") == 10  # no entry for easy: falls back to timesteps
    assert steps_for(cfg, "no-encoder", "medium") == 7
    assert steps_for(cfg, "darom-mlp", "medium") == 20
    assert steps_for({"timesteps": 5}, "darom-mlp", "hard") == 5
    for bad, match in [({"timesteps": {"easy": 1}}, "no entry for difficulty 'hard'"),
                       ({"timesteps": {"hard": 1, "extreme": 2}}, "unknown difficulty 'extreme'"),
                       ({"timesteps": -3}, "positive integer"), ({"timesteps": 2.5}, "positive integer"),
                       ({"timesteps": 1, "timesteps_by_method": {"darom-mlp": "lots"}}, "positive integer")]:
        with pytest.raises(ValueError, match=match):
            steps_for(bad, "darom-mlp", "hard")


def test_table_protocol_paper_reruns_one_model_and_rejects_unknown():
    from darom.experiments.presets import table_seeds

    cfg = {"train_seeds": [4, 5, 6], "table_repeats": 3, "table_protocol": "paper"}
    assert table_seeds(cfg) == ([4], [0, 1, 2], "paper")
    assert table_seeds({**cfg, "table_protocol": "training_seeds"}) == ([4, 5, 6], [4, 5, 6], "training_seeds")
    assert table_seeds({**cfg, "train_seeds": [4], "table_protocol": "training_seeds"}) == ([4], [0, 1, 2], "paper")
    with pytest.raises(ValueError, match="unknown table_protocol 'bootstrap'; allowed: training_seeds, paper"):
        table_seeds({**cfg, "table_protocol": "bootstrap"})


def test_resolved_runs_hold_one_number_and_the_grid_follows_the_protocol(tmp_path):
    from darom.experiments.jobs import evaluation_jobs, training_jobs
    from darom.experiments.runs import resolve_config

    cfg = resolve_config("darom-gru", "hard", 0, "laptop", overrides={"timesteps_by_method.darom-gru": 1234})
    assert cfg["timesteps"] == 1234 and "timesteps_by_method" not in cfg and "table_protocol" not in cfg
    assert resolve_config("darom-gru", "easy", 0, "laptop")["timesteps"] == get_preset("laptop")["timesteps"]["easy"]
    jobs = training_jobs(["ablation"], "laptop")
    assert sorted({j["seed"] for j in jobs}) == [0, 1, 2] and len(jobs) == 5 * 3
    ev = evaluation_jobs("ablation", "laptop", tmp_path)
    assert all(j["seeds"] == [0, 1, 2] and len(j["run"]) == 3 and j["episodes"] == 34 for j in ev)
    # the paper's protocol, selectable: one model, table_repeats re-runs
    import darom.experiments.presets as presets

    presets.PRESETS["_paper_protocol"] = {**get_preset("laptop"), "table_protocol": "paper"}
    try:
        ev = evaluation_jobs("ablation", "_paper_protocol", tmp_path)
        assert all(j["seeds"] == [0, 1, 2] and isinstance(j["run"], str) and "/s0-" in j["run"] for j in ev)
        assert {j["seed"] for j in training_jobs(["ablation"], "_paper_protocol")} == {0}
    finally:
        del presets.PRESETS["_paper_protocol"]


def test_overrides_merge_nested_and_reject_unknown_keys():
    cfg = apply_overrides(get_preset("quick"), {"sac.batch_size": 64, "timesteps": 10})
    assert cfg["sac"]["batch_size"] == 64 and cfg["timesteps"] == 10
    assert cfg["sac"]["learning_rate"] == get_preset("quick")["sac"]["learning_rate"]
    with pytest.raises(ValueError, match="unknown config key 'bogus'"):
        apply_overrides(get_preset("quick"), {"bogus": 1})
    assert parse_set(["sac.batch_size=64", "note=hello"]) == {"sac.batch_size": 64, "note": "hello"}
    with pytest.raises(ValueError, match="key=value"):
        parse_set(["oops"])
