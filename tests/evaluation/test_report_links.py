"""The evaluation report links the Rerun recordings made for it."""

from __future__ import annotations

from pathlib import Path

from mucaslam.evaluation.report import recording_blocks, recordings, to_html, to_markdown


def test_report_links_every_recording_in_its_folder_and_the_given_one(tmp_path: Path) -> None:
    (tmp_path / "recording.rrd").write_bytes(b"rrd")
    (tmp_path / "notes.txt").write_text("x")
    elsewhere = tmp_path / "other" / "select.rrd"
    elsewhere.parent.mkdir()
    elsewhere.write_bytes(b"rrd")
    found = recordings(tmp_path, elsewhere)
    assert found == [elsewhere, tmp_path / "recording.rrd"]
    blocks = recording_blocks(tmp_path, found)
    page = to_html(blocks, "t")
    assert '<a href="other/select.rrd">select.rrd</a>' in page
    assert '<a href="recording.rrd">recording.rrd</a>' in page
    assert "[recording.rrd](recording.rrd)" in to_markdown(blocks)


def test_no_recording_no_section(tmp_path: Path) -> None:
    assert recordings(tmp_path) == []
    assert recording_blocks(tmp_path, []) == []
