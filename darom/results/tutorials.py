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
- a PNG figure above ``max_output_bytes`` is made smaller rather than dropped
  (:func:`shrink_png`: a 256-colour palette first, which keeps its pixels and
  text sharp, then smaller sizes); any other single output above
  ``max_output_bytes`` is replaced by a one-line note, and then the largest
  outputs go the same way until the notebook fits in ``max_notebook_bytes``;
- log lines stamped with a clock (``[grid 03:55:10] laptop: 54 training runs (0 cached, 54 archived)``,
  :data:`CLOCKED_LOG`) are left out of stderr: they record the machine that ran the notebook (its clock, what
  its run folder had cached), not the tutorial, so a clean clone publishes the same notebook byte for byte;
- per-cell execution timings and papermill's machine paths are stripped
  (the notebook's parameters stay), so reruns give small diffs;
- the repository's absolute path (``run_all.sh`` passes absolute folders as
  parameters, and the outputs print them) is written relative to the repository
  (:func:`relative_paths`: ``/home/me/darom/runs/x`` becomes ``runs/x``), so a
  published tutorial names no machine's folders.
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
CLOCKED_LOG = re.compile(r"^\[[a-z_-]+ \d{2}:\d{2}:\d{2}\][^\n]*(\n|$)", re.MULTILINE)  # "[grid 03:55:10] ..."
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


def shrink_png(data: str, max_bytes: int) -> str:
    """A base64 PNG re-encoded to at most ``max_bytes`` of base64: quantized to a 256-colour palette (a
    plot has few colours, so it looks the same), then scaled down by steps of 0.85 while still too
    large, never below a third of its width. Pillow (matplotlib's own image library) does the work.

    :param data: the base64 text of a PNG, as a notebook stores it
    :param max_bytes: the largest base64 size wanted
    :return: the base64 text of the smaller PNG (the original when it already fits)
    """
    import base64
    import io

    from PIL import Image

    if len(data) <= max_bytes:
        return data
    image = Image.open(io.BytesIO(base64.b64decode(data))).convert("RGB")
    width, height = image.size
    scale, out = 1.0, data
    while scale > 1 / 3:
        sized = image if scale == 1.0 else image.resize((round(width * scale), round(height * scale)),
                                                          Image.Resampling.LANCZOS)
        buf = io.BytesIO()
        sized.quantize(256, method=Image.Quantize.MEDIANCUT).save(buf, "PNG", optimize=True)
        out = base64.b64encode(buf.getvalue()).decode("ascii")
        if len(out) <= max_bytes:
            break
        scale *= 0.85
    return out


def clean_output(output: Any, max_output_bytes: int = MAX_OUTPUT_BYTES) -> Any | None:
    """A published copy of one cell output, or ``None`` when nothing of it is kept."""
    if output.get("output_type") == "stream":
        text = _collapse_progress("".join(output.get("text", "")))
        if output.get("name") == "stderr":
            text = CLOCKED_LOG.sub("", text)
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
        if "image/png" in data and _size(output) > max_output_bytes:  # a figure: made smaller, not dropped
            budget = len(data["image/png"]) - (_size(output) - max_output_bytes) - 1000
            data["image/png"] = shrink_png("".join(data["image/png"]), max(budget, 1000))
        output["data"] = data
        output["metadata"] = {k: v for k, v in output.get("metadata", {}).items() if k in data}
    return _note(output, f"over {max_output_bytes // 1000} kB") if _size(output) > max_output_bytes else output


def relative_paths(text: str, root: str | os.PathLike) -> str:
    """``text`` with every absolute path under ``root`` written relative to it (``root`` itself as ``.``).

    :param text: any text (a cell's source, a stream, a repr)
    :param root: the repository's folder
    """
    for form in sorted({str(Path(root).absolute()), str(Path(root).resolve())}, key=len, reverse=True):
        form = form.rstrip("/")
        text = re.sub(re.escape(form) + r"/(?=[^\s'\"])", "", text)  # a path below the root: its relative form
        text = re.sub(re.escape(form) + r"(?![\w.+-])", ".", text)  # the root itself
    return text


def _relative_json(value: Any, root: str | os.PathLike) -> Any:
    if isinstance(value, str):
        return relative_paths(value, root)
    if isinstance(value, list):
        return [_relative_json(v, root) for v in value]
    if isinstance(value, dict):
        return {k: _relative_json(v, root) for k, v in value.items()}
    return value


def repository_root(path: str | os.PathLike) -> Path:
    """The nearest folder at or above ``path`` that holds a ``pyproject.toml`` or ``.git`` (the working
    directory when there is none)."""
    path = Path(path).resolve()
    for folder in (path, *path.parents):
        if (folder / "pyproject.toml").exists() or (folder / ".git").exists():
            return folder
    return Path.cwd().resolve()


def clean_notebook(nb: Any, max_output_bytes: int = MAX_OUTPUT_BYTES,
                   max_notebook_bytes: int = MAX_NOTEBOOK_BYTES, root: str | os.PathLike | None = None) -> Any:
    """Apply the publishing rules of the module docstring to an ``nbformat`` notebook (in place).

    :param root: the repository's folder, whose absolute path is written relative (``None``: left as is)
    """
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
        if root is not None:
            cell.source = relative_paths(cell.source, root)
            if cell.cell_type == "code":  # text outputs only: a PNG's base64 holds no path
                cell.outputs = [nbformat.from_dict(_relative_json(o, root)) if "image/png" not in o.get("data", {})
                                else o for o in cell.outputs]
    if root is not None and "papermill" in nb.metadata:
        nb.metadata["papermill"] = nbformat.from_dict(_relative_json(nb.metadata["papermill"], root))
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
                      max_notebook_bytes: int = MAX_NOTEBOOK_BYTES,
                      root: str | os.PathLike | None = None) -> list[Path]:
    """Clean every executed notebook of ``src`` (or the given ``names``) into ``dst``.

    :param src: folder of executed notebooks (``outputs/<preset>``)
    :param dst: folder of the published tutorials (``docs/tutorials``)
    :param root: the repository, whose absolute path the published copies write relative
        (``None``: :func:`repository_root` of ``dst``)
    :return: the written paths, in name order (the reading order of the notebooks)
    """
    import nbformat

    src, dst = Path(src), Path(dst)
    root = repository_root(dst) if root is None else Path(root)
    paths = sorted(src.glob("*.ipynb")) if names is None else [src / f"{n.removesuffix('.ipynb')}.ipynb"
                                                                 for n in names]
    if not paths:
        raise FileNotFoundError(f"no executed notebooks (*.ipynb) in {src}: run ./run_all.sh first")
    written = []
    for path in paths:
        if not path.exists():
            raise FileNotFoundError(f"{path} does not exist")
        nb = clean_notebook(nbformat.read(path, as_version=4), max_output_bytes, max_notebook_bytes, root)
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
