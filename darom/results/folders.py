"""Where each preset's results go: one folder per preset, so that no preset's run overwrites another's
committed tables or README blocks (the one rule, used by ``run_all.sh``, the notebooks and
``python -m darom report``).

- the **headline** preset (:data:`HEADLINE_PRESET`, ``laptop``): ``figures/``; its blocks are the
  README's (``README.md``) and the documentation pages' (``docs/``), its published notebooks
  ``docs/tutorials/``;
- a **scratch** preset (:data:`SCRATCH_PRESETS`, ``smoke``): everything under ``outputs/<preset>/``
  (ignored by git): ``figures/``, a copy of the README whose blocks it rewrites, ``tutorials/``;
- every other preset (``quick``, ``paper``): ``figures/<preset>/``, a committed snapshot beside the
  headline (``figures/quick/README.md`` says what it is); no README or page blocks (``report``
  writes only its claims table there); its published notebooks go to ``outputs/<preset>/tutorials``.

A clean clone's default ``./run_all.sh`` (``quick``) therefore leaves ``git status`` clean when its
results equal the committed ones. :func:`check_own` refuses a path that is another preset's committed
folder, README or pages (a run of ``quick`` writing into ``figures/``), with one line naming both.

``python -m darom.results.folders --preset P [--root DIR] [--outputs DIR]`` prints the folders as shell
assignments (``figures=... readme=... tutorials=... docs=...``, ``readme`` empty where none), which
``run_all.sh`` evaluates.
"""
from __future__ import annotations

import argparse
import os
import shlex
import sys
from dataclasses import dataclass
from pathlib import Path

HEADLINE_PRESET = "laptop"  # its tables are figures/ and its blocks the README's
SCRATCH_PRESETS = ("smoke",)  # written under outputs/<preset>/ only, never committed
REPO_ROOT = Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class PresetFolders:
    """The folders of one preset's results (see the module docstring)."""

    figures: Path  # tables and figures (the notebooks' FIGURES_DIR)
    readme: Path | None  # the README whose generated blocks show this preset (None: none)
    tutorials: Path  # the published executed notebooks
    docs: Path | None  # the documentation pages whose blocks show this preset (None: none)


def preset_folders(preset: str, root: str | os.PathLike = REPO_ROOT,
                   outputs: str | os.PathLike | None = None) -> PresetFolders:
    """The folders of ``preset``'s results.

    :param preset: a name of :data:`darom.experiments.presets.PRESETS`
    :param root: the repository (default: the one this package lies in)
    :param outputs: the preset's run output folder (default ``<root>/outputs/<preset>``; ``run_all.sh``
        passes its ``$DAROM_OUTPUTS/<preset>``)
    :raises ValueError: an unknown preset
    """
    from darom.experiments.presets import get_preset

    get_preset(preset)
    root = Path(root)
    outputs = Path(outputs) if outputs is not None else root / "outputs" / preset
    if preset == HEADLINE_PRESET:
        return PresetFolders(root / "figures", root / "README.md", root / "docs" / "tutorials", root / "docs")
    if preset in SCRATCH_PRESETS:
        return PresetFolders(outputs / "figures", outputs / "README.md", outputs / "tutorials", None)
    return PresetFolders(root / "figures" / preset, None, outputs / "tutorials", None)


def _committed(root: Path) -> dict[Path, str]:
    """Every committed folder, README and page folder of a preset -> ``"<what> of preset <name>"``."""
    from darom.experiments.presets import PRESETS

    owned: dict[Path, str] = {}
    for name in PRESETS:
        if name in SCRATCH_PRESETS:
            continue
        f = preset_folders(name, root)
        what = f"preset {name}" + (" (the headline)" if name == HEADLINE_PRESET else "")
        owned[f.figures.resolve()] = f"the figures folder of {what}"
        for path, kind in ((f.readme, "the README"), (f.docs, "the documentation pages"),
                           (f.tutorials if name == HEADLINE_PRESET else None, "the published notebooks")):
            if path is not None:
                owned[path.resolve()] = f"{kind} of {what}"
    return owned


def check_own(preset: str, root: str | os.PathLike = REPO_ROOT, **paths: str | os.PathLike | None) -> None:
    """Refuse a path that another preset's committed results own (:func:`preset_folders`).

    :param preset: the preset whose results are to be written
    :param paths: what is to be written, by name (``figures=``, ``readme=``, ``docs=``, ``tutorials=``);
        ``None`` is skipped
    :raises ValueError: one line naming the path, whose it is, and where ``preset`` writes
    """
    owned = _committed(Path(root))
    own = preset_folders(preset, root)
    mine = {p.resolve() for p in (own.figures, own.readme, own.docs, own.tutorials) if p is not None}
    for name, path in paths.items():
        if path is None:
            continue
        p = Path(path).resolve()
        if p in owned and p not in mine:
            raise ValueError(f"{name} {os.fspath(path)!r} is {owned[p]}: preset {preset} writes its tables to "
                             f"{_show(own.figures, root)} (darom.results.folders)")


def _show(path: Path, root: str | os.PathLike) -> str:
    try:
        return path.resolve().relative_to(Path(root).resolve()).as_posix() + "/"
    except ValueError:
        return str(path)


def main(argv: list[str] | None = None) -> int:
    """``python -m darom.results.folders --preset P [--outputs DIR]``: the folders as shell assignments."""
    parser = argparse.ArgumentParser(prog="python -m darom.results.folders", description=__doc__.splitlines()[0])
    parser.add_argument("--preset", required=True)
    parser.add_argument("--root", default=str(REPO_ROOT), help="the repository (default: this package's)")
    parser.add_argument("--outputs", default=None, help="the preset's run output folder (outputs/<preset>)")
    args = parser.parse_args(argv)
    try:
        f = preset_folders(args.preset, args.root, args.outputs)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for name in ("figures", "readme", "tutorials", "docs"):
        value = getattr(f, name)
        print(f"{name}={shlex.quote(str(value)) if value is not None else ''}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
