"""The README's and the documentation pages' generated blocks come from the committed tables and
measurement files: regenerating changes nothing, a changed table or measurement changes them, bad
input is a clear error."""
import json
import shutil
from pathlib import Path

import pandas as pd
import pytest

from darom import cli
from darom.results.claims import claims_markdown, check_claims
from darom.results.report import DOC_PAGES, replace_block, tables_preset, update_readme

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def copy(tmp_path):
    shutil.copy(ROOT / "README.md", tmp_path / "README.md")
    shutil.copytree(ROOT / "figures", tmp_path / "figures")
    if (ROOT / "docs" / "tutorials").exists():
        shutil.copytree(ROOT / "docs" / "tutorials", tmp_path / "docs" / "tutorials")
    for page in DOC_PAGES:
        shutil.copy(ROOT / "docs" / page, tmp_path / "docs" / page)
    shutil.copytree(ROOT / "docs" / "measurements", tmp_path / "docs" / "measurements")
    return tmp_path


FIX = "run `python -m darom report` and commit what it changes"


def _update(d, preset=None, **kw):  # None: the preset the committed tables record
    return update_readme(d / "README.md", d / "figures", preset, d / "docs" / "tutorials", **kw)


def test_committed_readme_is_what_the_committed_tables_generate(copy):
    _update(copy)
    assert (copy / "README.md").read_text() == (ROOT / "README.md").read_text(), f"README.md is stale: {FIX}"
    for page in DOC_PAGES:
        assert (copy / "docs" / page).read_text() == (ROOT / "docs" / page).read_text(), \
            f"docs/{page} is stale: {FIX}"
    assert (ROOT / "figures" / "table_claims.md").read_text() == claims_markdown(check_claims(ROOT / "figures"))


def test_a_changed_table_changes_the_readme_and_only_between_markers(copy):
    path = copy / "figures" / "table_main_results.csv"
    df = pd.read_csv(path)
    hard_gru = (df["method"] == "darom-gru") & (df["difficulty"] == "hard")
    df.loc[hard_gru, "success_rate_mean"] = 42.125
    df.to_csv(path, index=False)
    before = (copy / "README.md").read_text()
    assert _update(copy) is True
    after = (copy / "README.md").read_text()
    assert "42.12 [" in after and "42.12 [" not in before  # the Hard rows of the README
    results = (copy / "docs" / "results.md").read_text()
    assert "42.12 [" in results and "| main | DAROM-GRU, Hard | 42.1 / 99.8 |" in results  # and the full tables
    gap = after.split("<!-- paper-gap:start -->")[1].split("<!-- paper-gap:end -->")[0]
    assert ". SAC steps per agent: Easy " in gap and "the paper's 7M)" in gap  # a sentence, names kept
    outside = lambda t: t.split("<!-- results:start -->")[0] + t.split("<!-- paper-gap:end -->")[1]  # noqa: E731
    assert outside(after) == outside(before)
    assert _update(copy) is False  # and a second run is a no-op


def test_a_changed_measurement_changes_its_page(copy):
    bench = copy / "figures" / "bench_env_hard.json"
    data = json.loads(bench.read_text())
    data["env_steps_per_s"] = 4242.0
    bench.write_text(json.dumps(data))
    (copy / "docs" / "measurements" / "bench_new_thing.json").write_text(json.dumps({"batch_512": {
        "gru": {"gflop": 1.5, "fraction_of_limit": 0.25}}}))
    assert _update(copy) is True
    page = (copy / "docs" / "measurements.md").read_text()
    assert "| `env_steps_per_s` | 4242 |" in page
    assert "### bench_new_thing.json" in page and "| batch_512 / gru | 1.5 | 0.25 |" in page
    assert _update(copy) is False


def test_pages_without_markers_are_refused_and_missing_pages_skipped(copy):
    (copy / "docs" / "scenario.md").write_text("# no markers\n")
    with pytest.raises(ValueError, match="exactly one <!-- scenario-choices:start -->"):
        _update(copy)
    (copy / "docs" / "scenario.md").unlink()
    _update(copy)  # a page that is not there is not written
    assert not (copy / "docs" / "scenario.md").exists()


def test_replace_block_needs_its_markers():
    assert replace_block("a\n<!-- x:start -->\nold\n<!-- x:end -->\nb", "x", "new") == \
        "a\n<!-- x:start -->\nnew\n<!-- x:end -->\nb"
    with pytest.raises(ValueError, match="exactly one <!-- x:start -->"):
        replace_block("no markers", "x", "new")


def test_tables_of_another_preset_are_refused(copy):
    committed = tables_preset(copy / "figures")
    other = "smoke" if committed != "smoke" else "quick"
    path = copy / "figures" / "table_ablation.csv"
    pd.read_csv(path).assign(preset=other, timesteps=40_000).to_csv(path, index=False)
    with pytest.raises(ValueError, match=f"table_ablation.csv comes from preset {other}, not '{committed}'"):
        _update(copy, preset=committed)
    with pytest.raises(ValueError, match=f"cannot tell which preset .*found: .*{other}"):  # and no guess between two
        _update(copy)


def test_the_preset_is_read_off_the_tables(copy):
    committed = tables_preset(copy / "figures")
    for name in ("table_main_results", "table_ablation", "table_delay_profiles"):
        path = copy / "figures" / f"{name}.csv"
        pd.read_csv(path).assign(preset="paper").to_csv(path, index=False)
    assert tables_preset(copy / "figures") == "paper" != committed
    assert _update(copy) is True  # the commands in the blocks now name it
    assert "python -m darom report --preset paper" in (copy / "README.md").read_text()
    for name in ("table_main_results", "table_ablation", "table_delay_profiles"):
        (copy / "figures" / f"{name}.csv").unlink()
    with pytest.raises(ValueError, match="found: none"):
        tables_preset(copy / "figures")


def test_cli_errors_are_one_line(copy, capsys):
    assert cli.main(["report", "--preset", "huge", "--readme", str(copy / "README.md")]) == 2
    assert "error: unknown preset 'huge'" in capsys.readouterr().err
    assert cli.main(["claims", "--figures", str(copy / "nope")]) == 2
    assert "error: figures folder" in capsys.readouterr().err
    committed = pd.read_csv(copy / "figures" / "table_claims.csv").set_index("claim").loc[1, "verdict"]
    assert cli.main(["claims", "--figures", str(copy / "figures"), "--json"]) == 0
    assert f'"claim 1": "{committed}"' in capsys.readouterr().out  # decided again from the committed scores


def _verdict_lines(text):  # a README's verdicts block, or the block itself
    block = text.split("<!-- verdicts:start -->")[-1].split("<!-- verdicts:end -->")[0]
    return [line for line in block.splitlines() if line[:1].isdigit()]


def test_the_verdicts_block_is_one_line_per_claim_on_the_first_screen_and_rewriting_is_idempotent(copy):
    _update(copy)
    text = (copy / "README.md").read_text()
    table = pd.read_csv(copy / "figures" / "table_claims.csv")
    lines = _verdict_lines(text)
    assert len(lines) == len(table) == 6  # the paper's five and claim 6
    for line, (_, row) in zip(lines, table.iterrows()):
        assert line.startswith(f"{row['claim']}. ") and f"**{row['verdict'].split(' (')[0]}**" in line
        assert f"n = {row['n']}, " in line
        if isinstance(row["settle"], str) and "` (" in row["settle"]:  # an open claim says what it trains next
            assert "; next: " + row["settle"].split("` (")[1].rstrip(")") + "." in line
        elif isinstance(row["settle"], str) and row["settle"]:  # one at its last look: the seeds a decision needs
            assert row["verdict"] == "inconclusive" and "; " + row["settle"] + "." in line and "next:" not in line
        else:
            assert "next:" not in line
    head = text.split("<!-- verdicts:start -->")[1].splitlines()[1]
    assert "20,000 SAC steps per Hard agent (0.29 % of the paper's 7M)" in head and "`laptop`" in head
    end = [i for i, line in enumerate(text.splitlines(), 1) if line == "<!-- verdicts:end -->"]
    assert end and end[0] <= 45, f"the verdicts end on line {end}: the README's first screen is 45 lines"
    assert _update(copy) is False and (copy / "README.md").read_text() == text  # a second run changes nothing


def test_the_verdicts_block_follows_the_claims_table(copy):
    from darom.results.frontpage import verdicts_block

    _update(copy)
    path = copy / "figures" / "table_claims.csv"
    table = pd.read_csv(path)
    table.loc[table["claim"] == 1, ["verdict", "n", "interim", "settle"]] = \
        ["pending (first interim at n = 5)", 3, "–", "`python -m darom settle --preset laptop` (to n = 5, trains "
         "darom-gru seeds 3, 4)"]
    table.loc[table["claim"] == 3, ["verdict", "n", "interim", "settle"]] = ["not reproduced", 5, "1 of 2 (n = 5)", ""]
    table.loc[table["claim"] == 5, ["verdict", "n", "interim", "settle"]] = \
        ["inconclusive", 10, "2 of 2 (n = 10)", "a decision needs about n = 23 seeds per row at the observed effect"]
    table.to_csv(path, index=False)
    lines = _verdict_lines(verdicts_block(copy / "figures", "laptop", copy))
    assert "**not reproduced** (permutation test; n = 5, first interim)." in lines[2] and "next:" not in lines[2]
    assert "**inconclusive** (paired t-test; n = 10, second and last interim); a decision needs about n = 23" \
        in lines[4]
    assert "**pending**" in lines[0] and "next: to n = 5, trains darom-gru seeds 3, 4." in lines[0]
    # from the per-seed scores through the claims table to the README: claim 1 decided at n = 5
    for f in (copy / "figures").glob("run_scores_*.csv"):  # each table holds DAROM-GRU's uniform row
        scores = pd.read_csv(f)
        gru = (scores["method"] == "darom-gru") & (scores["difficulty"] == "hard")
        scores = scores[~gru | (scores["run"] < 3)].reset_index(drop=True)  # seeds 0-2 held: pending
        scores.to_csv(f, index=False)
    scores = pd.read_csv(copy / "figures" / "run_scores_main.csv")
    gru = (scores["method"] == "darom-gru") & (scores["difficulty"] == "hard")
    assert _update(copy) is True and "**pending**" in _verdict_lines((copy / "README.md").read_text())[0]
    scores.loc[gru, ["success_rate", "collision_rate"]] = [100.0, 0.0]
    more = pd.concat([scores[gru].iloc[[0]].assign(run=s) for s in (3, 4)])
    pd.concat([scores, more], ignore_index=True).to_csv(copy / "figures" / "run_scores_main.csv", index=False)
    assert _update(copy) is True
    line = _verdict_lines((copy / "README.md").read_text())[0]
    assert line.endswith("**reproduced** (one-sample t-test; n = 5, first interim).")
    assert pd.read_csv(path).set_index("claim").loc[1, "verdict"] == "reproduced"
