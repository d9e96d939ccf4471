"""Tables render in the paper's layout as CSV (numbers), Markdown and booktabs LaTeX."""
import math

import pandas as pd
import pytest

from darom.results.tables import format_table, summaries_frame, write_table


def _summary(method, label, difficulty, success, ci=1.0, profile="uniform"):
    metric = lambda m, c=ci: {"mean": m, "ci95": c}  # noqa: E731
    return {"method": method, "label": label, "difficulty": difficulty, "delay_profile": profile,
            "n_episodes": 10, "n_seeds": 3, "protocol": "re-runs of one model",
            "success_rate": metric(success), "collision_rate": metric(100 - success - 5),
            "no_merge_rate": metric(5.0), "avg_return": metric(170.123), "avg_velocity": metric(29.4),
            "avg_jerk": metric(-0.3)}


def test_main_table_layout_and_files(tmp_path):
    df = summaries_frame([_summary("mpc", "MPC", "easy", 83.37, 3.07), _summary("darom-gru", "DAROM-GRU", "hard", 99.8)])
    pretty = format_table(df, "main")
    assert list(pretty.columns[:5]) == ["Difficulty", "Method", "Seeds", "SAC Steps", "Success Rate (%)"]
    assert pretty.iloc[0]["Success Rate (%)"] == "83.37 [80.30, 86.44]" and pretty.iloc[1]["Difficulty"] == "Hard"
    assert pretty.iloc[1]["Success Rate (%)"] == "99.80 [98.80, 100.00]"  # a Student-t rate clipped to [0, 100]
    paths = write_table(df, "table_main_results", "main", tmp_path)
    back = pd.read_csv(paths["csv"])
    assert back["success_rate_mean"].tolist() == [83.37, 99.8]
    assert "DAROM-GRU" in paths["md"].read_text()
    assert "over n = 3 evaluation seeds of 10 episodes each; seeds are: re-runs of one model." in paths["md"].read_text()
    tex = paths["tex"].read_text()
    assert r"\toprule" in tex and r"\bottomrule" in tex and "[" in tex


def test_the_main_table_says_each_rows_budget():
    """A row carried at 5,000 steps beside 20,000-step rows shows it in the table itself (issue 37), and the
    MPC, which trains nothing, shows no steps."""
    rows = [_summary("mpc", "MPC", "easy", 100.0), _summary("darom-gru", "DAROM-GRU", "easy", 56.9),
            {**_summary("darom-gru", "DAROM-GRU", "hard", 98.8), "n_seeds": 5}]
    df = summaries_frame(rows, preset="laptop")  # the laptop preset trains 20,000 steps on every difficulty
    df.loc[1, "timesteps"] = 5000  # as a row carried from the 2026-12-17 run holds it
    pretty = format_table(df, "main")
    assert list(pretty.columns[:4]) == ["Difficulty", "Method", "Seeds", "SAC Steps"]
    assert pretty["SAC Steps"].tolist() == ["–", "5,000", "20,000"] and pretty["Seeds"].tolist() == ["3", "3", "5"]
    assert "SAC Steps" not in format_table(df, "delay_profiles").columns


def test_printed_intervals_of_rates_stay_inside_0_100():
    """Per-seed rates near the bounds (a seed at 100 %, one at 0 %): the bootstrap interval that the tables
    print (darom.experiments.metrics.seed_interval) stays in the seeds' range, where mean ± t·sd/√n does not."""
    from darom.experiments.metrics import half_width, seed_interval, summarize

    for seeds in ([100.0, 100.0, 79.4], [0.0, 0.0, 52.9], [100.0, 0.0, 100.0, 97.1, 100.0]):
        low, high = seed_interval(seeds)
        assert 0.0 <= low <= sum(seeds) / len(seeds) <= high <= 100.0
    assert 100.0 < sum([100.0, 100.0, 79.4]) / 3 + half_width([100.0, 100.0, 79.4])  # the old interval ran past
    assert seed_interval([80.0, 90.0]) == seed_interval([80.0, 90.0], seed=0)  # seeded
    episodes = pd.DataFrame({"eval_seed": [0, 0, 1, 1, 2, 2], "outcome": ["success", "success", "collision",
                             "success", "success", "success"], "return": 1.0, "velocity": 20.0, "jerk": 0.0,
                             "abs_jerk": 0.0, "merge_time": 5.0, "safety_overrides": [10, 0, 5, 5, 0, 0],
                             "steps": [100, 100, 50, 50, 100, 100]})
    s = summarize(episodes)
    assert s["override_share"]["mean"] == pytest.approx((5.0 + 10.0 + 0.0) / 3)  # 10/200, 10/100, 0/200
    for m in ("success_rate", "collision_rate", "override_share"):
        assert 0.0 <= s[m]["low"] <= s[m]["mean"] <= s[m]["high"] <= 100.0


def test_the_note_says_what_its_seeds_are():
    """Independent training seeds are not called evaluation seeds (the committed tables did, issue 36)."""
    from darom.results.tables import protocol_note

    trained = [{**_summary("darom-gru", "DAROM-GRU", "hard", 90.0), "protocol": "independent training seeds"}]
    mpc = [{**_summary("mpc", "MPC", "hard", 80.0), "protocol": "deterministic controller, different episodes"}]
    assert "over n = 3 training seeds of 10 episodes" in protocol_note(summaries_frame(trained))
    assert "over n = 3 evaluation seeds of 10 episodes" in protocol_note(summaries_frame(mpc))
    assert "over n = 3 seeds of 10 episodes" in protocol_note(summaries_frame(trained + mpc))


def test_single_seed_interval_is_shown_as_missing_not_zero():
    df = summaries_frame([_summary("mpc", "MPC", "easy", 80.0, float("nan"))])
    assert format_table(df, "ablation").iloc[0]["Success Rate (%)"] == "80.00"
    assert math.isnan(df["success_rate_ci95"][0])


def test_delay_profile_table_and_bad_kind():
    df = summaries_frame([_summary("darom-gru", "DAROM-GRU", "hard", 100.0, 0.0, p) for p in ("uniform", "bursty")])
    pretty = format_table(df, "delay_profiles")
    assert pretty["Delay Profile"].tolist() == ["Uniform", "Bursty"]
    assert "Avg. Ego Vel. (m/s)" not in pretty.columns
    with pytest.raises(ValueError, match="unknown table kind"):
        format_table(df, "nope")


def test_compare_with_paper_puts_the_papers_numbers_beside_ours():
    from darom.results.tables import compare_with_paper

    df = summaries_frame([_summary("darom-gru", "DAROM-GRU", "hard", 42.0)])
    both = compare_with_paper(df, "main")
    assert both.loc[0, "success_rate (ours)"] == 42.0
    assert both.loc[0, "success_rate (paper)"] == 99.80


def test_write_frame_writes_three_formats(tmp_path):
    from darom.results.tables import write_frame

    paths = write_frame(pd.DataFrame({"t": [1, 2], "omega_t": [0, 1]}), "example", tmp_path)
    assert set(paths) == {"csv", "md", "tex"} and r"\toprule" in paths["tex"].read_text()


def test_summaries_frame_records_the_preset_and_each_rows_budget():
    from darom.experiments.presets import get_preset

    df = summaries_frame([_summary("mpc", "MPC", "hard", 80.0), _summary("darom-gru", "DAROM-GRU", "hard", 99.0),
                          _summary("darom-gru", "DAROM-GRU", "easy", 99.0)], preset="quick")
    steps = get_preset("quick")["timesteps"]
    assert df["preset"].tolist() == ["quick"] * 3
    assert math.isnan(df["timesteps"][0]) and df["timesteps"][1:].tolist() == [steps["hard"], steps["easy"]]
    assert "preset" not in summaries_frame([_summary("mpc", "MPC", "hard", 80.0)]).columns


def test_heldout_curves_plot_the_mean_over_seeds_with_a_min_max_band(tmp_path, monkeypatch):
    import darom.results.plots as plots

    captured = {}
    monkeypatch.setattr(plots, "save_figure", lambda fig, paths: captured.setdefault("fig", fig) and [])
    evals = pd.DataFrame({"label": ["A"] * 4 + ["B"] * 2, "seed": [0, 0, 1, 1, 0, 0],
                          "env_steps": [5000, 10000, 5000, 10000, 5000, 10000],
                          "success_rate": [0.0, 20.0, 10.0, 60.0, 50.0, 50.0],
                          "collision_rate": [100.0, 80.0, 90.0, 40.0, 50.0, 50.0],
                          "no_merge_rate": [0.0] * 6})
    plots.fig_heldout_curves(evals, [tmp_path / "x.png"])
    ax = captured["fig"].axes[0]
    lines = {line.get_label(): line for line in ax.get_lines()}
    assert set(lines) == {"A (2 seeds)", "B (1 seed)"}
    assert lines["A (2 seeds)"].get_xdata().tolist() == [5.0, 10.0]  # thousands of steps
    assert lines["A (2 seeds)"].get_ydata().tolist() == [5.0, 40.0]  # mean over the two seeds
    band = ax.collections[0].get_paths()[0].vertices[:, 1]
    assert band.min() == 0.0 and band.max() == 60.0  # min to max over seeds; one seed draws no band
    assert len(ax.collections) == 1
    assert "steps" in ax.get_xlabel() and "%" in ax.get_ylabel()


def test_every_table_says_its_road():
    import pandas as pd

    from darom.results.report import road_line
    from darom.results.tables import road_of, summary_road

    assert summary_road({"key": {"env_config": {}}}) == "steady"  # made before the road key: the steady road
    assert summary_road({"key": {"env_config": {"road": "paper"}, "format": 2}}) == "paper"
    assert summary_road({"key": {"env_config": {}, "format": 2}}) == "paper"  # the default
    assert road_of(pd.DataFrame({"road": ["paper", "paper"]})) == "paper"
    assert road_of(pd.DataFrame({"road": ["paper", "steady"]})) == "mixed"
    assert road_of(pd.DataFrame({"x": [1]})) == "steady"
    assert "not the paper's" in road_line(pd.DataFrame({"road": ["steady"]}))
    assert road_line(pd.DataFrame({"road": ["paper"]})).startswith("**Road:** the paper's")


def test_the_same_figure_is_the_same_pdf_byte_for_byte(tmp_path):
    import time

    import matplotlib.pyplot as plt

    from darom.results.plots import save_figure

    files = []
    for name in ("a.pdf", "b.pdf"):
        fig, ax = plt.subplots()
        ax.plot([0, 1], [1, 0])
        ax.set(xlabel="env steps", ylabel="success rate (%)")
        files += save_figure(fig, [tmp_path / name])
        time.sleep(1.1)  # a creation date in seconds would differ
    assert files[0].read_bytes() == files[1].read_bytes()


def test_the_ablation_table_carries_the_without_sc_reference_and_says_who_has_the_controller(tmp_path):
    main = summaries_frame([_summary("darom-gru-nosc", "DAROM-GRU w/o SC", "hard", 13.7),
                            _summary("darom-gru", "DAROM-GRU", "hard", 90.2)], "laptop")
    write_table(main, "table_main_results", "main", tmp_path)
    ablation = summaries_frame([_summary("delayed-only", "Delayed State Only", "hard", 35.3),
                                _summary("darom-gru", "DAROM-GRU", "hard", 90.2)], "laptop")
    paths = write_table(ablation, "table_ablation", "ablation", tmp_path)
    back = pd.read_csv(paths["csv"])
    assert list(back["label"]) == ["Delayed State Only", "Full Augmented State", "Full Augmented State w/o SC"]
    md = paths["md"].read_text()
    rows = {line.split("|")[1].strip(): line.split("|")[2].strip() for line in md.splitlines()[2:] if "|" in line}
    assert rows["Full Augmented State w/o SC"] == "without SC" and rows["Full Augmented State"] == "with SC"
    assert rows["Delayed State Only"] == "without SC"
    assert "decides nothing" in md
    other = summaries_frame([_summary("delayed-only", "Delayed State Only", "hard", 35.3)], "quick")  # another preset
    assert list(pd.read_csv(write_table(other, "table_ablation", "ablation", tmp_path)["csv"])["method"]) == \
        ["delayed-only"]


def test_a_table_has_its_own_caption_whichever_writer_writes_it(tmp_path):
    """The notebooks and ``settle`` write the same files; the caption comes from one place (CAPTIONS)."""
    from darom.results.tables import CAPTIONS
    df = summaries_frame([_summary("darom-gru", "DAROM-GRU", "hard", 99.8)])
    tex = write_table(df, "table_main_results", "main", tmp_path)["tex"].read_text()
    assert f"\\caption{{{CAPTIONS['table_main_results']}}}" in tex
    tex = write_table(df, "table_main_results", "main", tmp_path, caption="part of it")["tex"].read_text()
    assert "\\caption{part of it}" in tex and CAPTIONS["table_main_results"] not in tex
