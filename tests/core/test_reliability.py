"""Values read from TUM files and rigs: every bad one is a one-line error naming the file, line/field and value."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mucaslam.core.errors import RigError, SourceError
from mucaslam.core.odometry import Odometry, read_odometry_file
from mucaslam.core.poses import read_tum
from mucaslam.core.rig import default_rig, load_rig, save_rig

GOOD = "1700000000.0 0 0 0 0 0 0 1\n1700000000.1 0.1 0 0 0 0 0 1\n1700000000.2 0.2 0 0 0 0 0 1\n"


@pytest.mark.parametrize(("line", "field", "value"), [
    ("nan 0.3 0 0 0 0 0 1", "t", "nan"),
    ("inf 0.3 0 0 0 0 0 1", "t", "inf"),
    ("1700000000.3 nan 0 0 0 0 0 1", "x", "nan"),
    ("1700000000.3 0.3 0 -inf 0 0 0 1", "z", "-inf"),
    ("1700000000.3 0.3 0 0 0 0 0 NaN", "qw", "NaN"),
])
def test_a_non_finite_tum_value_names_file_line_field_and_value(tmp_path: Path, line: str, field: str,
                                                                 value: str) -> None:
    path = tmp_path / "odometry.txt"
    path.write_text(GOOD + line + "\n")
    with pytest.raises(SourceError) as err:
        read_odometry_file(path)
    text = str(err.value)
    assert f"{path}:4" in text and f"{field} is {value!r}" in text and "\n" not in text


def test_a_tum_file_that_is_not_utf8_names_file_and_line(tmp_path: Path) -> None:
    path = tmp_path / "odometry.txt"
    path.write_bytes(GOOD.encode() + b"1700000000.3 \xff\xfe 0 0 0 0 0 1\n")
    with pytest.raises(SourceError, match=r"odometry.txt:4: not UTF-8"):
        read_tum(path)


def test_odometry_poses_must_be_finite_whatever_the_source() -> None:
    poses = np.stack([np.eye(4)] * 3)
    poses[1, 0, 3] = np.nan
    with pytest.raises(SourceError, match=r"bag.db3:/odom\): pose 1 at 2 ns is not finite \(1 of 3"):
        Odometry(np.array([1, 2, 3]), poses, origin="bag.db3:/odom")


def test_inspect_names_the_nan_in_the_odometry(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    from mucaslam.cli.main import main
    from mucaslam.sources.folder import FolderWriter

    writer = FolderWriter(tmp_path / "ds", default_rig(1, width=32, height=24))
    for k in range(3):
        writer.write("seq1", "cam0", 1_700_000_000 * 10**9 + k * 10**8, np.full((24, 32), 9 * k, np.uint8))
    (tmp_path / "ds" / "seq1" / "odometry.txt").write_text(GOOD.replace("0.1 0 0", "nan 0 0"))
    monkeypatch.chdir(tmp_path)  # inspect writes its contact sheet into the working folder
    main(["inspect", str(tmp_path / "ds")])
    out = capsys.readouterr().out
    assert "path nan" not in out and "odometry.txt:2: x is 'nan'" in out


def test_broken_yaml_rig_is_one_line_naming_line_and_column(tmp_path: Path) -> None:
    path = tmp_path / "rig.yaml"
    path.write_text("cameras:\n  - name: cam0\n    resolution: [640, 480\n    intrinsics: [1, 1, 1, 1]\n")
    with pytest.raises(RigError) as err:
        load_rig(path)
    text = str(err.value)
    assert "\n" not in text and str(path) in text and "line 4, column" in text


def test_a_rig_that_is_not_utf8_is_a_rig_error(tmp_path: Path) -> None:
    path = tmp_path / "rig.yaml"
    path.write_bytes(b"cameras:\n  - name: cam\xff\n")
    with pytest.raises(RigError, match="not UTF-8"):
        load_rig(path)


@pytest.mark.parametrize(("old", "new", "message"), [
    ("resolution:\n  - 32\n  - 24", "resolution:\n  - 0\n  - 24", "resolution \\[0, 24\\] must be positive"),
    ("intrinsics:\n  - ", "intrinsics:\n  - .nan #", "intrinsics fx = nan must be a finite number above 0"),
    ("    - 0.1\n", "    - .inf\n", "T_body_cam: holds inf"),
])
def test_rig_numbers_are_validated_naming_the_field(tmp_path: Path, old: str, new: str, message: str) -> None:
    path = save_rig(default_rig(1, width=32, height=24), tmp_path / "rig.yaml")
    text = path.read_text()
    assert old in text, text
    path.write_text(text.replace(old, new, 1))
    with pytest.raises(RigError, match=message):
        load_rig(path)


def test_euroc_calibration_and_stamps_that_are_not_valid_text_are_one_line(tmp_path: Path) -> None:
    from mucaslam.sources import open_dataset
    from source_files import write_euroc

    seq = tmp_path / "MH_01"
    write_euroc(seq)
    sensor = seq / "mav0" / "cam1" / "sensor.yaml"
    good = sensor.read_text()
    sensor.write_text("%YAML:1.0\n" + good.replace("resolution:", "resolution: [64, 48\nbad:", 1))
    with pytest.raises(RigError) as err:
        open_dataset(seq)
    assert "\n" not in str(err.value) and str(sensor) in str(err.value) and "line " in str(err.value)
    sensor.write_bytes(good.encode() + b"# \xff\n")
    with pytest.raises(RigError, match="cannot read EuRoC camera calibration"):
        open_dataset(seq)
    sensor.write_text(good)
    csv = seq / "mav0" / "cam0" / "data.csv"
    csv.write_bytes(csv.read_bytes() + b"\xff\xfe,x.png\n")
    with pytest.raises(SourceError, match=r"data.csv: not UTF-8 text"):
        open_dataset(seq).sequence("MH_01").timestamps("cam0")
