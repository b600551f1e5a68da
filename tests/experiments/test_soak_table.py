"""experiments/soak_table.py: one results table from raw soak JSON files, its verdict computed from the runs."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

LOST_WHERE = {"never formed in the node (frames lost on the way in)": 0,
              "dropped by the node's queue (selector behind)": 0, "below min_cameras": 0}


def soak_result(lost: int, p95: float, exit_code: int = 0) -> dict:
    where = {**LOST_WHERE, "dropped by the node's queue (selector behind)": lost}
    return {"duration_s": 300.0, "published_sets": 6000, "answered_sets": 6000 - lost, "answered_complete": 6000 - lost,
            "answered_with_gaps": 0, "lost_sets": lost, "lost_sets_where": where, "unexplained": 0,
            "frames_sent_per_camera": 6000, "frames_received_per_camera": {"cam0": 6000, "cam1": 5999},
            "latency_e2e_ms": {"p50": 11.79, "p95": p95, "p99": 17.55}, "latency_in_node_ms": {"p95": 7.44},
            "select_ms": {"p50": 4.95, "p95": 6.28},
            "rss_mb": {"start": 177.6, "end": 176.5, "max": 181.0, "slope_mb_per_min_after_30s": 0.09},
            "node_cpu_percent": 26.0, "node_exit_code": exit_code, "node_stop_s": 0.22,
            "machine": {"load1_median_during": 0.53}}


def test_one_row_per_run_and_the_verdict_follows_the_worst_run(script: Callable[[str], ModuleType],
                                                               tmp_path: Path) -> None:
    table = script("soak_table")
    good, bad = tmp_path / "run1.json", tmp_path / "run2.json"
    good.write_text(json.dumps(soak_result(0, 15.59)))
    bad.write_text(json.dumps(soak_result(3, 31.0, exit_code=-9)))
    page = tmp_path / "ros.json"
    argv = [str(good), "--title", "soak", "--json", str(page), "--machine", "m", "--date", "2026-12-22"]
    assert table.main(argv) == 0
    entry = json.loads(page.read_text())["tables"][0]
    assert [r[0] for r in entry["rows"]] == ["run1"]
    assert entry["rows"][0][1] == "6000 / 6000 (6000 complete, 0 with gaps) / **0**"
    assert entry["rows"][0][3] == "5999 of 6000" and entry["rows"][0][-1] == "0 (0.2 s)"
    assert "**met**" in entry["notes"][-1]
    assert table.main([str(good), str(bad), *argv[1:]]) == 0  # same title: the table is replaced, not appended
    tables = json.loads(page.read_text())["tables"]
    assert len(tables) == 1 and [r[0] for r in tables[0]["rows"]] == ["run1", "run2"]
    assert tables[0]["rows"][1][2].startswith("0 never formed, 3 queue drops")
    assert "**NOT met**" in tables[0]["notes"][-1] and "-9" in tables[0]["notes"][-1]


def test_a_file_that_is_not_a_soak_result_is_refused_in_one_line(script: Callable[[str], ModuleType],
                                                                 tmp_path: Path, capsys) -> None:
    table = script("soak_table")
    broken = tmp_path / "run.json"
    broken.write_text("{}")
    assert table.main([str(broken), "--title", "t", "--json", str(tmp_path / "ros.json")]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "lacks" in err and "soak_ros.py" in err


def test_a_short_run_or_a_node_that_did_not_exit_cleanly_does_not_meet_the_goals(script: Callable[[str], ModuleType]
                                                                                 ) -> None:
    table = script("soak_table")
    short = soak_result(0, 10.0)
    short["rss_mb"]["slope_mb_per_min_after_30s"] = None
    short["node_cpu_percent"] = None
    assert table.row("short", short)[7].endswith("(no slope: under 40 s)") and table.row("short", short)[8] == "—"
    assert "**NOT met**" in table.summary({"short": short}) and "unknown" in table.summary({"short": short})
    killed = soak_result(0, 10.0, exit_code=-9)
    assert "**NOT met**" in table.summary({"killed": killed})
    assert "**met**" in table.summary({"clean": soak_result(0, 10.0)})
