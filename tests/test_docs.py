"""The documentation site builds with Sphinx, warnings as errors, and shows every tutorial and figure.

One real build of ``docs/`` (MyST pages, the executed notebooks rendered without running them, the API
reference from the docstrings) into a temporary folder: about a minute on 2 cores.
"""
import os
import re
import subprocess
import sys
from pathlib import Path
from urllib.parse import unquote

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
TUTORIALS = sorted(p.stem for p in (DOCS / "tutorials").glob("*.ipynb"))

pytest.importorskip("sphinx")
pytest.importorskip("myst_nb")


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    out = tmp_path_factory.mktemp("site")
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
    run = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
                          "-d", str(out / ".doctrees"), str(DOCS), str(out / "html")],
                         capture_output=True, text=True, env=env, timeout=600)
    assert run.returncode == 0, f"sphinx -W failed:\n{run.stderr[-6000:]}"
    return out / "html"


def test_every_tutorial_has_its_page_in_reading_order(site):
    assert TUTORIALS == ["00_formulation", "01_environment", "02_training", "03_main_results",
                         "04_ablations", "05_delay_profiles"]
    toc = (DOCS / "tutorials.md").read_text()
    assert [m for m in re.findall(r"^tutorials/(\S+)$", toc, re.M)] == TUTORIALS
    for name in TUTORIALS:
        page = site / "tutorials" / f"{name}.html"
        assert page.exists(), f"no page for tutorial {name}"
        assert "cell_output" in page.read_text(), f"{name}: rendered without its outputs"


def test_every_image_a_page_references_is_in_the_site(site):
    pages = list(site.rglob("*.html"))
    seen = 0
    for page in pages:
        for src in re.findall(r'<img[^>]*\ssrc="([^"]+)"', page.read_text()):
            if src.startswith(("http:", "https:", "data:")):
                continue
            assert (page.parent / unquote(src.split("#")[0])).is_file(), f"{page.relative_to(site)}: missing {src}"
            seen += 1
    for name in TUTORIALS[:5]:  # the five notebooks that draw figures show them
        assert "<img" in (site / "tutorials" / f"{name}.html").read_text(), f"{name}: no figure"
    assert "fig_scenario.png" in (site / "index.html").read_text()
    assert seen > 10


def test_the_pages_the_readme_links_are_in_the_site(site):
    readme = (ROOT / "README.md").read_text()
    for doc in sorted(set(re.findall(r"\]\(docs/([\w/]+)\.md\)", readme))):
        assert (site / f"{doc}.html").exists(), f"README links docs/{doc}.md, which is not in the site"
    assert (site / "api.html").exists() and (site / "_api" / "darom.html").exists()
    assert "darom.scenario.env.OnRampMergeEnv" in (site / "_api" / "darom.scenario.html").read_text()
