"""Tier 1 of the notebook tests ("it runs"): every notebook executes under real
papermill at the smoke preset, saves sane key numbers, and writes its figures
and tables; a bad parameter stops a notebook with its validation message."""
import json
from pathlib import Path

import matplotlib.image as mpimg
import pandas as pd
import papermill as pm
import pytest

from darom.agents.methods import DIFFICULTIES, MAIN_METHODS
from darom.experiments.evaluation import OUTCOMES

pytestmark = [pytest.mark.sumo, pytest.mark.slow]
NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
ORDER = ["00_formulation", "01_environment", "02_training", "03_main_results", "04_ablations", "05_delay_profiles"]
EXTRA = {"00_formulation": {"PRESET": "smoke", "N_DELAY_SAMPLES": 2000},
         "01_environment": {"MAX_STEPS": 60, "GIF_EVERY": 10, "WARMUP_SEEDS": 1, "WARMUP_HORIZON_S": 130.0,
                            "ROAD_SEEDS": 2},
         "02_training": {"PRESET": "smoke", "DIFFICULTY": "easy"}}


@pytest.fixture(scope="module")
def executed(tmp_path_factory):
    base = tmp_path_factory.mktemp("notebooks")
    dirs = {name: base / name for name in ("runs", "figures", "outputs", "executed")}
    for d in dirs.values():
        d.mkdir()
    for name in ORDER:
        params = {"FIGURES_DIR": str(dirs["figures"]), "OUTPUT_DIR": str(dirs["outputs"]),
                  **EXTRA.get(name, {"PRESET": "smoke", "JOBS": 2})}
        if name not in ("00_formulation", "01_environment"):
            params["RUNS_DIR"] = str(dirs["runs"])
        if name == "00_formulation":
            params["TOY_DIR"] = str(dirs["runs"] / "toy")
        pm.execute_notebook(str(NOTEBOOKS / f"{name}.ipynb"), str(dirs["executed"] / f"{name}.ipynb"),
                            parameters=params, cwd=str(NOTEBOOKS), progress_bar=False, kernel_name="python3")
    return dirs


def _numbers(executed, name):
    return json.loads((executed["outputs"] / f"{name}.json").read_text())


def _check_rates(rows):
    for row in rows:
        rates = [row[f"{o}_rate_mean"] for o in OUTCOMES]
        assert all(0.0 <= r <= 100.0 for r in rates)
        assert sum(rates) == pytest.approx(100.0)


def test_formulation_numbers(executed):
    n = _numbers(executed, "00_formulation")
    assert n["omega_example"] == [0, 1, 0, 1, 2, 3, 4, 0]
    assert set(n["profile_means"]) == {"uniform", "bimodal", "bursty", "triangular", "exponential"}
    assert n["profile_means"]["uniform"] == pytest.approx(10.0, abs=1.0)
    assert n["omega_means"]["uniform"] == pytest.approx(4.43, abs=0.6)  # ω_t: about 4.4 steps, not 10
    assert all(n["omega_means"][p] < n["profile_means"][p] for p in n["profile_means"])
    assert set(n["toy_eval_return"]) == {"delayed_only", "full"}


def test_environment_numbers(executed):
    n = _numbers(executed, "01_environment")
    assert n["demand_vph"] == [720, 684, 684, 684, 684]  # the paper's Medium flows
    assert n["scripted_steps"] == 60
    assert n["warmup_s"] == {"paper": 10.0, "steady": 120.0} and set(n["converged_s"]) == {"easy", "medium", "hard"}
    at_entry = n["road_vehicles_at_entry"]  # vehicles in the merge section as the ego enters, per road
    assert at_entry["steady"]["hard"] > 2 * at_entry["paper"]["hard"]
    flow = n["entry_flow_vph"]  # the filled road carries about the demand: Hard ~7,100 veh/h, Easy ~1,800
    assert flow["easy"] < flow["medium"] < flow["hard"] and 4000 < flow["hard"] < 10000


def test_main_results_cover_every_method_and_difficulty(executed):
    rows = _numbers(executed, "03_main_results")["rows"]
    assert {(r["method"], r["difficulty"]) for r in rows} == {(m, d) for m in MAIN_METHODS for d in DIFFICULTIES}
    _check_rates(rows)


def test_main_results_show_two_trained_agents_on_one_episode(executed):
    show = _numbers(executed, "03_main_results")["showcase"]
    assert show["source"].startswith("no archive given: playing the smoke preset's runs trained here")
    assert set(show["agents"]) == {"DAROM-GRU", "No Encoder"} and show["episode_seed"] == 1_000_003  # E_0
    assert show["omega_equal"] and show["common_steps"] > 0  # the same delay draws
    for agent in show["agents"].values():
        assert agent["marked"] == agent["overrides"] and agent["steps"] >= show["common_steps"]
    assert (executed["figures"] / "fig_showcase_hard.png").stat().st_size > 10_000
    assert (executed["figures"] / "episode_showcase_hard.gif").read_bytes()[:6] == b"GIF89a"


def test_claims_verdicts_are_printed_and_written(executed):
    from darom.results.claims import preset_interims

    PENDING_FIRST = f"pending (first interim at n = {preset_interims('smoke')[0]})"  # smoke's test-only looks
    verdicts = {**_numbers(executed, "03_main_results")["claims"], **_numbers(executed, "04_ablations")["claims"]}
    last = _numbers(executed, "05_delay_profiles")["claims"]
    assert set(last) == {"1", "2", "3", "4", "5", "6"}
    assert all(last[k] == PENDING_FIRST for k in last)  # smoke: one training seed, below the first interim
    assert verdicts["2"] == last["2"]
    md = (executed["figures"] / "table_claims.md").read_text()
    assert md.count(PENDING_FIRST) == 6 and "preregistration" in md
    nb = (executed["executed"] / "03_main_results.ipynb").read_text()
    assert "DAROM-GRU merges in nearly every episode" in nb and "table_probability_of_improvement" in nb
    scores = pd.read_csv(executed["figures"] / "run_scores_main.csv")
    assert len(scores) == len(MAIN_METHODS) * len(DIFFICULTIES) and scores["success_rate"].between(0, 100).all()
    poi = pd.read_csv(executed["figures"] / "table_probability_of_improvement.csv")
    assert set(poi["method_y"]) == set(MAIN_METHODS) - {"darom-gru"}
    assert poi["probability_low"].le(poi["probability"]).all() and poi["probability"].le(poi["probability_high"]).all()


def test_publish_and_report_on_the_executed_notebooks(executed, tmp_path):
    import shutil

    import nbformat

    from darom.results.report import update_readme
    from darom.results.tutorials import publish_notebooks

    published = publish_notebooks(executed["executed"], tmp_path / "tutorials")
    assert [p.name for p in published] == [f"{n}.ipynb" for n in ORDER]
    for p in published:
        nbformat.validate(nbformat.read(p, as_version=4))
    fig = nbformat.read(tmp_path / "tutorials" / "03_main_results.ipynb", as_version=4)
    assert any("image/png" in o.get("data", {}) for c in fig.cells if c.cell_type == "code" for o in c.outputs)
    shutil.copy(NOTEBOOKS.parent / "README.md", tmp_path / "README.md")
    assert update_readme(tmp_path / "README.md", executed["figures"], "smoke", tmp_path / "tutorials") is True
    text = (tmp_path / "README.md").read_text()
    assert "[03 · Main results](tutorials/03_main_results.ipynb)" in text
    assert "`./run_all.sh --preset smoke`, notebook `04_ablations`" in text and "SAC steps per agent: Easy 300" in text


def test_ablation_and_delay_profile_tables(executed):
    rows = _numbers(executed, "04_ablations")["rows"]
    assert {r["method"] for r in rows} == {"delayed-only", "delayed-delay", "delayed-actions", "linear-predictor",
                                           "darom-gru"}
    _check_rates(rows)
    rows = _numbers(executed, "05_delay_profiles")["rows"]
    assert [r["delay_profile"] for r in rows] == ["uniform", "bimodal", "bursty", "triangular", "exponential"]
    _check_rates(rows)


@pytest.mark.parametrize("name", ["fig_scenario.png", "fig_delay_profiles.png", "fig_main_performance.png",
                                  "fig_ablation_hard.png", "fig_toy_pendulum.png", "fig_reward_components.png",
                                  "fig_reliable_hard.png"])
def test_figures_are_real_images(executed, name):
    image = mpimg.imread(executed["figures"] / name)
    assert image.shape[0] > 100 and image.shape[1] > 100
    assert image.std() > 0.01  # not a blank canvas


@pytest.mark.parametrize("stem", ["table_augmented_state_example", "table_main_results", "table_ablation",
                                  "table_delay_profiles", "table_probability_of_improvement", "table_iqm_hard"])
def test_tables_exist_in_three_formats(executed, stem):
    for ext in ("csv", "md", "tex"):
        assert (executed["figures"] / f"{stem}.{ext}").stat().st_size > 50
    for pdf in ("fig_main_performance.pdf", "fig_ablation_hard.pdf", "episode_scripted.gif", "episode_mpc.gif"):
        assert (executed["figures"] / pdf).stat().st_size > 1000


@pytest.mark.parametrize("name,params,message", [
    ("03_main_results", {"JOBS": "two"}, "parameter JOBS must be int, got str 'two'"),
    ("02_training", {"METHOD": "mpc"}, "parameter METHOD='mpc' is not allowed"),
    ("01_environment", {"DIFFICULTY": "extreme"}, "parameter DIFFICULTY='extreme' is not allowed"),
    ("03_main_results", {"JOBS": -1}, "parameter JOBS must be positive, got -1"),
    ("03_main_results", {"JOSB": 2}, "unknown parameter JOSB"),
    ("03_main_results", {"PRESET": "smoke", "SHOWCASE_EPISODE": 2, "RUNS_DIR": "/tmp"},
     "SHOWCASE_EPISODE must be a table episode of preset 'smoke': 0...1, got 2"),
    ("04_ablations", {"RUNS_DIR": "/dev/null/runs"}, "parameter RUNS_DIR '/dev/null/runs' cannot be created"),
])
def test_bad_parameter_stops_with_its_validation_message(tmp_path, name, params, message):
    with pytest.raises(pm.PapermillExecutionError) as err:
        pm.execute_notebook(str(NOTEBOOKS / f"{name}.ipynb"), str(tmp_path / "out.ipynb"),
                            parameters={**params, "FIGURES_DIR": str(tmp_path), "OUTPUT_DIR": str(tmp_path)},
                            cwd=str(NOTEBOOKS), progress_bar=False, kernel_name="python3")
    assert "ParameterError" in str(err.value) and message in str(err.value)
    assert [p.name for p in tmp_path.iterdir()] == ["out.ipynb"]  # nothing written but papermill's record


def test_notebooks_are_committed_clean():
    import nbformat

    for path in NOTEBOOKS.glob("*.ipynb"):
        nb = nbformat.read(path, as_version=4)
        assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code"), path.name
        tagged = [c for c in nb.cells if "parameters" in c.metadata.get("tags", [])]
        assert len(tagged) == 1, f"{path.name} needs exactly one parameters cell"
