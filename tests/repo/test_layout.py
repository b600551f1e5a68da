"""The package layout stays as docs/architecture.md describes it: stage packages, imports one way, no cycles."""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

SRC = Path(__file__).resolve().parents[2] / "src"
PKG = SRC / "mucaslam"
# The data flow, top to bottom: a package may import only the packages before it (and itself).
ORDER = (
    "core", "sources", "synth", "labels", "nets", "train", "select", "evaluation", "fit", "fusion", "slam", "ros",
    "view", "cli",
)
# Top-level modules may import anything but the CLI (the package root and the end-to-end demo).
TOP = {"__init__", "demo"}


def _modules() -> dict[str, Path]:
    mods = {}
    for f in PKG.rglob("*.py"):
        parts = list(f.relative_to(SRC).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        mods[".".join(parts)] = f
    return mods


def _imports(path: Path, module: str, type_checking: bool = False) -> Iterator[tuple[str, list[str], int]]:
    """``(imported module, imported names, line)`` for every import, inside functions too; the ones under
    ``if TYPE_CHECKING:`` (those never run) only with ``type_checking``."""
    tree = ast.parse(path.read_text(), str(path))
    skip = set() if type_checking else {
        id(n) for node in ast.walk(tree)
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)
        for n in ast.walk(node)
    }
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, [], node.lineno
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(anchor + ([base] if base else []))
            yield base, [a.name for a in node.names], node.lineno


def _resolve(name: str, mods: dict[str, Path]) -> str | None:
    while name and name not in mods:
        name = name.rpartition(".")[0]
    return name or None


def _graph(type_checking: bool = False) -> dict[str, set[str]]:
    mods = _modules()
    edges: dict[str, set[str]] = {m: set() for m in mods}
    for m, f in mods.items():
        for base, names, _ in _imports(f, m, type_checking):
            for target in [base, *(f"{base}.{n}" for n in names)]:
                r = _resolve(target, mods) if target.startswith("mucaslam") else None
                if r and r != m:
                    edges[m].add(r)
    return edges


def _stage(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def test_no_import_cycles_counting_imports_inside_functions_and_type_checking() -> None:
    # a TYPE_CHECKING import never runs, but a type-only cycle still ties two modules into one design unit
    edges = _graph(type_checking=True)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    assert cycles == []


def _allowed(here: str, there: str) -> bool:
    """May a module of package ``here`` import one of package ``there``? (``__init__`` is the package root.)"""
    if there == "__init__":  # the root holds only the version and the base error
        return True
    if here in TOP:  # the root and the end-to-end demo orchestrate stages, but never reach into the CLI
        return there != "cli"
    if there in TOP:  # a stage must not depend on the demo; only the CLI calls it
        return here == "cli"
    return here in ORDER and there in ORDER and ORDER.index(there) <= ORDER.index(here)


def test_packages_import_only_packages_above_them() -> None:
    wrong = [f"{m} -> {t}" for m, targets in _graph().items() for t in targets if not _allowed(_stage(m), _stage(t))]
    assert wrong == []
    assert set(ORDER) >= {d.name for d in PKG.iterdir() if (d / "__init__.py").exists()}


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def test_no_private_names_across_packages_and_a_public_api_per_package() -> None:
    mods = _modules()
    private = []
    for m, f in mods.items():
        for base, names, line in _imports(f, m):
            if not base.startswith("mucaslam") or _stage(base) == _stage(m):
                continue
            private += [f"{f.relative_to(SRC)}:{line} {base}.{n}" for n in names if _private(n)]
            private += [f"{f.relative_to(SRC)}:{line} {base}" for p in base.split(".") if _private(p)]
    assert private == []
    for pkg in (d for d in PKG.iterdir() if (d / "__init__.py").exists()):
        assert "__all__" in (pkg / "__init__.py").read_text(), f"{pkg.name}/__init__.py has no __all__"


def test_few_top_level_modules_and_no_long_files() -> None:
    top = sorted(f.name for f in PKG.glob("*.py"))
    assert len(top) <= 12, top
    long = {str(f.relative_to(SRC)): n for f in PKG.rglob("*.py") if (n := len(f.read_text().splitlines())) > 500}
    assert long == {}
