"""Rig files: rig.yaml, Kalibr camchain (IMU and T_cn_cnm1 chain), ORB-SLAM3 settings (both formats)."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from mucaslam.core.errors import RigError
from mucaslam.core.rig import default_rig, load_rig, save_kalibr, save_rig
from mucaslam.core.types import DistortionModel, Rig
from mucaslam.slam.settings import orbslam3_settings


def _radtan_rig() -> Rig:
    rig = default_rig()
    cams = [
        dataclasses.replace(c, distortion_model=DistortionModel.RADTAN, distortion=(-0.1 * i, 0.01, 0.001, -0.002))
        for i, c in enumerate(rig.cameras)
    ]
    return Rig(cameras=tuple(cams), name=rig.name)


def _assert_same(a: Rig, b: Rig, *, relative_to_cam0: bool = False) -> None:
    assert a.names == b.names
    ref_a = np.linalg.inv(a.cameras[0].pose) if relative_to_cam0 else np.eye(4)
    for ca, cb in zip(a.cameras, b.cameras, strict=True):
        assert (ca.width, ca.height) == (cb.width, cb.height)
        np.testing.assert_allclose([ca.fx, ca.fy, ca.cx, ca.cy], [cb.fx, cb.fy, cb.cx, cb.cy])
        assert ca.distortion_model == cb.distortion_model
        np.testing.assert_allclose(ca.distortion, cb.distortion)
        np.testing.assert_allclose(ref_a @ ca.pose, cb.pose, atol=1e-9)


def test_default_rig_is_the_papers() -> None:
    rig = default_rig()
    assert len(rig) == 6 and rig.names[0] == "cam0"
    cam = rig.camera("cam1")  # yaw 90: looks left, optical axis = body +y
    np.testing.assert_allclose(cam.pose[:3, 2], [0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(cam.pose[:3, 1], [0.0, 0.0, -1.0], atol=1e-12)  # image down = body down
    assert (cam.width, cam.height, cam.rate_hz) == (640, 480, 20.0)


def test_rig_yaml_round_trip(tmp_path: Path) -> None:
    rig = dataclasses.replace(_radtan_rig(), name="six")
    rig = Rig(cameras=(dataclasses.replace(rig.cameras[0], topic="/cam0/image_raw"), *rig.cameras[1:]), name="six")
    loaded = load_rig(save_rig(rig, tmp_path / "rig.yaml"))
    _assert_same(rig, loaded)
    assert loaded.name == "six" and loaded.cameras[0].topic == "/cam0/image_raw" and loaded.cameras[3].rate_hz == 20.0


def test_kalibr_round_trip_imu_and_chain(tmp_path: Path) -> None:
    rig = _radtan_rig()
    path = save_kalibr(rig, tmp_path / "camchain.yaml")
    _assert_same(rig, load_rig(path))  # via T_cam_imu: the body frame survives
    data = yaml.safe_load(path.read_text())
    assert sorted(data) == [f"cam{i}" for i in range(6)] and "T_cn_cnm1" in data["cam3"]
    for entry in data.values():  # a camchain from a camera-only calibration: only the chain
        del entry["T_cam_imu"]
    chain = tmp_path / "chain.yaml"
    chain.write_text(yaml.safe_dump(data))
    loaded = load_rig(chain)
    np.testing.assert_allclose(loaded.cameras[0].pose, np.eye(4))
    _assert_same(rig, loaded, relative_to_cam0=True)
    del data["cam2"]["T_cn_cnm1"]
    chain.write_text(yaml.safe_dump(data))
    with pytest.raises(RigError, match="cam2: needs T_cn_cnm1"):
        load_rig(chain)


def test_bad_rig_files(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("cameras:\n  - name: c\n    resolution: [10, 10]\n")
    with pytest.raises(RigError, match=r"cameras\[0\]: needs name, resolution"):
        load_rig(bad)
    base = "cameras: [{name: c, resolution: [4, 4], intrinsics: [1, 1, 2, 2], "
    bad.write_text(base + "T_body_cam: [[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}]")
    with pytest.raises(RigError, match="not a rigid transform"):
        load_rig(bad)
    bad.write_text(base + "distortion_model: fisheye, distortion: [1]}]")
    with pytest.raises(RigError, match=r"equidistant distortion needs \(4,\) coefficients, got 1"):
        load_rig(bad)
    with pytest.raises(RigError, match="cannot read rig file"):
        load_rig(tmp_path / "missing.yaml")


def _parse_opencv_yaml(text: str) -> dict[str, object]:
    assert text.startswith("%YAML:1.0\n")
    return dict(yaml.safe_load(text.split("\n", 1)[1]))


@pytest.mark.parametrize("new_format", [True, False])
def test_orbslam3_settings(new_format: bool) -> None:
    cam = dataclasses.replace(_radtan_rig().camera("cam2"), fx=500, fy=500.0, rate_hz=19.6)
    text = orbslam3_settings(cam, new_format=new_format)
    values = _parse_opencv_yaml(text)
    prefix = "Camera1" if new_format else "Camera"
    assert ('File.version: "1.0"' in text) is new_format
    assert values["Camera.type"] == "PinHole"
    assert re.search(rf"^{prefix}\.fx: 500\.0$", text, re.M)  # a real, never the integer 500
    for key in ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"):
        assert isinstance(values[f"{prefix}.{key}"], float), key
        assert re.search(rf"^{prefix}\.{key}: -?[0-9]+\.[0-9]", text, re.M) or "e" in str(values[f"{prefix}.{key}"])
    assert values["Camera.fps"] == 20 and re.search(r"^Camera\.fps: 20$", text, re.M)
    assert (values["Camera.width"], values["Camera.height"]) == (640, 480)
    for key in ("KeyFrameSize", "KeyFrameLineWidth", "GraphLineWidth", "PointSize", "CameraSize", "CameraLineWidth",
                "ViewpointX", "ViewpointY", "ViewpointZ", "ViewpointF"):
        assert isinstance(values[f"Viewer.{key}"], float), key
    for key in ("nFeatures", "nLevels", "iniThFAST", "minThFAST"):
        assert isinstance(values[f"ORBextractor.{key}"], int)
    assert isinstance(values["ORBextractor.scaleFactor"], float)


def test_orbslam3_fisheye_settings() -> None:
    cam = dataclasses.replace(default_rig().camera("cam0"), distortion_model=DistortionModel.EQUIDISTANT,
                              distortion=(0.1, 0.01, 0.0, 0.0))
    values = _parse_opencv_yaml(orbslam3_settings(cam, fps=30.4))
    assert values["Camera.type"] == "KannalaBrandt8" and values["Camera1.k4"] == 0.0 and values["Camera.fps"] == 30
