"""Wheel odometry from every source: folder layout, EuRoC, a TUM file (--odometry), nav_msgs/Odometry in ROS 1 and
ROS 2 (sqlite3, mcap) bags written with rosbags; and what ``mucaslam inspect`` reports about it."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mucaslam.cli.main import main
from mucaslam.core.errors import SourceError
from mucaslam.core.poses import write_tum
from mucaslam.core.rig import default_rig
from mucaslam.sources import open_dataset, read_odometry
from mucaslam.sources.folder import FolderWriter, open_folder
from mucaslam.sources.inspect import describe
from mucaslam.sources.options import SourceConfig
from rosbag_writer import T0_NS, CamSpec, write_bag

STORAGES = ("ros1", "sqlite3", "mcap")


def _path(n: int, start: int = T0_NS, period: int = 10_000_000, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """A quarter circle of radius 2 m, ``n`` samples; ``scale`` stretches the positions (an odometry error)."""
    stamps = start + np.arange(n, dtype=np.int64) * period
    poses = np.tile(np.eye(4), (n, 1, 1))
    for k, a in enumerate(np.linspace(0, math.pi / 2, n)):
        c, s = math.cos(a), math.sin(a)
        poses[k, :2, :2] = [[c, -s], [s, c]]
        poses[k, :2, 3] = (2 * scale * s, 2 * scale * (1 - c))
    return stamps, poses


def _folder(root: Path, sequences: tuple[str, ...] = ("seq1",), odometry: bool = True) -> Path:
    rig = default_rig()
    writer = FolderWriter(root, rig)
    for seq in sequences:
        for i in range(3):
            for cam in rig.names[:2]:
                writer.write(seq, cam, T0_NS + i * 50_000_000, np.full((48, 64), 100 + i, np.uint8))
        if odometry:
            write_tum(root / seq / "odometry.txt", *_path(11))
    return root


def test_folder_reads_odometry_txt_lazily(tmp_path: Path) -> None:
    ds = open_folder(_folder(tmp_path / "data", ("seq1", "seq2")))
    seq = ds.sequence("seq1")
    assert "_odometry" not in seq.__dict__  # nothing read at open
    odo = seq.odometry()
    assert odo is not None and len(odo) == 11 and seq.odometry() is odo
    stamps, poses = _path(11)
    np.testing.assert_array_equal(odo.stamps_ns, stamps)
    np.testing.assert_allclose(odo.poses, poses, atol=1e-6)
    assert read_odometry(seq) is odo
    assert len(read_odometry(tmp_path / "data" / "seq2")) == 11  # a sequence folder
    bare = open_folder(_folder(tmp_path / "bare", odometry=False))
    assert bare.sequence("seq1").odometry() is None
    with pytest.raises(SourceError, match="has no odometry"):
        read_odometry(bare.sequence("seq1"))


def test_a_tum_file_given_for_any_source(tmp_path: Path) -> None:
    root = _folder(tmp_path / "data", ("seq1", "seq2"), odometry=False)
    elsewhere = tmp_path / "seq2" / "wheels.txt"
    elsewhere.parent.mkdir()
    write_tum(elsewhere, *_path(5))
    ds = SourceConfig(odometry=elsewhere).open(root)  # the parent folder names the sequence
    odo = ds.sequence("seq2").odometry()
    assert odo is not None and len(odo) == 5 and odo.origin == str(elsewhere)
    assert ds.sequence("seq1").odometry() is None
    loose = tmp_path / "wheels.txt"
    write_tum(loose, *_path(5))
    with pytest.raises(SourceError, match="folder named after its sequence"):
        SourceConfig(odometry=loose).open(root)
    single = SourceConfig(odometry=loose).open(root / "seq1")
    assert len(single.sequence("seq1").odometry() or ()) == 5
    with pytest.raises(SourceError, match="does not exist"):
        SourceConfig(odometry=tmp_path / "missing.txt").open(root / "seq1")
    with pytest.raises(SourceError, match="not a bag"):
        SourceConfig(odometry_topic="/odom").open(root)


def test_euroc_odometry(tmp_path: Path) -> None:
    cam = tmp_path / "MH01" / "mav0" / "cam0"
    (cam / "data").mkdir(parents=True)
    (cam / "data.csv").write_text(f"#timestamp [ns],filename\n{T0_NS},{T0_NS}.png\n")
    (cam / "sensor.yaml").write_text("T_BS:\n  data: [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]\nresolution: [64, 48]\n"
                                     "intrinsics: [50, 50, 32, 24]\ndistortion_coefficients: [0, 0, 0, 0]\n")
    write_tum(tmp_path / "MH01" / "odometry.txt", *_path(4))
    odo = open_dataset(tmp_path / "MH01").sequence("MH01").odometry()
    assert odo is not None and len(odo) == 4


def _bag(root: Path, storage: str, odometry: dict[str, list[tuple[int, np.ndarray]]]) -> Path:
    path = root / ("run.bag" if storage == "ros1" else f"run_{storage}")
    return write_bag(path, storage, [CamSpec("cam0"), CamSpec("cam1")], n_frames=4, odometry=odometry)


@pytest.mark.parametrize("storage", STORAGES)
def test_bag_odometry_topic_is_found_and_read(tmp_path: Path, storage: str) -> None:
    stamps, poses = _path(21)
    path = _bag(tmp_path, storage, {"/wheel/odom": list(zip(stamps.tolist(), poses, strict=True))})
    seq = open_dataset(path).sequence("run" if storage == "ros1" else path.name)
    odo = seq.odometry()
    assert odo is not None and odo.origin == f"{path}:/wheel/odom"
    np.testing.assert_array_equal(odo.stamps_ns, stamps)  # header stamps, not the receive time
    np.testing.assert_allclose(odo.poses, poses, atol=1e-9)
    assert odo.rate_hz == pytest.approx(100.0)
    np.testing.assert_allclose(read_odometry(path).poses, poses, atol=1e-9)


@pytest.mark.parametrize("storage", STORAGES)
def test_bag_with_several_or_no_odometry_topics(tmp_path: Path, storage: str) -> None:
    a, b = _path(6), _path(6, scale=2.0)
    path = _bag(tmp_path, storage, {"/odom": list(zip(a[0].tolist(), a[1], strict=True)),
                                    "/odom_raw": list(zip(b[0].tolist(), b[1], strict=True))})
    name = "run" if storage == "ros1" else path.name
    with pytest.raises(SourceError, match="several nav_msgs/Odometry topics"):
        open_dataset(path).sequence(name).odometry()
    chosen = SourceConfig(odometry_topic="/odom_raw").open(path).sequence(name).odometry()
    assert chosen is not None
    np.testing.assert_allclose(chosen.poses, b[1], atol=1e-9)
    with pytest.raises(SourceError, match="not in the bag"):
        SourceConfig(odometry_topic="/nope").open(path)
    with pytest.raises(SourceError, match="not a nav_msgs/msg/Odometry"):
        SourceConfig(odometry_topic="/cam0/image_raw").open(path)
    plain = write_bag(tmp_path / ("plain.bag" if storage == "ros1" else f"plain_{storage}"), storage,
                      [CamSpec("cam0")], n_frames=3)
    assert next(iter(open_dataset(plain).sequences.values())).odometry() is None


def test_inspect_reports_odometry_and_its_drift(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root = _folder(tmp_path / "data", odometry=False)
    stamps, gt = _path(101)
    write_tum(root / "seq1" / "groundtruth_body.txt", stamps, gt)
    write_tum(root / "seq1" / "odometry.txt", *_path(101, scale=1.02))
    lines = describe(open_folder(root))
    odo_line = next(line for line in lines if "odometry:" in line)
    assert "101 poses, 100.0 Hz, 1.00 s" in odo_line and "odometry.txt" in odo_line
    drift_line = next(line for line in lines if "odometry drift" in line)
    end = float(np.linalg.norm(gt[-1, :3, 3] - gt[0, :3, 3]))
    assert f"final position error {0.02 * end:.3f} m" in drift_line
    assert "length ratio 1.0200" in drift_line and "ATE" in drift_line
    assert main(["inspect", str(root), "--sheet", "none"]) == 0
    assert "odometry drift vs groundtruth_body.txt" in capsys.readouterr().out
    bag = _bag(tmp_path, "mcap", {"/odom": list(zip(stamps.tolist(), gt, strict=True))})
    assert main(["inspect", str(bag), "--sheet", "none"]) == 0
    assert f"odometry: {bag}:/odom, 101 poses" in capsys.readouterr().out
