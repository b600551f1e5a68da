"""Every project file format has one owner module (reader + writer); nothing else touches its files raw.

The formats: choices (``core/choices.py``), labels (``labels/table.py``), the per-frame evaluation table
(``evaluation/evaluate.py``), the model sidecar (``nets/sidecar.py``), the vocabulary's build record
(``slam/vocab.py``), the SLAM run summaries (``slam/summary.py``), up-to-date stamps (``core/stamps.py``) and TUM
trajectories (``core/poses.py``); the one
naming rule of a JSON file beside another file is ``core/sidecar.py``. The scan is of the AST, so docstrings
and comments do not count.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

SRC = Path(__file__).resolve().parents[2] / "src"
PKG = SRC / "mucaslam"

PARQUET_OWNERS = {
    "core/choices.py": "choices",
    "labels/table.py": "labels",
    "evaluation/evaluate.py": "frame_scores.parquet (written and read by evaluate only)",
}
JSON_CALLS = {"load", "loads", "dump", "dumps"}
# A raw json call whose statement names one of these handles that format's file.
JSON_FORMAT_MARKERS = {
    "sidecar": "nets/sidecar.py",
    "model.json": "nets/sidecar.py",
    "with_suffix('.json')": "nets/sidecar.py",
    "stamp_path": "core/stamps.py",
    "stamp.json": "core/stamps.py",
    "voc": "slam/vocab.py",
    "choices": "core/choices.py",
    "mucaslam.select.config": "core/choices.py",
    "mucaslam.labels.": "labels/table.py",
}
# Literals that spell a format's file name or metadata key: only its owner writes them down.
LITERAL_OWNERS = {
    "stamp.json": "core/stamps.py",
    "mucaslam.select.config": "core/choices.py",
    "mucaslam.labels.": "labels/table.py",
    "mucaslam-model/": "nets/sidecar.py",
}
SIDECAR_RULE_OWNER = "core/sidecar.py"  # ``.with_suffix(".json")``
TUM_OWNER = "core/poses.py"


def _files() -> Iterator[tuple[str, ast.Module]]:
    for path in sorted(PKG.rglob("*.py")):
        yield path.relative_to(PKG).as_posix(), ast.parse(path.read_text(encoding="utf-8"), str(path))


def _docstrings(tree: ast.Module) -> set[int]:
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                out.add(id(first.value))
    return out


def _statements(tree: ast.Module) -> Iterator[tuple[ast.stmt, ast.AST]]:
    """``(innermost statement, node)`` for every node below a statement."""
    def visit(node: ast.AST, stmt: ast.stmt | None) -> Iterator[tuple[ast.stmt, ast.AST]]:
        for child in ast.iter_child_nodes(node):
            inner = child if isinstance(child, ast.stmt) else stmt
            if inner is not None:
                yield inner, child
            yield from visit(child, inner)
    yield from visit(tree, None)


def violations(rel: str, tree: ast.Module) -> list[str]:
    """What ``rel`` (a path below ``src/mucaslam``) does raw that belongs to a format's owner."""
    out = []
    docs = _docstrings(tree)
    for stmt, node in _statements(tree):
        where = f"{rel}:{getattr(node, 'lineno', stmt.lineno)}"
        if isinstance(node, ast.Import | ast.ImportFrom) and rel not in PARQUET_OWNERS:
            names = [a.name for a in node.names]
            module = node.module if isinstance(node, ast.ImportFrom) else None
            parquet = module == "pyarrow.parquet" or (module == "pyarrow" and "parquet" in names)
            if parquet or "pyarrow.parquet" in names:
                out.append(f"{where}: pyarrow.parquet outside the Parquet owners {sorted(PARQUET_OWNERS)}")
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            func = node.func
            base = func.value.id if isinstance(func.value, ast.Name) else ""
            if base == "json" and func.attr in JSON_CALLS:
                text = ast.unparse(stmt)
                for marker, owner in JSON_FORMAT_MARKERS.items():
                    if marker in text and rel != owner:
                        out.append(f"{where}: raw json.{func.attr} of a {marker!r} file; go through {owner}")
            if (func.attr == "with_suffix" and node.args and isinstance(node.args[0], ast.Constant)
                    and node.args[0].value == ".json" and rel != SIDECAR_RULE_OWNER):
                out.append(f"{where}: .with_suffix('.json') outside {SIDECAR_RULE_OWNER}: use sidecar_path()")
            if base in ("np", "numpy") and func.attr in ("loadtxt", "savetxt", "genfromtxt") and rel != TUM_OWNER:
                out.append(f"{where}: np.{func.attr}: trajectories are read and written by {TUM_OWNER}")
        if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add):
            for side in (node.left, node.right):
                json_name = isinstance(side, ast.Constant) and str(side.value).endswith(".json")
                if json_name and rel not in (SIDECAR_RULE_OWNER, "core/stamps.py"):
                    out.append(f"{where}: a name + '.json' rule; use core.sidecar.sidecar_path()")
        if isinstance(node, ast.Constant) and isinstance(node.value, str | bytes) and id(node) not in docs:
            value = node.value.decode(errors="replace") if isinstance(node.value, bytes) else node.value
            for marker, owner in LITERAL_OWNERS.items():
                if marker in value and rel != owner:
                    out.append(f"{where}: {value!r} spells {owner}'s format; import its constant instead")
        if isinstance(node, ast.FunctionDef) and node.name in ("read_tum", "write_tum") and rel != TUM_OWNER:
            out.append(f"{where}: a second {node.name}; trajectories belong to {TUM_OWNER}")
    return out


def test_no_module_touches_a_format_outside_its_owner() -> None:
    found = [v for rel, tree in _files() for v in violations(rel, tree)]
    assert not found, "raw access to project formats outside their owners:\n" + "\n".join(found)


def test_the_owners_exist() -> None:
    owners = {*PARQUET_OWNERS, *JSON_FORMAT_MARKERS.values(), *LITERAL_OWNERS.values(), SIDECAR_RULE_OWNER, TUM_OWNER}
    assert not [o for o in owners if not (PKG / o).is_file()]


def test_the_scan_catches_the_raw_reads_it_replaced() -> None:
    """The shapes the owners replaced (a sidecar read by hand, choices read with pyarrow, the vocabulary's
    ``name + '.json'`` rule, a stamp name spelled out) each fail the scan."""
    cases = {
        'import json\nmeta = json.loads(source.with_suffix(".json").read_text())\n': 2,
        'import json\nsidecar = json.loads(weights_json.read_text())\n': 1,
        "def f(p):\n    import pyarrow.parquet as pq\n    return pq.read_table(p)\n": 1,
        'side = out.with_name(out.name + ".json")\n': 1,
        'KEY = b"mucaslam.select.config"\n': 1,
        'p = folder / "stamp.json"\n': 1,
    }
    for code, n in cases.items():
        assert len(violations("slam/example.py", ast.parse(code))) == n, code
    assert violations("core/choices.py", ast.parse("import pyarrow.parquet as pq\n")) == []


# the packages that read or write a SLAM run's summary.json (train/cnn.py's own training summary is another format)
SLAM_SUMMARY_READERS = ("slam/", "demo.py", "cli/slam.py", "view/")
SLAM_SUMMARY_OWNER = "slam/summary.py"


def test_slam_summaries_go_through_their_owner() -> None:
    found = []
    for rel, tree in _files():
        if not rel.startswith(SLAM_SUMMARY_READERS) or rel == SLAM_SUMMARY_OWNER:
            continue
        for stmt, node in _statements(tree):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                    and isinstance(node.func.value, ast.Name) and node.func.value.id == "json"
                    and node.func.attr in JSON_CALLS and "summary" in ast.unparse(stmt)):
                found.append(f"{rel}:{node.lineno}: raw json.{node.func.attr} of a summary; use {SLAM_SUMMARY_OWNER}")
    assert (PKG / SLAM_SUMMARY_OWNER).is_file()
    assert not found, "\n".join(found)

