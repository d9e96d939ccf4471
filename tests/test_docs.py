"""The documentation site builds with Sphinx, warnings as errors, and shows every tutorial and figure:
every Markdown table rendered as a table, no output stripped, the quickstart first in the navigation,
every term the README uses defined in the glossary, no machine's absolute path in what is published.

One real build of ``docs/`` (MyST pages, the executed notebooks rendered without running them, the API
reference from the docstrings) into a temporary folder: about a minute on 2 cores.
"""
import os
import re
import subprocess
import sys
from html import unescape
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


# what the README may use without a glossary entry: file names and everyday computing words
NOT_JARGON = {"API", "CITATION", "CPU", "GPU", "IEEE", "LICENSE", "MIT", "PNG", "PDF", "CSV", "JSON", "README",
              "URL", "HTML", "CI", "OK", "ID", "NB"}
# the terms of the paper and of this package that the README uses and a reader must be able to look up
PHRASES = ("the release", "the steady road", "the paper's road", "rliable", "IQM", "o_t", "u_t", "ω_t", "Ω_max",
           "x_t", "Delay-Aware Encoder", "preset")
# a row of a Markdown table left as text: "| a | b |" on a line of its own (its |---| row comes out of
# Sphinx's smart quotes as em dashes, so the row itself is what is matched)
_RAW_TABLE = re.compile(r"^[ \t]*\|[^\n]*\|[^\n]*\|[ \t]*$", re.M)


def glossary_terms(text: str) -> set[str]:
    """The terms a glossary page defines: each definition-list term (the line above a ``: `` line), split
    on commas ("SAC, SB3" defines both)."""
    lines = text.splitlines()
    terms = set()
    for above, line in zip(lines, lines[1:]):
        if line.startswith(": ") and above.strip():
            terms |= {t.strip() for t in above.split(",")}
    return terms


def undefined_terms(readme: str, terms: set[str]) -> list[str]:
    """The acronyms and PHRASES of ``readme``'s prose (code, links' targets and HTML comments left out) that
    ``terms`` does not define."""
    prose = re.sub(r"```.*?```|<!--.*?-->", "", readme, flags=re.S)
    prose = re.sub(r"`[^`]*`|\]\([^)]*\)", "", prose)
    acronyms = set(re.findall(r"\b[A-Z][A-Z0-9]+(?:-[A-Z0-9]+)*\b", prose)) - NOT_JARGON
    lower = {t.lower() for t in terms}
    used = acronyms | {p for p in PHRASES if p.lower() in prose.lower()}
    return sorted(t for t in used if t.lower() not in lower)


def _visible(html: str) -> str:
    """A page's text outside code blocks, scripts and styles (where ``|---|`` may legitimately appear)."""
    html = re.sub(r"<(pre|script|style)\b.*?</\1>", "", html, flags=re.S)
    return unescape(re.sub(r"<[^>]+>", "\n", html))


def _text(html: str) -> str:
    """A page's text, code included (highlighted code splits its words into spans)."""
    return unescape(re.sub(r"<[^>]+>", "", html))


def raw_tables(html: str) -> int:
    return len(_RAW_TABLE.findall(_visible(html)))


def test_every_markdown_table_is_rendered_and_no_output_is_stripped(site):
    """Tutorials 03-05 print their tables as Markdown (pandas' to_markdown): each must be an HTML table."""
    pages = sorted(site.rglob("*.html"))
    raw = {str(p.relative_to(site)): n for p in pages if (n := raw_tables(p.read_text()))}  # rows of raw tables
    stripped = [str(p.relative_to(site)) for p in pages if "removed when publishing" in p.read_text()]
    assert (raw, stripped) == ({}, []), f"Markdown tables left as text: {raw}; outputs stripped from: {stripped}"
    for name in ("03_main_results", "04_ablations", "05_delay_profiles"):
        assert "<table" in (site / "tutorials" / f"{name}.html").read_text(), f"{name}: no table"


def test_the_table_check_finds_a_raw_table():
    assert raw_tables("<p>| Method | Success |\n|:——|:——|\n| MPC | 83 |</p>") == 3
    assert raw_tables("<table><tr><td>MPC</td></tr></table><pre>|---|---|</pre>") == 0


def test_the_quickstart_comes_first_and_the_new_pages_are_in_the_site(site):
    nav = (site / "glossary.html").read_text().split("bd-docs-nav", 1)[1]
    first = re.search(r'<a class="reference internal" href="([^"]+)"', nav).group(1)
    assert first == "quickstart.html"
    for page in ("quickstart", "glossary", "changelog", "citing"):
        assert (site / f"{page}.html").exists(), page
    quick = _text((site / "quickstart.html").read_text())
    assert "--cwd notebooks" in quick and "pip install ." in quick and "config={" in quick
    for page in ("citing.html", "index.html"):
        assert "arxiv.org/abs/2403.11852" in (site / page).read_text()
    assert "@inproceedings{tabrizian2026darom" in _text((site / "citing.html").read_text())
    api = (site / "_api" / "darom.html").read_text()
    assert api.index("darom.artifacts") < api.index("darom._sumo"), "the API page opens on a private module"


def test_every_term_the_readme_uses_is_in_the_glossary():
    terms = glossary_terms((DOCS / "glossary.md").read_text())
    assert {"SC", "DRL-ORMOC", "RDMDP", "the release", "the steady road", "IQM", "rliable", "o_t", "u_t", "ω_t",
            "Ω_max"} <= terms
    assert undefined_terms((ROOT / "README.md").read_text(), terms) == []


def test_the_glossary_check_finds_an_undefined_term():
    terms = glossary_terms("SC\n: the safety controller\n\nthe release\n: the authors' code\n")
    assert terms == {"SC", "the release"}
    assert undefined_terms("The SC vetoes; `XYZ` is code; see the release.", terms) == []
    assert undefined_terms("The SC and the new FOO; the steady road.", terms) == ["FOO", "the steady road"]


def test_the_citation_files_agree_with_the_paper():
    import yaml

    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    paper = cff["preferred-citation"]
    title = "Delay-Aware Reinforcement Learning for Highway On-Ramp Merging under Stochastic Communication Latency"
    assert paper["title"] == title
    assert [a["family-names"] for a in paper["authors"]] == ["Tabrizian", "Huang", "Aziz", "Wei"]
    assert "MIT License" in (ROOT / "LICENSE").read_text() and cff["license"] == "MIT"
    for text in ((ROOT / "README.md").read_text(), (DOCS / "citing.md").read_text()):
        assert f"title     = {{{title}}}" in text
        assert "Tabrizian, Amin and Huang, Zhitong and Aziz, Arsyi and Wei, Peng" in text


def test_nothing_published_names_a_machines_folder():
    """Published tutorials and committed logs show paths relative to the repository."""
    absolute = re.compile(r"(?<![\w.~])/(?:work|home|root|tmp|Users|mnt|scratch)/[\w.+-]")
    files = sorted(DOCS.glob("tutorials/*.ipynb")) + sorted(p for p in (DOCS / "measurements").rglob("*")
                                                            if p.suffix in (".txt", ".md", ".json", ".csv"))
    found = {str(p.relative_to(ROOT)): len(m) for p in files if (m := absolute.findall(p.read_text()))}
    assert found == {}
