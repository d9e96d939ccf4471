"""One folder per preset (darom.results.folders): no preset's run writes another preset's committed tables
or README blocks. The default ``./run_all.sh`` (quick) and smoke never touch the headline's ``figures/``,
``README.md``, ``docs/`` pages or ``docs/tutorials/``."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from darom.experiments.presets import PRESETS
from darom.results.folders import HEADLINE_PRESET, check_own, preset_folders
from darom.results.notebook import ParameterError, preset_figures
from darom.results.report import DOC_PAGES, update_readme

ROOT = Path(__file__).resolve().parents[1]


def _written(preset: str, root: Path = ROOT) -> set[Path]:
    f = preset_folders(preset, root)
    return {p.resolve() for p in (f.figures, f.readme, f.docs, f.tutorials) if p is not None}


def test_no_two_presets_share_a_folder_and_only_the_headline_has_the_readme():
    for p in PRESETS:
        for q in PRESETS:
            if p != q:
                assert not _written(p) & _written(q), (p, q)
    assert preset_folders(HEADLINE_PRESET).figures == ROOT / "figures"
    assert preset_folders(HEADLINE_PRESET).readme == ROOT / "README.md"
    assert preset_folders("quick").figures == ROOT / "figures" / "quick" and preset_folders("quick").readme is None
    smoke = preset_folders("smoke")
    assert all(p.is_relative_to(ROOT / "outputs" / "smoke") for p in (smoke.figures, smoke.readme, smoke.tutorials))
    for preset in PRESETS:
        if preset != HEADLINE_PRESET:
            with pytest.raises(ValueError, match="the figures folder of preset laptop \\(the headline\\)"):
                check_own(preset, figures=ROOT / "figures")
            with pytest.raises(ValueError, match="the README of preset laptop"):
                check_own(preset, readme=ROOT / "README.md")
    with pytest.raises(ValueError, match="figures/quick' is the figures folder of preset quick"):
        check_own("paper", figures=ROOT / "figures" / "quick")
    check_own(HEADLINE_PRESET, figures=ROOT / "figures", readme=ROOT / "README.md", docs=ROOT / "docs")


@pytest.fixture
def repo(tmp_path):
    """A copy of the committed README, figures and pages: a repository root to guard."""
    shutil.copy(ROOT / "README.md", tmp_path / "README.md")
    shutil.copytree(ROOT / "figures", tmp_path / "figures",
                    ignore=shutil.ignore_patterns("*-episodes", "steady", "quick-interim"))
    shutil.copytree(ROOT / "docs" / "tutorials", tmp_path / "docs" / "tutorials")
    shutil.copytree(ROOT / "docs" / "measurements", tmp_path / "docs" / "measurements")
    for page in DOC_PAGES:
        shutil.copy(ROOT / "docs" / page, tmp_path / "docs" / page)
    return tmp_path


def _snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_report_of_quick_writes_only_its_own_claims(repo):
    before = _snapshot(repo)
    for readme, figures in [(repo / "README.md", repo / "figures" / "quick"), (None, repo / "figures")]:
        with pytest.raises(ValueError, match="of preset laptop \\(the headline\\): preset quick writes its tables "
                                             "to figures/quick/"):
            update_readme(readme, figures, "quick", root=repo)
        assert _snapshot(repo) == before  # refused before anything was written
    (repo / "figures" / "quick" / "table_claims.md").unlink()
    assert update_readme(preset="quick", root=repo) is False  # its own folder, no README block
    assert _snapshot(repo) == before  # its claims written again (as committed), nothing else touched
    assert update_readme(preset="laptop", root=repo) is False  # and the headline's blocks are as committed


def test_a_notebook_refuses_to_write_quick_into_the_headline():
    assert preset_figures("quick", "") == ROOT / "figures" / "quick"
    assert preset_figures(HEADLINE_PRESET, "") == ROOT / "figures"
    with pytest.raises(ParameterError, match="parameter FIGURES_DIR: .* is the figures folder of preset laptop"):
        preset_figures("quick", str(ROOT / "figures"))
    nb = json.loads((ROOT / "notebooks" / "03_main_results.ipynb").read_text())["cells"]
    i = next(i for i, c in enumerate(nb) if "parameters" in c["metadata"].get("tags", []))
    params, check = "".join(nb[i]["source"]), "".join(nb[i + 1]["source"])
    ns: dict[str, object] = {}
    exec(params, ns)
    assert ns["FIGURES_DIR"] == "" and ns["PRESET"] == "quick"  # run by hand: quick's own folder
    ns["FIGURES_DIR"] = "../figures"
    ns["_ih"] = ["", params, ""]
    cwd = os.getcwd()
    try:
        os.chdir(ROOT / "notebooks")
        with pytest.raises(ParameterError, match="parameter FIGURES_DIR"):
            exec(check, ns)
    finally:
        os.chdir(cwd)


def _recording_venv(folder: Path, real: Path) -> Path:
    """A venv whose python records (and does not run) the grid, papermill, publish-notebooks and report
    calls; anything else (darom.results.folders) goes to the real interpreter."""
    (folder / "bin").mkdir(parents=True)
    py = folder / "bin" / "python"
    py.write_text(f"""#!/usr/bin/env bash
if [ "$1" = -m ] && [ "$2" = darom ] && [ "$3" = grid ]; then
  echo '{{"failed": 0, "failed_runs": []}}'; exit 0
fi
if [ "$1" = -m ] && [ "$2" = darom ]; then echo "$@" >> "{folder}/darom_args.txt"; exit 0; fi
if [ "$1" = -m ] && [ "$2" = papermill ]; then
  echo "$@" >> "{folder}/papermill_args.txt"; touch "$4"; exit 0
fi
exec "{real}" "$@"
""")
    py.chmod(0o755)
    return folder


@pytest.mark.parametrize("preset", ["quick", "smoke", "laptop"])
def test_run_all_writes_each_preset_into_its_own_folder(tmp_path, preset):
    """The real run_all.sh, every step (its python calls recorded): the folders it hands the notebooks,
    publish-notebooks and report are the preset's own, never the headline's for quick or smoke."""
    if not (Path(sys.prefix) / ".darom-stamp").exists():
        pytest.skip("run_all.sh needs the bootstrapped venv")
    fake = _recording_venv(tmp_path / "venv", Path(sys.executable))
    outputs = tmp_path / "outputs"
    env = {**os.environ, "DAROM_VENV": str(fake), "DAROM_OUTPUTS": str(outputs), "DAROM_RUNS": str(tmp_path / "runs"),
           "PYTHONPATH": str(ROOT)}
    env.pop("DAROM_NOTEBOOKS", None)
    proc = subprocess.run(["bash", str(ROOT / "run_all.sh"), "--preset", preset, "--jobs", "1"], env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    own = preset_folders(preset, ROOT, outputs / preset)
    calls = [line.split() for line in (fake / "papermill_args.txt").read_text().splitlines()]
    assert len(calls) == 6 and {c[c.index("FIGURES_DIR") + 1] for c in calls} == {str(own.figures)}
    darom = {line.split()[2]: line.split()[3:] for line in (fake / "darom_args.txt").read_text().splitlines()}
    assert darom["publish-notebooks"] == [str(outputs / preset), str(own.tutorials)]
    report = darom["report"]
    assert report[report.index("--figures") + 1] == str(own.figures)
    assert report[report.index("--tutorials") + 1] == str(own.tutorials)
    readme = report[report.index("--readme") + 1] if "--readme" in report else None
    assert readme == (str(own.readme) if own.readme else None)
    if preset != HEADLINE_PRESET:
        headline = _written(HEADLINE_PRESET)
        handed = [Path(c[c.index("FIGURES_DIR") + 1]) for c in calls] + [Path(own.tutorials)] + \
            [Path(report[i + 1]) for i, a in enumerate(report) if a in ("--figures", "--readme", "--tutorials")]
        assert not {p.resolve() for p in handed} & headline
