"""Every file, folder and module the docs point at exists.

Checked in every tracked Markdown file: relative Markdown links, backticked repository paths (``src/...``,
``tests/...``, ``experiments/...``, ``scripts/...``, ``docs/...``), backticked package-relative source paths
(``ros/node.py``, ``slam/``) and dotted module paths (``mucaslam.core.stamps.Stamp``: the module must exist and
define the first name after it).
"""

from __future__ import annotations

import ast
import re
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PKG = ROOT / "src" / "mucaslam"
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
CODE = re.compile(r"`([^`\n]+)`")
REPO_DIRS = ("src/", "tests/", "experiments/", "scripts/", "docs/", "requirements/")
MODULE = re.compile(r"(?<![\w/.-])mucaslam(?:\.[A-Za-z_][A-Za-z0-9_]*)+")
SOURCE_FILE = re.compile(r"\.(py|launch|xml|json|onnx|safetensors|md)$")
# A results page may name what a past commit held ("the script at commit 03c66ff"): history, not a link.
HISTORICAL = re.compile(r"\bat commit [0-9a-f]{7,}|not part of the package any more")
PATH_TOKEN = re.compile(r"^[\w./{},*-]+$")


def _markdown_files() -> list[Path]:
    """README.md and every Markdown page of the repository's own folders (not a venv or a build)."""
    pages = [ROOT / "README.md"]
    for folder in ("docs", "experiments", "src", "tests", "scripts", "requirements"):
        pages += sorted(p for p in (ROOT / folder).rglob("*.md") if not any(part.startswith(".") for part in p.parts))
    return pages


def _subpackages() -> set[str]:
    return {p.name for p in PKG.iterdir() if (p / "__init__.py").exists()}


@cache
def _defined_names(path: Path) -> frozenset[str]:
    """Top-level names a module defines or imports (what ``module.NAME`` can refer to)."""
    tree = ast.parse(path.read_text(), str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            names.add(node.name)
        elif isinstance(node, ast.Assign):
            names.update(t.id for t in node.targets if isinstance(t, ast.Name))
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names.add(node.target.id)
        elif isinstance(node, ast.Import | ast.ImportFrom):
            names.update((a.asname or a.name).split(".")[0] for a in node.names)
    return frozenset(names)


@cache
def _source_literals() -> frozenset[str]:
    """Dotted strings the code itself uses (Parquet metadata keys such as ``mucaslam.select.config``)."""
    found: set[str] = set()
    for path in PKG.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Constant) and isinstance(node.value, str | bytes):
                value = node.value.decode(errors="replace") if isinstance(node.value, bytes) else node.value
                if value.startswith("mucaslam."):
                    found.add(value)
    return frozenset(found)


def _module_problem(dotted: str) -> str | None:
    """None when ``dotted`` is a module of the package, a module followed by a name it defines, or a dotted
    key the code writes."""
    if dotted in _source_literals():
        return None
    parts = dotted.split(".")
    for n in range(len(parts), 0, -1):
        base = ROOT / "src" / Path(*parts[:n])
        for file in (base.with_suffix(".py"), base / "__init__.py"):
            if file.exists():
                rest = parts[n:]
                if not rest or rest[0] in _defined_names(file) or (file.name == "__init__.py" and rest[0] in
                                                                    _lazy_names(file)):
                    return None
                return f"{'.'.join(parts[:n])} defines no {rest[0]!r}"
    return f"no module {dotted}"


def _lazy_names(init: Path) -> set[str]:
    """Names an ``__init__`` exports lazily (listed as strings, e.g. in ``__all__`` or a lazy table)."""
    tree = ast.parse(init.read_text(), str(init))
    return {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)}


def _path_exists(token: str, base: Path) -> bool:
    token = token.split("#")[0].split("::")[0].rstrip(".,:;")
    if any(ch in token for ch in "{}*<>"):
        return True  # a pattern (data/<seq>/..., cam{0,1}), not one path
    return (base / token).exists()


def _problems(md: Path) -> list[str]:
    text = md.read_text()
    subpackages = _subpackages()
    problems = []
    for lineno, line in enumerate(text.splitlines(), 1):
        where = f"{md.relative_to(ROOT)}:{lineno}"
        if HISTORICAL.search(line):
            continue
        for target in LINK.findall(line):
            if re.match(r"^[a-z]+:", target) or target.startswith("#"):
                continue  # a URL or an anchor in the same page
            if not _path_exists(target, md.parent):
                problems.append(f"{where}: link to missing {target}")
        for code in CODE.findall(line):
            for dotted in MODULE.findall(code):
                problem = _module_problem(dotted.rstrip("."))
                if problem:
                    problems.append(f"{where}: `{code}`: {problem}")
            for token in code.split():
                if not PATH_TOKEN.match(token) or "/" not in token:
                    continue
                if token.startswith(REPO_DIRS):
                    if not _path_exists(token, ROOT):
                        problems.append(f"{where}: `{token}` does not exist")
                elif (token.split("/")[0] in subpackages and (token.endswith("/") or SOURCE_FILE.search(token))
                      and not _path_exists(token, PKG)):
                    problems.append(f"{where}: `{token}` is not a file of src/mucaslam")
    return problems


@pytest.mark.parametrize("md", _markdown_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_doc_references_exist(md: Path) -> None:
    problems = _problems(md)
    assert not problems, "\n".join(problems)


def test_the_checker_sees_missing_targets(tmp_path: Path) -> None:
    """The checks above find something: a page naming missing files and modules fails them."""
    page = ROOT / "docs" / "_probe_missing.md"
    page.write_text("[gone](nowhere.md) `tests/test_gone.py` `ros/bagwriter.py` `mucaslam.core.nothing` "
                    "`mucaslam.core.stamps.NoSuchName` ok: `mucaslam.core.stamps.Stamp` `core/stamps.py`\n")
    try:
        problems = _problems(page)
    finally:
        page.unlink()
    assert len(problems) == 5, problems
