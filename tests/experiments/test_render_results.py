"""experiments/render_results.py: docs/results pages match their JSON, an edited number is caught."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "docs" / "results"


def test_repo_results_match_their_json(script: Callable[[str], ModuleType]) -> None:
    rr = script("render_results")
    assert sorted(RESULTS.glob("*.json")), "docs/results holds no JSON"
    assert rr.check(RESULTS) == []
    assert rr.main(["--check", "--dir", str(RESULTS)]) == 0


def test_an_edited_number_fails_the_check_naming_the_file(
    script: Callable[[str], ModuleType], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rr = script("render_results")
    copy = tmp_path / "results"
    shutil.copytree(RESULTS, copy)
    page = copy / "selector.md"
    text = page.read_text(encoding="utf-8")
    assert "95.4" in text
    page.write_text(text.replace("95.4", "97.4", 1), encoding="utf-8")
    assert rr.check(copy) == [page]
    assert rr.main(["--check", "--dir", str(copy)]) == 1
    assert "selector.md" in capsys.readouterr().err
    assert rr.main(["--dir", str(copy)]) == 0
    assert rr.check(copy) == []
    assert page.read_text(encoding="utf-8") == text


def test_render_states_command_date_machine_and_table(script: Callable[[str], ModuleType], tmp_path: Path) -> None:
    rr = script("render_results")
    data = {
        "title": "Toy",
        "intro": "What the toy measures.",
        "tables": [
            {
                "title": "Speed",
                "command": "mucaslam bench --builtin",
                "date": "2026-12-14",
                "machine": "2-core Intel Xeon CPU, no GPU",
                "columns": ["method", "median ms"],
                "rows": [["ORB", "52.2"], ["default", "3.10"]],
                "notes": ["Median of five runs."],
                "images": [{"path": "../img/x.png", "caption": "a plot"}],
            }
        ],
    }
    (tmp_path / "toy.json").write_text(json.dumps(data), encoding="utf-8")
    assert rr.main(["--dir", str(tmp_path)]) == 0
    md = (tmp_path / "toy.md").read_text(encoding="utf-8")
    lines = md.splitlines()
    assert lines[0].startswith("<!-- Generated from toy.json by experiments/render_results.py; do not edit by hand")
    assert "# Toy" in lines
    assert "## Speed" in lines
    assert "Command: `mucaslam bench --builtin`" in lines
    assert "Date: 2026-12-14" in lines
    assert "Machine: 2-core Intel Xeon CPU, no GPU" in lines
    assert "| method | median ms |" in lines
    assert "| default | 3.10 |" in lines
    assert "![a plot](../img/x.png)" in lines
    assert rr.check(tmp_path) == []
    data["tables"][0]["date"] = "14 Dec"  # type: ignore[index]
    (tmp_path / "toy.json").write_text(json.dumps(data), encoding="utf-8")
    with pytest.raises(ValueError, match="YYYY-MM-DD"):
        rr.check(tmp_path)
