"""The package's layout (issue 27): stages as subpackages, imports that only point down the stages,
no import cycle (``if __name__ == "__main__"`` blocks included), modules a reader takes in at one sitting, and no
compatibility shim for the old flat names (removed in 0.1.0: docs/changelog.md)."""
from __future__ import annotations

import ast
import importlib
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "darom"
# the stages, bottom to top: a module may import its own stage and the stages below it
STAGES = ["darom", "darom.delay", "darom.scenario", "darom.agents", "darom.experiments", "darom.results",
          "darom.bench", "darom.cli"]
MAX_LINES = 400


def _modules() -> dict[str, Path]:
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _imports(tree: ast.AST, package: str) -> list[str]:
    """Every module name ``tree`` imports, at any depth (functions and ``if __name__ == "__main__"`` blocks
    included: ``python -m`` a module runs its main block, so an import there is an edge like any other)."""
    found, todo = [], [tree]
    while todo:
        node = todo.pop()
        if isinstance(node, ast.Import):
            found += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(parts + ([base] if base else []))
            found += [base] + [f"{base}.{a.name}" for a in node.names]
        todo.extend(ast.iter_child_nodes(node))
    return found


def import_graph() -> dict[str, set[str]]:
    """module -> the package's modules it imports (a parent package it lies in is not an edge)."""
    modules = _modules()

    def resolve(name: str) -> str | None:
        while name and name not in modules:
            name = name.rpartition(".")[0]
        return name or None

    graph = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        targets = {resolve(n) for n in _imports(ast.parse(path.read_text()), package) if n.startswith("darom")}
        graph[name] = {t for t in targets if t and t != name and not name.startswith(t + ".")}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v), on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def stage(module: str) -> int:
    if module == "darom.__main__":  # ``python -m darom``: the command line's entry point
        return len(STAGES) - 1
    return max(i for i, s in enumerate(STAGES) if module == s or module.startswith(s + ".") or s == "darom")


def test_the_import_graph_has_no_cycle():
    assert cycles(import_graph()) == []


def test_the_cycle_check_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_imports_point_down_the_stages():
    up = sorted(f"{m} -> {t}" for m, ts in import_graph().items() for t in ts if stage(t) > stage(m))
    assert up == []


def test_every_stage_is_a_subpackage_and_the_top_level_holds_only_shared_leaves():
    for s in STAGES[1:]:
        assert (ROOT / s.replace(".", "/") / "__init__.py").exists(), s
    top = sorted(p.stem for p in PACKAGE.glob("*.py"))
    assert top == ["__init__", "__main__", "_sumo", "artifacts", "locks", "spec", "utils", "validation", "workers"]
    leaves = {f"darom.{m}" for m in top if not m.startswith("__")}
    graph = import_graph()
    assert all(stage(t) == 0 for m in leaves for t in graph[m]), "a shared leaf imports a stage"


def test_no_module_is_longer_than_a_sitting():
    long = {str(p.relative_to(ROOT)): n for p in PACKAGE.rglob("*.py")
            if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert long == {}


def test_the_old_flat_names_are_gone_and_the_new_ones_import():
    """0.1.0 keeps no compatibility shim (docs/changelog.md): an old name fails as any unknown module does."""
    code = """
import importlib, darom
for old in ("darom.encoders", "darom.env", "darom.grid", "darom._sac", "darom.tables", "darom.toy"):
    try:
        importlib.import_module(old)
    except ModuleNotFoundError:
        continue
    raise SystemExit(f"{old} still imports")
for name in ("make_env", "merge_layout"):
    assert not hasattr(importlib.import_module("darom.agents"), name), name
assert not hasattr(importlib.import_module("darom.experiments"), "training_jobs")
from darom.agents.stack import make_env
assert darom.make_env is make_env
print("ok")
"""
    got = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert got.returncode == 0 and got.stdout.strip() == "ok", got.stderr[-2000:] or got.stdout


@pytest.mark.parametrize("preset", ["quick", "laptop"])
def test_the_committed_archive_is_found_by_its_legacy_names(preset):
    """The committed archives predate complete keys (darom.experiments.keys): today's run names differ
    from theirs, as they must once the whole env config is keyed. What stays pinned is that each run's
    *legacy* name (darom.experiments.archive.legacy_run_name) finds its archived record, so that
    ``--accept-archived`` can use it (noted) and the default can name why it refuses it."""
    from darom.experiments.archive import legacy_run_name
    from darom.experiments.jobs import training_jobs
    from darom.experiments.presets import resolve_preset

    archived = {p.relative_to(ROOT / "figures" / f"{preset}-episodes" / "runs").as_posix()
                for p in (ROOT / "figures" / f"{preset}-episodes" / "runs").glob("*/*/s*-*")}
    resolved = resolve_preset(preset)
    jobs = training_jobs(["main", "ablation", "delay_profiles"], resolved)
    names = {legacy_run_name(j["config"], resolved) for j in jobs}
    assert len(names) == len(jobs) > 20
    # records of the runs trained since (complete keys) sit beside them, so the legacy ones are a subset;
    # laptop's Easy/Medium runs are 20,000-step runs since 2026-12-20, whose legacy names the 5,000-step
    # records of 2026-12-17 must not answer
    same = {n for n in names if preset == "quick" or "/hard/" in n}
    assert same and same <= archived
    assert not (names - same) & archived
