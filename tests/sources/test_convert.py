"""``mucaslam convert``: bags, EuRoC and videos to the folder layout; a rerun resumes."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

from mucaslam.sources import convert, detect_kind, open_dataset
from mucaslam.sources.bagsplit import open_bag
from mucaslam.sources.convert import ConvertConfig
from rosbag_writer import CamSpec, expected_image, six_cameras, write_bag
from source_files import write_euroc, write_video


def test_bag_to_folder_and_resume(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    bag = write_bag(tmp_path / "drive_sqlite", "sqlite3", six_cameras(), n_frames=6)
    source = open_bag(bag)
    out = convert.run(ConvertConfig(dataset=bag, out=tmp_path / "out", progress=False))
    folder = open_dataset(out)
    assert folder.rig.names == source.rig.names and folder.rig.camera("cam3").fx == source.rig.camera("cam3").fx
    src_seq, dst_seq = source.sequence("drive_sqlite"), folder.sequence("drive_sqlite")
    for c, spec in enumerate(six_cameras()):
        np.testing.assert_array_equal(dst_seq.timestamps(spec.name), src_seq.timestamps(spec.name))
        if spec.encoding != "jpeg":
            first = next(dst_seq.frames(spec.name)).load()
            np.testing.assert_array_equal(first, expected_image(spec, c, 0, 64, 48))
    files = sorted((out / "drive_sqlite").rglob("*.png"))
    assert len(files) == 35
    stamp = {f: f.stat().st_mtime_ns for f in files}
    files[0].unlink()  # as if the first run had been killed before this frame
    with caplog.at_level(logging.INFO, logger="mucaslam"):
        convert.run(ConvertConfig(dataset=bag, out=out, progress=False))
    assert "1 frames written, 34 already there" in caplog.text
    assert all(f.stat().st_mtime_ns == stamp[f] for f in files[1:]) and files[0].exists()


def test_corrupt_frame_becomes_a_counted_gap(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    bag = write_bag(tmp_path / "bad.bag", "ros1", [CamSpec("cam0", "jpeg")], n_frames=4, corrupt=("cam0", 2))
    with caplog.at_level(logging.WARNING, logger="mucaslam"):
        out = convert.run(ConvertConfig(dataset=bag, out=tmp_path / "out", progress=False))
    assert len(list((out / "bad" / "cam0").glob("*.png"))) == 3
    assert "1 frame(s) could not be decoded" in caplog.text and "/cam0/image_raw/compressed@" in caplog.text


def test_euroc_and_video_to_folder(tmp_path: Path) -> None:
    write_euroc(tmp_path / "euroc" / "MH_01", n=3)
    out = convert.run(ConvertConfig(dataset=tmp_path / "euroc", out=tmp_path / "from_euroc", progress=False))
    assert open_dataset(out).sequence("MH_01").frame_count("cam1") == 3
    for c in range(2):
        write_video(tmp_path / "vid" / f"cam{c}.mp4", c, 5)
    out = convert.run(ConvertConfig(dataset=tmp_path / "vid", out=tmp_path / "from_video", progress=False))
    seq = open_dataset(out).sequence("vid")
    assert [seq.frame_count(c) for c in ("cam0", "cam1")] == [5, 5] and len(seq) == 5


def test_converted_beside_the_bag_is_a_folder_dataset(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "drive.bag", "ros1", six_cameras()[:2], n_frames=3)
    assert detect_kind(tmp_path) == "bag"
    convert.run(ConvertConfig(dataset=bag, out=tmp_path, progress=False))  # rig.yaml + drive/cam0/... next to drive.bag
    assert detect_kind(tmp_path) == "folder"
    seq = open_dataset(tmp_path).sequence("drive")
    assert [seq.frame_count(c) for c in ("cam0", "cam1")] == [3, 3]
