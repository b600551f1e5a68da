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


PRINCIPLES = ("one-writer", "no-alias", "integer-stamps", "stamps-cover-inputs", "partial-inputs",
              "validated-values", "bounded-memory", "no-overwrite", "distributed", "clear-errors")


def test_reliability_cases_are_grouped_by_the_principles_and_name_existing_tests() -> None:
    data = json.loads((RESULTS / "reliability.json").read_text(encoding="utf-8"))
    assert tuple(p["id"] for p in data["principles"]) == PRINCIPLES
    assert len(data["cases"]) >= 60
    for case in data["cases"]:
        assert set(case) == {"principle", "case", "test", "before", "after"}, case
        first, *more = case["test"].split(" (")[0].split(", ")  # "FILE::test, other_test (what it shows)"
        path, _, name = first.partition("::")
        source = (ROOT / path).read_text(encoding="utf-8")  # a case's test file exists ...
        for test in ([name] if name else []) + more:  # ... and defines each test it names
            assert f"def {test.split('[')[0]}(" in source, (path, test)


def test_a_case_of_an_unknown_principle_is_refused(script: Callable[[str], ModuleType]) -> None:
    rr = script("render_results")
    page = {"title": "R", "command": "pytest", "date": "2026-12-21", "machine": "m",
            "principles": [{"id": "clear-errors", "title": "Clear errors", "rule": "One line."}],
            "cases": [{"principle": "clear-errors", "case": "c", "test": "t", "before": "b", "after": "a"}]}
    text = rr.render(page, "r.json")
    assert "## Clear errors (`clear-errors`)" in text and "| c | b | a | t |" in text
    page["cases"].append({"principle": "speed", "case": "c", "test": "t", "before": "b", "after": "a"})
    with pytest.raises(ValueError, match="principle 'speed' is not one of"):
        rr.render(page, "r.json")
