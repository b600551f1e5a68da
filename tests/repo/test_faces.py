"""A package's ``__init__`` re-exports only names that something imports through it (src, tests, experiments, docs).

A face nobody uses is dead weight that drifts from the modules; a package whose modules are the API says so in its
docstring and has an empty ``__all__``.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PKG = ROOT / "src" / "mucaslam"
# Reshaped together with the fusion package move; checked once that move has landed.
NOT_YET = {"slam", "ros"}


def _exported(init: Path) -> list[str]:
    for node in ast.walk(ast.parse(init.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Assign | ast.AnnAssign):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            if any(isinstance(t, ast.Name) and t.id == "__all__" for t in targets) and node.value is not None:
                return [e.value for e in ast.walk(node.value) if isinstance(e, ast.Constant)]
    return []


def _corpus(skip: Path) -> str:
    files = [p for d in ("src", "tests", "experiments", "docs") for p in (ROOT / d).rglob("*")
             if p.suffix in (".py", ".md") and p.is_file() and p != skip and "results" not in p.parts]
    return "\n".join(p.read_text(encoding="utf-8", errors="replace") for p in [*files, ROOT / "README.md"])


def test_every_exported_name_is_imported_through_its_package() -> None:
    unused = {}
    for init in sorted(PKG.glob("*/__init__.py")):
        pkg = init.parent.name
        if pkg in NOT_YET:
            continue
        text = _corpus(init)
        through = set()
        for m in re.finditer(rf"from mucaslam\.{pkg} import (?:\(([\w\s,]+)\)|([\w ,]+))", text):
            through.update(re.findall(r"\w+", m.group(1) or m.group(2)))
        through.update(re.findall(rf"mucaslam\.{pkg}\.(\w+)", text))
        missing = [name for name in _exported(init) if name not in through]
        if missing:
            unused[pkg] = missing
    assert not unused, f"names re-exported by a package __init__ that nothing imports through it: {unused}"
