"""Publish executed notebooks as tutorials a reader can read without running them:
``python -m darom publish-notebooks outputs/quick docs/tutorials``.

``run_all.sh`` executes ``notebooks/*.ipynb`` (committed clean, no outputs)
into ``outputs/<preset>/`` (ignored by git); this module copies those executed
notebooks to ``docs/tutorials/`` small enough to commit and to render on a
code host:

- figures stay as PNG outputs; every other rich output keeps only the
  light-weight types (:data:`KEEP_MIME`): widget views, PDFs, scripts and the
  like are dropped (``metadata.widgets`` too);
- stream outputs (logs, progress bars) keep the last :data:`STREAM_CHARS`
  characters, with carriage-return progress updates collapsed to their last state;
- any single output above ``max_output_bytes`` is replaced by a one-line note,
  and then the largest outputs go the same way until the notebook fits in
  ``max_notebook_bytes``;
- per-cell execution timings and papermill's machine paths are stripped
  (the notebook's parameters stay), so reruns give small diffs.
"""
from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any, Sequence

from darom.utils import atomic_write_text

KEEP_MIME = ("image/png", "image/gif", "text/plain", "text/markdown", "text/html", "text/latex")
WIDGET_MIME = "application/vnd.jupyter.widget-view+json"
STREAM_CHARS = 3000  # characters of a stream output kept (its end)
MAX_OUTPUT_BYTES = 400_000  # one output larger than this is replaced by a note
MAX_NOTEBOOK_BYTES = 3_000_000  # a published notebook is made to fit in this


def _size(output: Any) -> int:
    return len(json.dumps(output))


def _note(output: Any, why: str) -> Any:
    import nbformat

    return nbformat.v4.new_output("stream", name="stdout",
                                  text=f"[{_size(output) // 1000} kB output removed when publishing ({why}); "
                                       "run the notebook to see it]\n")


def _collapse_progress(text: str) -> str:
    """Keep only what a terminal would show of carriage-return progress updates."""
    return "\n".join(line.rsplit("\r", 1)[-1] for line in text.split("\n"))


def clean_output(output: Any, max_output_bytes: int = MAX_OUTPUT_BYTES) -> Any | None:
    """A published copy of one cell output, or ``None`` when nothing of it is kept."""
    if output.get("output_type") == "stream":
        text = _collapse_progress("".join(output.get("text", "")))
        text = re.sub(r"\n{3,}", "\n\n", text)
        if len(text) > STREAM_CHARS:
            text = f"[... {len(text) - STREAM_CHARS} characters cut when publishing ...]\n" + text[-STREAM_CHARS:]
        if not text.strip():
            return None
        output["text"] = text
    elif output.get("output_type") in ("display_data", "execute_result"):
        if WIDGET_MIME in output.get("data", {}):
            return None  # a widget view (progress bar...): its text/plain is only the widget's repr
        data = {k: v for k, v in output.get("data", {}).items() if k in KEEP_MIME}
        if not data:
            return None
        output["data"] = data
        output["metadata"] = {k: v for k, v in output.get("metadata", {}).items() if k in data}
    return _note(output, f"over {max_output_bytes // 1000} kB") if _size(output) > max_output_bytes else output


def clean_notebook(nb: Any, max_output_bytes: int = MAX_OUTPUT_BYTES,
                   max_notebook_bytes: int = MAX_NOTEBOOK_BYTES) -> Any:
    """Apply the publishing rules of the module docstring to an ``nbformat`` notebook (in place)."""
    import nbformat

    nb.metadata.pop("widgets", None)
    if "papermill" in nb.metadata:
        nb.metadata["papermill"] = {"parameters": nb.metadata["papermill"].get("parameters", {})}
    for cell in nb.cells:
        cell.metadata.pop("papermill", None)
        cell.metadata.pop("execution", None)
        if "injected-parameters" in cell.metadata.get("tags", []):
            cell.id = "injected-parameters"  # papermill draws a random id: a rerun would change the file
        if cell.cell_type == "code":
            cell.outputs = [o for o in (clean_output(o, max_output_bytes) for o in cell.outputs) if o is not None]
    while len(nbformat.writes(nb)) > max_notebook_bytes:
        cells = [(c, i) for c in nb.cells if c.cell_type == "code" for i in range(len(c.outputs))]
        if not cells:
            break
        cell, i = max(cells, key=lambda ci: _size(ci[0].outputs[ci[1]]))
        if _size(cell.outputs[i]) < 1000:
            break
        cell.outputs[i] = _note(cell.outputs[i], f"notebook over {max_notebook_bytes // 1000} kB")
    nbformat.validate(nb)
    return nb


def publish_notebooks(src: str | os.PathLike, dst: str | os.PathLike, names: Sequence[str] | None = None,
                      max_output_bytes: int = MAX_OUTPUT_BYTES,
                      max_notebook_bytes: int = MAX_NOTEBOOK_BYTES) -> list[Path]:
    """Clean every executed notebook of ``src`` (or the given ``names``) into ``dst``.

    :param src: folder of executed notebooks (``outputs/<preset>``)
    :param dst: folder of the published tutorials (``docs/tutorials``)
    :return: the written paths, in name order (the reading order of the notebooks)
    """
    import nbformat

    src, dst = Path(src), Path(dst)
    paths = sorted(src.glob("*.ipynb")) if names is None else [src / f"{n.removesuffix('.ipynb')}.ipynb"
                                                                 for n in names]
    if not paths:
        raise FileNotFoundError(f"no executed notebooks (*.ipynb) in {src}: run ./run_all.sh first")
    written = []
    for path in paths:
        if not path.exists():
            raise FileNotFoundError(f"{path} does not exist")
        nb = clean_notebook(nbformat.read(path, as_version=4), max_output_bytes, max_notebook_bytes)
        written.append(atomic_write_text(dst / path.name, nbformat.writes(nb)))
    return written


def notebook_title(path: str | os.PathLike) -> str:
    """The first Markdown heading of a notebook (its file stem when it has none)."""
    import nbformat

    for cell in nbformat.read(path, as_version=4).cells:
        if cell.cell_type == "markdown":
            for line in cell.source.splitlines():
                if line.startswith("#"):
                    return line.lstrip("#").strip()
    return Path(path).stem
