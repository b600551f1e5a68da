"""Bad inputs to the readers: FIFOs, negative stamps, size changes, unlisted cameras, repeated topics, bad JPEGs."""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np
import pytest

from mucaslam.core.errors import SourceError
from mucaslam.core.rig import default_rig, save_rig
from mucaslam.core.sequence import iter_framesets
from mucaslam.sources import open_dataset
from mucaslam.sources.bagsplit import open_bag
from mucaslam.sources.folder import FolderWriter
from mucaslam.sources.options import SourceConfig
from rosbag_writer import CamSpec, source_bgr, write_bag

PERIOD = 50_000_000


def _folder(root: Path, n_cameras: int = 2, n: int = 4, size: tuple[int, int] = (64, 48)) -> Path:
    rig = default_rig(n_cameras=n_cameras, width=64, height=48)
    writer = FolderWriter(root, rig)
    for c, cam in enumerate(rig.names):
        for i in range(n):
            writer.write("seq", cam, 1000 + i * PERIOD, source_bgr(c, i, *size))
    return root


def test_a_fifo_named_like_a_frame_is_skipped_and_counted(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    root = _folder(tmp_path / "ds")
    fifo = root / "seq" / "cam0" / f"{1000 + 9 * PERIOD}.png"
    os.mkfifo(fifo)
    with caplog.at_level(logging.WARNING, logger="mucaslam"):
        seq = open_dataset(root).sequence("seq")
        assert seq.frame_count("cam0") == 4  # the FIFO is not a frame (opening it would block forever)
        sets = list(iter_framesets(seq))
    assert len(sets) == 4
    assert "not regular files" in caplog.text and fifo.name in caplog.text


def test_a_negative_stamp_is_refused_naming_the_file(tmp_path: Path) -> None:
    root = _folder(tmp_path / "ds")
    (root / "seq" / "cam1" / "-5.png").write_bytes((root / "seq" / "cam1" / f"{1000}.png").read_bytes())
    with pytest.raises(SourceError, match=r"-5\.png.*>= 0"):
        open_dataset(root).sequence("seq").timestamps("cam1")


def test_frame_size_unlike_the_rig_or_the_camera_warns_once_per_camera(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    root = _folder(tmp_path / "ds")
    rig = default_rig(n_cameras=2, width=64, height=48)
    writer = FolderWriter(root, rig)
    for i in range(4):  # cam0 is 32x24 throughout (unlike the rig); cam1 switches to 80x60 from frame 2
        writer.write("seq", "cam0", 1000 + i * PERIOD, source_bgr(0, i, 32, 24))
    for i in (2, 3):
        writer.write("seq", "cam1", 1000 + i * PERIOD, source_bgr(1, i, 80, 60))
    with caplog.at_level(logging.WARNING, logger="mucaslam"):
        for fs in iter_framesets(open_dataset(root).sequence("seq")):
            for ref in fs.frames.values():
                assert ref is not None
                ref.load()
    lines = [r.getMessage() for r in caplog.records]
    cam0 = [m for m in lines if "camera cam0" in m]
    cam1 = [m for m in lines if "camera cam1" in m]
    assert len(cam0) == 1 and "32x24" in cam0[0] and "64x48" in cam0[0] and f"{1000}.png" in cam0[0]
    assert len(cam1) == 1 and "64x48" in cam1[0] and "80x60" in cam1[0] and f"{1000 + 2 * PERIOD}.png" in cam1[0]


def test_camera_folders_the_rig_does_not_list_are_named(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    root = _folder(tmp_path / "ds", n_cameras=6)
    save_rig(default_rig(n_cameras=3, width=64, height=48), root / "rig.yaml")
    with caplog.at_level(logging.WARNING, logger="mucaslam"):
        ds = open_dataset(root)
    assert ds.rig.names == ("cam0", "cam1", "cam2")
    assert "['cam3', 'cam4', 'cam5']" in caplog.text and "not in the rig" in caplog.text


def test_a_repeated_topics_camera_is_refused() -> None:
    cfg = SourceConfig(topics=("cam0=/a/image_raw", "cam1=/b/image_raw", "cam0=/c/image_raw"))
    with pytest.raises(SourceError, match=r"'cam0' twice \(/a/image_raw and /c/image_raw\)"):
        cfg.topic_map()


def test_bag_without_camera_info_whose_first_jpeg_is_corrupt_keeps_the_good_frames(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    bag = write_bag(tmp_path / "bad.bag", "ros1", [CamSpec("cam0", "jpeg", info=False)], n_frames=4,
                    corrupt=("cam0", 0))
    with caplog.at_level(logging.WARNING, logger="mucaslam"):
        ds = open_bag(bag)
    cam = ds.rig.camera("cam0")
    assert (cam.width, cam.height) == (64, 48)
    assert "1 undecodable message(s) before the first good one" in caplog.text
    seq = ds.sequence("bad")
    assert seq.frame_count("cam0") == 4
    good = []
    for ref in seq.frames("cam0"):
        try:
            good.append(ref.load())
        except SourceError:
            continue
    assert len(good) == 3 and all(g.shape[:2] == (48, 64) for g in good)
    assert np.abs(good[0].astype(int) - source_bgr(0, 1, 64, 48).astype(int)).mean() < 8  # JPEG loss only
