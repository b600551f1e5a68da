"""Stages look alike: the same config field names for the same things, and one way to open a dataset."""

from __future__ import annotations

import ast
import re
from pathlib import Path

PKG = Path(__file__).resolve().parents[2] / "src" / "mucaslam"
# field name -> the name every stage uses for it
UNIFORM = {"data": "dataset", "output": "out", "output_dir": "out", "json_path": "out", "force": "overwrite",
           "sheet": "out", "options": "source"}


def _config_fields() -> list[tuple[str, str, str, str]]:
    """``(file, class, field, annotation)`` of every field declared with ``opt(...)``."""
    found = []
    for path in sorted(PKG.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if not isinstance(node, ast.ClassDef):
                continue
            for item in node.body:
                if (isinstance(item, ast.AnnAssign) and isinstance(item.target, ast.Name)
                        and isinstance(item.value, ast.Call) and getattr(item.value.func, "id", "") == "opt"):
                    found.append((str(path.relative_to(PKG)), node.name, item.target.id,
                                  ast.unparse(item.annotation)))
    return found


def test_config_fields_use_the_shared_names() -> None:
    fields = _config_fields()
    assert len(fields) > 100  # the scan sees the configs
    odd = [f"{f}: {c}.{name} (call it {UNIFORM[name]})" for f, c, name, _ in fields if name in UNIFORM]
    odd += [f"{f}: {c}.source is a path (the input is 'dataset'; 'source' is its SourceConfig)"
            for f, c, name, ann in fields if name == "source" and "Path" in ann]
    assert not odd, "\n".join(odd)


def test_datasets_are_opened_through_source_config() -> None:
    """Every stage opens its dataset with ``SourceConfig.open``, so --rig/--topics/--fps/--odometry reach all."""
    calls = re.compile(r"\bopen_dataset\(")
    outside = [f"{p.relative_to(PKG)}:{i}" for p in sorted(PKG.rglob("*.py")) if p.parent.name != "sources"
               for i, line in enumerate(p.read_text().splitlines(), 1)
               if calls.search(line) and not line.lstrip().startswith(("def ", "#"))]
    assert not outside, f"open_dataset called outside sources/ (use SourceConfig.open): {outside}"
