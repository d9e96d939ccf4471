"""Sphinx configuration of the DAROM documentation (MyST pages, executed notebooks, autodoc).

Build: ``python -m sphinx -W -b html docs docs/_build/html`` (tests/test_docs.py does it with -W),
then open ``docs/_build/html/index.html``. The notebooks in ``docs/tutorials/`` are rendered as
they were executed by ``./run_all.sh``; they are never executed here (``nb_execution_mode = "off"``).
"""
from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

project = "DAROM"
author = "The DAROM contributors"
copyright = "2026, " + author
release = "0.1.0"

extensions = [
    "myst_nb",                  # MyST Markdown pages and .ipynb notebooks
    "sphinx.ext.autodoc",       # the API reference from the docstrings
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
]

# .rst first: autosummary writes its generated API pages (reStructuredText) with the first suffix
source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
root_doc = "index"
exclude_patterns = ["_build", "measurements/**", "**/.ipynb_checkpoints", "README.md"]

# the notebooks are published executed by ./run_all.sh: render them, never run them
nb_execution_mode = "off"
# the notebooks' Markdown outputs (tables written by pandas' to_markdown) are GitHub-flavoured: rendered as
# tables, not as raw "| ... |" text (tests/test_docs.py fails on a raw one)
nb_render_markdown_format = "gfm"
nb_render_image_options = {}
nb_mime_priority_overrides = [("html", "image/gif", 5)]

myst_enable_extensions = ["colon_fence", "deflist", "dollarmath"]
myst_heading_anchors = 3

# members defined in each module only (a package's re-exports are documented where they are defined)
autodoc_default_options = {"members": True, "undoc-members": False, "show-inheritance": False,
                           "ignore-module-all": True}
autodoc_inherit_docstrings = False  # gymnasium's and SB3's own docstrings are theirs, not ours
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_mock_imports: list[str] = []

html_theme = "sphinx_book_theme"
html_title = "DAROM"
html_static_path = ["_static"]
html_css_files = ["darom.css"]
html_js_files = ["darom.js"]
html_theme_options = {
    "show_toc_level": 2,
    "home_page_in_toc": False,  # the title links home; "Install and quickstart" is the first entry
    "use_download_button": True,
    "icon_links": [{"name": "The authors' release", "url": "https://github.com/amin-tabrizian/DAROM",
                    "icon": "fa-brands fa-github"},
                   {"name": "The paper (arXiv:2403.11852)", "url": "https://arxiv.org/abs/2403.11852",
                    "icon": "fa-solid fa-file-lines"}],
}


# Links from a page to a committed file outside the site (``../figures/table_main_results.md``,
# ``../darom/scenario/env.py``) or to a folder: on GitHub they open the file; in the site a file becomes a
# download link (Sphinx copies it) and a folder its path in code. A link to a missing path stays as
# it is, so MyST reports it and ``-W`` fails the build.
_LINK = re.compile(r"(?<!!)\[([^\]\n]+)\]\(([^)\s#]+)\)")
_DOC_SUFFIXES = {".md", ".ipynb", ".rst"}


def _rewrite_links(app, docname, source):
    srcdir = Path(app.srcdir).resolve()
    here = (srcdir / docname).parent

    def fix(m):
        text, target = m.group(1), m.group(2)
        if re.match(r"^[a-z]+:", target):
            return m.group(0)
        path = (here / target).resolve()
        inside = path.is_relative_to(srcdir) and not path.relative_to(srcdir).parts[:1] == ("measurements",)
        if not path.exists() or (inside and path.suffix in _DOC_SUFFIXES):
            return m.group(0)
        shown = path.relative_to(srcdir.parent).as_posix() if path.is_relative_to(srcdir.parent) else target
        if path.is_dir():
            return text if "`" in text else f"{text} (`{shown}/`)"
        return f"{{download}}`{text.replace('`', '')} <{target}>`"

    source[0] = _LINK.sub(fix, source[0])


# The docstrings write absolute values as |x| (plain text); reStructuredText would read a
# substitution reference. Shown as code instead.
_ABS = re.compile(r"(?<![|\w`])\|([^|\n`]+?)\|(?![|\w`])")


def _absolute_values(app, what, name, obj, options, lines):
    for i, line in enumerate(lines):
        if not line.lstrip().startswith(("| ", "+-", "+=")):  # tables and line blocks as they are
            lines[i] = _ABS.sub(r"``|\1|``", line)


# The API reference: one page per package (``darom``'s own modules, then each subpackage), every
# module found by pkgutil, so a new module is documented without editing anything. Written into
# ``_api/`` (ignored by git) before Sphinx reads the sources; a page is rewritten only when it changes.
def _api_pages(app):
    import pkgutil

    import darom

    found = [m.name for m in pkgutil.walk_packages(darom.__path__, "darom.") if not m.name.endswith("__main__")]
    # the public modules first, each package's private ones (a leading underscore) after them
    modules = ["darom"] + sorted(found, key=lambda n: (n.rpartition(".")[0], n.rpartition(".")[2].startswith("_"), n))
    groups: dict[str, list[str]] = {}
    for name in modules:
        parts = name.split(".")
        package = ".".join(parts[:2]) if len(parts) > 2 or (len(parts) == 2 and _is_package(name)) else "darom"
        groups.setdefault(package, []).append(name)
    out = Path(app.srcdir) / "_api"
    out.mkdir(exist_ok=True)
    for package, names in groups.items():
        title = "darom: the top-level modules" if package == "darom" else package
        body = [f"# {title}", ""]
        for name in names:  # the package's own docstring right under the title, then a section per module
            private = name.rpartition(".")[2].startswith("_")
            heading = f"## {name}" + (" (internal)" if private else "")
            body += ([] if name == package else [heading, ""]) + ["```{eval-rst}", f".. automodule:: {name}",
                                                                  "```", ""]
        text = "\n".join(body)
        path = out / f"{package}.md"
        if not path.exists() or path.read_text() != text:
            path.write_text(text)
    for stale in out.glob("*.md"):
        if stale.stem not in groups:
            stale.unlink()


def _is_package(name):
    import importlib.util

    spec = importlib.util.find_spec(name)
    return spec is not None and spec.submodule_search_locations is not None


def setup(app):
    app.connect("builder-inited", _api_pages)
    app.connect("source-read", _rewrite_links)
    app.connect("autodoc-process-docstring", _absolute_values)
