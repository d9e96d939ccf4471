"""The strip plot of the per-seed scores and the generated blocks of ``docs/results.md``
(:mod:`darom.results.strips`, :mod:`darom.results.resultspage`), from small synthetic ``run_scores_*.csv``
frames (the tables layer: no run is trained here): every seed of every row is a dot whose seed can be read
back, the axes carry units, the page's verdicts are the claims table's, a rewrite is byte-identical and keeps
the hand-written text, bad input is one ``error:`` line and writes nothing."""
from fnmatch import fnmatch

import numpy as np
import pandas as pd
import pytest

from darom.results import campaign
from darom.results.resultspage import PAGE_BLOCKS, main, update_results_page
from darom.results.strips import DOT_GID, FIGURE, MEAN_GID, STRIP_METRICS, draw_run_scores, seed_offset, strip_rows

COLUMNS = ["method", "label", "difficulty", "delay_profile", "protocol", "run", "success_rate", "collision_rate",
           "no_merge_rate", "avg_return", "avg_velocity", "override_share", "model_env_steps"]
SEEDS = {  # (method, profile) -> the training seeds the synthetic row holds (a gap in darom-gru-nosc)
    ("darom-gru", "uniform"): [0, 1, 2, 3, 4], ("no-encoder", "uniform"): [0, 1, 2],
    ("darom-gru-nosc", "uniform"): [0, 1, 3], ("delayed-only-sc", "uniform"): [0, 1],
    ("darom-gru", "bimodal"): [0, 1, 2, 3, 4], ("mpc", "uniform"): [0, 1, 2]}
FILES = {"main": "run_scores_main.csv", "ablation-sc": "run_scores_ablation_sc.csv",
         "profiles": "run_scores_delay_profiles.csv"}
HAND = "# Results\n\nHand-written framing, kept as it is.\n\n"


def _scores(seed: int = 0) -> pd.DataFrame:
    from darom.agents.methods import get_method

    rng = np.random.default_rng(seed)
    rows = []
    for (method, profile), seeds in SEEDS.items():
        m = get_method(method)
        for k in seeds:
            success = 100.0 if method == "mpc" else float(rng.integers(0, 35)) / 34 * 100
            rows.append([method, m.label, "hard", profile,
                         "deterministic controller, different episodes" if method == "mpc"
                         else "independent training seeds", k, success, float(rng.integers(0, 10)) / 34 * 100,
                         0.0, 100.0, 20 + 10 * rng.random(), 40 * rng.random() if m.safety else 0.0, 20000])
        rows.append([method, m.label, "easy", profile, "independent training seeds", 0, 50.0, 0.0, 50.0, 0.0,
                     20.0, 0.0, 5000])  # another difficulty: never on the figure
    df = pd.DataFrame(rows, columns=COLUMNS)
    df.loc[df["success_rate"] + df["collision_rate"] > 100, "collision_rate"] = 0.0
    df["no_merge_rate"] = 100 - df["success_rate"] - df["collision_rate"]
    return df


def _write_scores(folder, scores):
    folder.mkdir(parents=True, exist_ok=True)
    for name, sel in (("main", scores["method"].isin(["darom-gru", "no-encoder", "darom-gru-nosc", "mpc"])
                       & (scores["delay_profile"] == "uniform")),
                      ("ablation-sc", scores["method"].str.endswith("-sc")),
                      ("profiles", scores["delay_profile"] != "uniform")):
        scores[sel].to_csv(folder / FILES[name], index=False)


@pytest.fixture
def site(tmp_path):
    from darom.results.claims import write_claims

    figures, docs = tmp_path / "figures", tmp_path / "docs"
    _write_scores(figures, _scores())
    write_claims(figures, preset="laptop")
    docs.mkdir()
    blocks = "".join(f"## {b}\n\nhand text above {b}.\n\n<!-- {b}:start -->\nold\n<!-- {b}:end -->\n\n"
                     for b in PAGE_BLOCKS)
    (docs / "results.md").write_text(HAND + blocks + "Hand-written closing line.\n")
    return figures, docs / "results.md"


def _dots(ax):
    return np.concatenate([c.get_offsets() for c in ax.collections if c.get_gid() == DOT_GID] or [np.empty((0, 2))])


def test_every_seed_of_every_row_is_a_dot_whose_seed_can_be_read_back():
    scores = _scores()
    fig = draw_run_scores(scores)
    rows = strip_rows(scores)
    hard = scores[scores["difficulty"] == "hard"]
    axes = fig.axes[:len(STRIP_METRICS)]
    ticks = dict(zip([t.get_text() for t in axes[0].get_yticklabels()], axes[0].get_yticks()))
    row_y = {r["label"]: ticks[f"{r['label']} (n = {r['n_seeds']})"] for _, r in rows.iterrows() if r["n_seeds"]}
    assert rows["n_seeds"].sum() == sum(map(len, SEEDS.values())) == 21
    assert [r for r in rows["label"] if "no seeds yet" in next(k for k in ticks if k.startswith(r + " ("))] \
        == [r for r, n in zip(rows["label"], rows["n_seeds"]) if n == 0]  # the claims' other rows keep their place
    for ax, (metric, _) in zip(axes, STRIP_METRICS):
        dots = _dots(ax)
        assert len(dots) == 21, metric  # one dot per (row, seed), no Easy row
        assert sum(len(c.get_offsets()) for c in ax.collections if c.get_gid() == MEAN_GID) == len(SEEDS)
        read = set()
        for x, y in dots:  # the seed from the dot's offset within its row
            label = min(row_y, key=lambda lab: abs(row_y[lab] - y))
            seed = min(range(10), key=lambda k: abs(seed_offset(k) - (y - row_y[label])))
            read.add((label, seed, round(float(x), 6)))
        expected = {(r["label"] + ("" if r["delay_profile"] == "uniform" else f", {r['delay_profile']}"), int(r["run"]),
                     round(float(r[metric]), 6)) for _, r in hard.iterrows()}
        assert read == expected, metric


def test_every_panel_says_its_metric_and_unit():
    fig = draw_run_scores(_scores())
    labels = [ax.get_xlabel() for ax in fig.axes[:len(STRIP_METRICS)]]
    assert labels == ["success (% of episodes)", "collision (% of episodes)", "SC override share (% of steps)",
                      "mean ego speed (m/s)"]
    assert "training seeds" in fig.axes[0].get_ylabel()
    reruns = _scores().drop(columns=["override_share"])  # the paper's protocol, before the override column (quick)
    reruns.loc[reruns["method"] != "mpc", "protocol"] = "one training seed, its model re-run on different episodes"
    fig = draw_run_scores(reruns)
    assert fig.axes[0].get_ylabel() == "Hard row (n = runs)" and "Per-run scores" in fig.texts[0].get_text()
    assert [t.get_text() for t in fig.axes[2].texts] == ["not recorded in these tables"] and not _dots(fig.axes[2]).size


def test_the_page_shows_the_claims_tables_verdicts_and_a_rewrite_changes_nothing(site):
    figures, page = site
    claims = pd.read_csv(figures / "table_claims.csv", dtype=str, keep_default_na=False)
    claims.loc[claims["claim"] == "3", "verdict"] = "reproduced"  # the page says what the table says
    claims.to_csv(figures / "table_claims.csv", index=False)
    assert update_results_page(page, figures, "laptop") is True
    text, png = page.read_text(), (figures / FIGURE).read_bytes()
    for _, r in claims.iterrows():
        section = text.split(f"#### Claim {r['claim']}: ")[1].split("####")[0]
        assert f"- **Verdict:** {r['verdict']}; n = {r['n']} training seeds" in section
    claim3 = text.split("#### Claim 3: ")[1].split("####")[0]
    assert "**Still needs:** nothing; decided" in claim3
    claim2 = text.split("#### Claim 2: ")[1].split("####")[0]  # pending: DRL-ORMOC and DAROM-MLP are missing
    assert claim2.count("pending (first interim at n = 5)") == 1 and "the next interim, n = 5 training seeds" in claim2
    assert "DAROM-GRU: 5 (seeds 0–4); No Encoder: 3 (seeds 0–2); DRL-ORMOC: 0; DAROM-MLP: 0" in claim2
    assert text.startswith(HAND) and text.endswith("Hand-written closing line.\n")
    assert all(f"hand text above {b}." in text and "\nold\n" not in text for b in PAGE_BLOCKS)
    assert "![Per-seed scores of the Hard rows](../figures/fig_run_scores_hard.png)" in text
    stamp = (figures / FIGURE).stat().st_mtime_ns
    assert update_results_page(page, figures, "laptop") is False  # twice: the same bytes, page and figure
    assert page.read_text() == text and (figures / FIGURE).read_bytes() == png
    assert (figures / FIGURE).stat().st_mtime_ns == stamp  # not even rewritten


def test_the_override_and_mpc_tables_per_row(site):
    figures, page = site
    update_results_page(page, figures, "laptop")
    text = page.read_text()
    scores = _scores()
    gru = scores[(scores["method"] == "darom-gru") & (scores["difficulty"] == "hard")
                 & (scores["delay_profile"] == "uniform")]
    share = text.split("<!-- override-share:start -->")[1].split("<!-- override-share:end -->")[0]
    assert f"| DAROM-GRU | on | 5 | {gru['override_share'].mean():.1f} [" in share
    assert "| DAROM-GRU w/o SC | off | 3 | – (no controller) |" in share
    assert "| Delayed State + Action Buffer + SC | on | 0 | – | – |" in share  # a claim's row with no seed yet
    mpc = text.split("<!-- mpc-comparison:start -->")[1].split("<!-- mpc-comparison:end -->")[0]
    row = next(line for line in mpc.splitlines() if line.startswith("| DAROM-GRU | on | 5 |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[3] == f"{gru['success_rate'].mean():.1f}"
    assert cells[4].startswith(f"{gru['success_rate'].mean() - 100.0:+.1f} [")
    assert cells[-1] == f"{int((gru['success_rate'] >= 100.0).sum())} of 5"
    assert "| MPC |" not in mpc and "| Delayed State + Action Buffer + SC |" not in mpc


@pytest.mark.parametrize("case", ["preset", "claims", "scores", "markers", "page"])
def test_bad_input_is_one_error_line_and_writes_nothing(site, case, capsys):
    figures, page = site
    preset = "nosuch" if case == "preset" else "laptop"
    if case == "claims":
        (figures / "table_claims.csv").unlink()
    if case == "scores":
        for f in FILES.values():
            (figures / f).unlink()
    if case == "markers":
        page.write_text(page.read_text().replace("<!-- run-scores:end -->", ""))
    before = page.read_text() if page.exists() else None
    if case == "page":
        page.unlink()
    rc = main(["--page", str(page), "--figures", str(figures), "--preset", preset])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("error: "), err
    expected = {"preset": "unknown preset 'nosuch'; allowed presets: ",
                "claims": "table_claims.csv does not exist", "scores": "no per-seed scores in",
                "markers": "<!-- run-scores:end -->", "page": "results page"}[case]
    assert expected in err[0]
    assert not (figures / FIGURE).exists()  # checked before anything is written
    assert (page.read_text() if page.exists() else None) == (before if case != "page" else None)


def test_settle_copies_the_strip_plot_from_its_staging_folder():
    assert any(fnmatch(FIGURE, p) for p in campaign.WRITTEN)
