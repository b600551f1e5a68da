"""Folder layout (<root>/<seq>/<cam>/<t_ns>.png + rig.yaml) and EuRoC/ASL layout readers."""

from __future__ import annotations

import logging
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from mucaslam.core.errors import RigError, SourceError, SyncError
from mucaslam.core.rig import default_rig
from mucaslam.sources import detect_kind, open_dataset
from mucaslam.sources.euroc import open_euroc
from mucaslam.sources.folder import FolderWriter, open_folder
from rosbag_writer import source_bgr
from source_files import write_euroc

PERIOD = 50_000_000


def _write_folder(root: Path, n: int = 5, skip: tuple[str, int] | None = None) -> None:
    rig = default_rig(n_cameras=3, width=64, height=48)
    writer = FolderWriter(root, rig)
    for seq in ("seq1", "seq2"):
        for c, cam in enumerate(rig.names):
            for i in range(n):
                if skip == (cam, i) and seq == "seq1":
                    continue
                writer.write(seq, cam, 1000 + i * PERIOD + c * 1_000_000, source_bgr(c, i, 64, 48))


def test_folder_layout_round_trip(tmp_path: Path) -> None:
    _write_folder(tmp_path, skip=("cam1", 2))
    assert detect_kind(tmp_path) == "folder"
    ds = open_dataset(tmp_path)
    assert sorted(ds.sequences) == ["seq1", "seq2"]
    written = default_rig(n_cameras=3, width=64, height=48)  # read back from rig.yaml
    assert ds.rig.names == written.names and ds.rig.camera("cam2").fx == written.camera("cam2").fx
    np.testing.assert_allclose(ds.rig.camera("cam2").pose, written.camera("cam2").pose, atol=1e-12)
    seq = ds.sequence("seq1")
    assert [seq.frame_count(c) for c in ds.rig.names] == [5, 4, 5]
    np.testing.assert_array_equal(seq.timestamps("cam2"), 1000 + np.arange(5) * PERIOD + 2_000_000)
    sets = list(seq.framesets())
    assert len(sets) == 5 and sets[2].missing == ("cam1",) and sets[3].frames["cam1"] is not None
    frame = sets[4].frames["cam0"]
    assert frame is not None and frame.origin.endswith(f"seq1/cam0/{1000 + 4 * PERIOD}.png")
    np.testing.assert_array_equal(frame.load(), source_bgr(0, 4, 64, 48))  # PNG is lossless


def test_single_sequence_folder_uses_parent_rig(tmp_path: Path) -> None:
    _write_folder(tmp_path)
    ds = open_folder(tmp_path / "seq2")
    assert list(ds.sequences) == ["seq2"] and len(ds.rig) == 3 and ds.rig.name == "mucaslam-3cam"


def test_folder_without_rig_guesses_and_warns(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    _write_folder(tmp_path)
    (tmp_path / "rig.yaml").unlink()
    (tmp_path / "seq1" / "cam0" / "notes.png").write_bytes(b"")  # not a timestamp: ignored, counted
    with caplog.at_level(logging.WARNING, logger="mucaslam"):
        ds = open_folder(tmp_path)
        n = ds.sequence("seq1").frame_count("cam0")
    assert n == 5
    assert "intrinsics are guessed" in caplog.text and "1 image(s) not named <timestamp_ns>" in caplog.text
    assert ds.rig.camera("cam1").width == 64 and ds.rig.camera("cam1").fx == pytest.approx(0.8 * 64)


def test_folder_duplicate_stamp_and_missing_camera(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    _write_folder(tmp_path, n=3)
    stamp = 1000 + PERIOD
    cv2.imwrite(str(tmp_path / "seq1" / "cam0" / f"{stamp}.jpg"), source_bgr(0, 1, 64, 48))
    with pytest.raises(SyncError, match=rf"camera cam0 in .*seq1/cam0: duplicate timestamp {stamp} ns at frame 2"):
        open_folder(tmp_path).sequence("seq1").timestamps("cam0")
    for f in (tmp_path / "seq2" / "cam2").iterdir():
        f.unlink()
    (tmp_path / "seq2" / "cam2").rmdir()
    with caplog.at_level(logging.WARNING, logger="mucaslam"):
        seq = open_folder(tmp_path).sequence("seq2")
        report = seq.sync().report
    assert report.gaps["cam2"] == 3 and "no folder for camera cam2" in caplog.text


def test_folder_errors(tmp_path: Path) -> None:
    with pytest.raises(SourceError, match="no sequences found"):
        open_folder(tmp_path)
    with pytest.raises(SourceError, match="does not exist"):
        open_dataset(tmp_path / "nope")


def test_euroc_layout_with_sensor_yaml(tmp_path: Path) -> None:
    poses = write_euroc(tmp_path / "MH_01")
    write_euroc(tmp_path / "MH_02", n=3)
    assert detect_kind(tmp_path) == "euroc" and detect_kind(tmp_path / "MH_01") == "euroc"
    ds = open_dataset(tmp_path)
    assert sorted(ds.sequences) == ["MH_01", "MH_02"] and ds.rig.names == ("cam0", "cam1")
    cam1 = ds.rig.camera("cam1")
    assert (cam1.width, cam1.height, cam1.fx, cam1.fy, cam1.rate_hz) == (64, 48, 51.0, 51.0, 20.0)
    assert cam1.distortion_model.value == "radtan" and cam1.distortion[0] == pytest.approx(-0.28)
    np.testing.assert_allclose(cam1.pose, poses[1])
    seq = ds.sequence("MH_01")
    assert [seq.frame_count(c) for c in ds.rig.names] == [4, 4] and len(seq) == 4
    assert len(ds.sequence("MH_02")) == 3
    frame = next(seq.frames("cam1"))
    want = cv2.cvtColor(source_bgr(1, 0, 64, 48), cv2.COLOR_BGR2GRAY)
    np.testing.assert_array_equal(frame.load(), want)


def test_euroc_bad_calibration_and_csv(tmp_path: Path) -> None:
    write_euroc(tmp_path / "seq")
    sensor = tmp_path / "seq" / "mav0" / "cam0" / "sensor.yaml"
    data = yaml.safe_load(sensor.read_text().split("\n", 1)[1])
    del data["intrinsics"]
    sensor.write_text(yaml.safe_dump(data))
    with pytest.raises(RigError, match=r"cam0/sensor.yaml: missing or malformed key"):
        open_euroc(tmp_path / "seq")
    csv_path = tmp_path / "seq" / "mav0" / "cam1" / "data.csv"
    csv_path.write_text(csv_path.read_text() + "garbage,x.png\n")
    with pytest.raises(SourceError, match=r"cam1/data.csv:6: bad timestamp 'garbage'"):
        open_euroc(tmp_path / "seq", rig=default_rig(n_cameras=2)).sequence("seq").timestamps("cam1")
