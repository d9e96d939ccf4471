"""Publishing executed notebooks as tutorials: a real notebook executed by real
papermill, then cleaned: PNG figures stay (a too-large one shrunk, not dropped), widgets and huge outputs go,
size capped, and the repository's absolute path is written relative to it."""
import json

import nbformat
import papermill as pm
import pytest

from darom.results.tutorials import notebook_title, publish_notebooks

CELLS = [
    "# 07 · A tiny tutorial\n\nReads without running.",
    "N = 3\nOUT = 'runs'",  # parameters
    "import io\nimport matplotlib\nmatplotlib.use('Agg')\nimport matplotlib.pyplot as plt\n"
    "from IPython.display import Image, display\nfig, ax = plt.subplots()\nax.plot(range(N))\n"
    "ax.set_xlabel('x (m)')\nbuf = io.BytesIO()\nfig.savefig(buf, format='png')\ndisplay(Image(buf.getvalue()))",
    "display({'application/vnd.jupyter.widget-view+json': {'model_id': 'abc', 'version_major': 2,"
    " 'version_minor': 0}, 'text/plain': 'FloatProgress(value=0.0)'}, raw=True)",
    "import sys\nfor i in range(2000):\n    sys.stderr.write(f'\\rprogress {i}')\nprint('line\\n' * 5000)",
    "display({'text/plain': 'x' * 600_000}, raw=True)",
    "display({'application/pdf': 'JVBERi0=', 'text/plain': '<Figure>'}, raw=True)",
    "print('run directory:', OUT)",
    "import sys\nsys.stderr.write('[grid 03:55:10] laptop: 54 training runs (0 cached)\\nwarning: kept\\n')\n"
    "sys.stderr.write('[grid 03:55:11] done eval x\\n')\nprint('[grid 03:55:12] on stdout stays')",
    # a large multi-panel figure (about 200 kB of PNG): published shrunk, never as a removal note
    "import numpy as np\nfig, axes = plt.subplots(2, 3, figsize=(18, 9))\nrng = np.random.default_rng(0)\n"
    "for k, a in enumerate(axes.flat):\n    for j in range(6):\n"
    "        a.plot(np.cumsum(rng.normal(size=400)), lw=0.8)\n"
    "    a.set_title(f'panel {k}'); a.grid(True)\nbuf = io.BytesIO()\nfig.savefig(buf, format='png', dpi=110)\n"
    "display(Image(buf.getvalue()))",
]


@pytest.fixture(scope="module")
def executed(tmp_path_factory):
    base = tmp_path_factory.mktemp("tutorial")
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_markdown_cell(CELLS[0])] + [nbformat.v4.new_code_cell(c) for c in CELLS[1:]]
    nb.cells[1].metadata["tags"] = ["parameters"]
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.metadata["widgets"] = {"application/vnd.jupyter.widget-state+json": {"state": {}}}
    nbformat.write(nb, base / "src.ipynb")
    (base / "out").mkdir()
    (base / "pyproject.toml").write_text("")  # the folder is a repository: its absolute path is written relative
    pm.execute_notebook(str(base / "src.ipynb"), str(base / "out" / "07_tiny.ipynb"),
                        parameters={"N": 5, "OUT": str(base / "runs" / "x")}, progress_bar=False,
                        kernel_name="python3")
    return base


def test_published_notebook_keeps_figures_and_drops_the_rest(executed):
    raw = nbformat.read(executed / "out" / "07_tiny.ipynb", as_version=4)
    assert any(c.metadata.get("papermill") for c in raw.cells)  # papermill really ran it
    [path] = publish_notebooks(executed / "out", executed / "docs", max_notebook_bytes=500_000)
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code" and "injected-parameters" not in c.metadata.get("tags", [])]
    assert [c.source for c in code] == CELLS[1:]
    assert any("image/png" in o.get("data", {}) for o in code[1].outputs)  # the figure, as PNG
    assert code[2].outputs == []  # the widget view is gone
    stream = "".join(o["text"] for o in code[3].outputs)
    assert "cut when publishing" in stream and len(stream) < 4000 and "progress 1999" in stream
    assert "\r" not in stream
    assert "removed when publishing" in code[4].outputs[0]["text"]  # the 600 kB output
    assert all("application/pdf" not in o.get("data", {}) for o in code[5].outputs)
    assert "widgets" not in nb.metadata and nb.metadata["papermill"] == {"parameters": {"N": 5, "OUT": "runs/x"}}
    assert all("papermill" not in c.metadata and "execution" not in c.metadata for c in nb.cells)
    assert path.stat().st_size < 500_000 < (executed / "out" / "07_tiny.ipynb").stat().st_size
    assert notebook_title(path) == "07 · A tiny tutorial"
    injected = [c for c in nb.cells if "injected-parameters" in c.metadata.get("tags", [])]
    assert [c.id for c in injected] == ["injected-parameters"]  # not papermill's random one: reruns are equal
    assert str(executed) in nbformat.writes(raw) and str(executed) not in path.read_text()
    assert 'OUT = "runs/x"' in injected[0].source and code[6].outputs[0]["text"] == "run directory: runs/x\n"
    logs = {o["name"]: o["text"] for o in code[7].outputs}  # the machine's clocked log lines go, the rest stays
    assert logs == {"stderr": "warning: kept\n", "stdout": "[grid 03:55:12] on stdout stays\n"}, logs


def test_a_too_large_figure_is_shrunk_not_removed(executed, tmp_path):
    import base64

    raw = nbformat.read(executed / "out" / "07_tiny.ipynb", as_version=4)
    png = "".join(o["data"]["image/png"] for o in raw.cells[-1].outputs if "image/png" in o.get("data", {}))
    assert len(png) > 120_000  # the figure as executed: over the limit below
    [path] = publish_notebooks(executed / "out", tmp_path, max_output_bytes=100_000)
    [out] = nbformat.read(path, as_version=4).cells[-1].outputs
    small = base64.b64decode(out["data"]["image/png"])
    assert small[:8] == b"\x89PNG\r\n\x1a\n" and len(out["data"]["image/png"]) <= 100_000
    assert "removed when publishing" not in json.dumps(out)


def test_publishing_is_stable_and_missing_input_is_an_error(executed, tmp_path):
    [a] = publish_notebooks(executed / "out", tmp_path / "a")
    [b] = publish_notebooks(executed / "out", tmp_path / "b")
    assert a.read_text() == b.read_text()
    json.loads(a.read_text())
    with pytest.raises(FileNotFoundError, match="no executed notebooks"):
        publish_notebooks(tmp_path / "empty", tmp_path / "c")
