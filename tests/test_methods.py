"""The method registry and presets: every row of the paper's tables is defined once."""
import pytest

from darom.delay.layout import VIEWS
from darom.experiments import grid
from darom.methods import ABLATION_METHODS, ABLATION_SC_METHODS, MAIN_METHODS, METHODS, get_method, reward_weights
from darom.presets import PRESETS, apply_overrides, get_preset, parse_set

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
    assert [m for m, _ in grid("ablation")] == list(ABLATION_METHODS)
    assert [m for m, _ in grid("ablation_sc")] == list(ABLATION_SC_METHODS)
    with pytest.raises(ValueError, match="ablation_sc"):
        grid("ablations")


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
    assert set(PRESETS) == {"smoke", "quick", "paper"}
    paper = get_preset("paper")
    assert paper["timesteps"] == 7_000_000
    assert paper["sac"]["learning_rate"] == 3e-5 and paper["sac"]["batch_size"] == 512
    assert paper["eval_freq"] == 100_000 and paper["eval_episodes"] == 51 and paper["table_episodes"] == 500
    assert get_preset("smoke")["timesteps"] < get_preset("quick")["timesteps"] < paper["timesteps"]
    with pytest.raises(ValueError, match="unknown preset 'laptop'"):
        get_preset("laptop")


def test_overrides_merge_nested_and_reject_unknown_keys():
    cfg = apply_overrides(get_preset("quick"), {"sac.batch_size": 64, "timesteps": 10})
    assert cfg["sac"]["batch_size"] == 64 and cfg["timesteps"] == 10
    assert cfg["sac"]["learning_rate"] == get_preset("quick")["sac"]["learning_rate"]
    with pytest.raises(ValueError, match="unknown config key 'bogus'"):
        apply_overrides(get_preset("quick"), {"bogus": 1})
    assert parse_set(["sac.batch_size=64", "note=hello"]) == {"sac.batch_size": 64, "note": "hello"}
    with pytest.raises(ValueError, match="key=value"):
        parse_set(["oops"])
