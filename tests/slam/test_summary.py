"""slam/summary.py: the one reader and writer of a SLAM run's summary.json files."""

from __future__ import annotations

from pathlib import Path

import pytest

from mucaslam.core.errors import SlamError
from mucaslam.slam.summary import merge_summary, read_runs, read_summary, summary_path, write_summary


def test_stream_summaries_merge_into_the_run_folder(tmp_path: Path) -> None:
    (tmp_path / "cam1").mkdir()
    write_summary(summary_path(tmp_path / "cam1"), {"label": "cam1", "slam_cpu_s": 12.5})
    assert read_summary(summary_path(tmp_path / "cam1"))["slam_cpu_s"] == 12.5
    merge_summary(tmp_path, "cam1", {"label": "cam1"})
    merge_summary(tmp_path, "selected", {"label": "selected"})
    assert sorted(read_runs(summary_path(tmp_path))) == ["cam1", "selected"]


def test_a_broken_run_folder_summary_is_started_afresh(tmp_path: Path) -> None:
    summary_path(tmp_path).write_text("{not json")
    merge_summary(tmp_path, "cam0", {"label": "cam0"})
    assert list(read_runs(summary_path(tmp_path))) == ["cam0"]


def test_bad_summaries_are_one_clear_error(tmp_path: Path) -> None:
    with pytest.raises(SlamError, match=r"no SLAM summary at .*run 'mucaslam slam'"):
        read_summary(tmp_path / "cam0" / "summary.json")
    bad = tmp_path / "bad.json"
    bad.write_text("[1, 2]")
    with pytest.raises(SlamError, match="not a JSON object"):
        read_summary(bad)
    bad.write_text("{")
    with pytest.raises(SlamError, match="cannot read the SLAM summary"):
        read_summary(bad)
    bad.write_text('{"label": "cam0"}')
    with pytest.raises(SlamError, match="no 'runs' object"):
        read_runs(bad)
