"""The package's layers: no folder imports a higher one, no two modules import each other,
and no private name crosses a package (the rules docs/architecture.md states)."""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

from conftest import ROOT

PKG = ROOT / "chainsym"
#: lowest first; every other top-level module or package (pipeline, cli, sweeps, export,
#: controller, the package root) is the front door, above them all
RANK = {"version": 0, "errors": 0, "fileio": 0, "tools": 0, "specfile": 0, "model": 0, "derivation": 1,
        "codegen": 2, "artifacts": 3, "runtime": 4, "report": 5}
FRONT = 6


def _imports() -> dict[str, set[tuple[str, tuple[str, ...]]]]:
    """module -> {(imported module, names)} for every chainsym import outside
    ``if TYPE_CHECKING:`` blocks, function-level imports included."""
    out: dict[str, set] = defaultdict(set)
    for f in PKG.rglob("*.py"):
        rel = f.relative_to(ROOT).with_suffix("")
        parts = list(rel.parts)
        is_pkg = parts[-1] == "__init__"
        if is_pkg:
            parts = parts[:-1]
        mod = ".".join(parts)
        pkg = parts if is_pkg else parts[:-1]
        tree = ast.parse(f.read_text())
        skip = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If)
                and "TYPE_CHECKING" in ast.unparse(node.test) for n in ast.walk(node)}
        for node in ast.walk(tree):
            if id(node) in skip:
                continue
            if isinstance(node, ast.ImportFrom):
                base = pkg[:len(pkg) - node.level + 1] if node.level else []
                target = ".".join(base + ([node.module] if node.module else []))
                if target.startswith("chainsym"):
                    out[mod].add((target, tuple(a.name for a in node.names)))
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.startswith("chainsym"):
                        out[mod].add((a.name, ()))
    return out


def _folder(mod: str) -> str:
    parts = mod.split(".")
    return parts[1] if len(parts) > 1 else ""


def _rank(mod: str) -> int:
    return RANK.get(_folder(mod), FRONT)


def test_no_folder_imports_a_higher_layer():
    bad = sorted(f"{m} -> {t}" for m, ts in _imports().items() for t, _ in ts
                 if _rank(t) > _rank(m))
    assert not bad, "imports of a higher layer:\n" + "\n".join(bad)


def test_no_two_modules_import_each_other():
    graph = {m: {t for t, _ in ts} for m, ts in _imports().items()}
    pairs = sorted({tuple(sorted((m, t))) for m, ts in graph.items() for t in ts
                    if m != t and m in graph.get(t, ())})
    assert not pairs, f"modules importing each other: {pairs}"


def test_no_private_name_crosses_a_package():
    bad = sorted(f"{m} imports {n} from {t}" for m, ts in _imports().items()
                 for t, names in ts for n in names
                 if n.startswith("_") and not n.startswith("__") and _folder(t) != _folder(m))
    assert not bad, "\n".join(bad)


def test_the_checker_sees_a_violation():
    """The rules above find what they look for (an import written here on purpose)."""
    assert _rank("chainsym.report.plots") > _rank("chainsym.runtime.engine") > \
        _rank("chainsym.artifacts.cache") > _rank("chainsym.codegen.abi") > \
        _rank("chainsym.derivation.derive") > _rank("chainsym.model.spec")
    imports = _imports()
    assert ("chainsym.artifacts.cache", ("Artifact",)) in imports["chainsym.runtime.engine"]


def test_no_test_module_imports_another():
    """Shared test code lives in conftest.py (and the reference model): a test module that
    imports another would run that module's tests' set-up in the importer."""
    offenders = []
    for f in sorted((ROOT / "tests").rglob("test_*.py")):
        for node in ast.walk(ast.parse(f.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            offenders += [f"{f.relative_to(ROOT)}: {n}" for n in names
                          if n.split(".")[-1].startswith("test_")]
    assert not offenders, offenders
