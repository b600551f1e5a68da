"""Why a stream never initialised: too short, too little texture, too little motion, guessed intrinsics."""

from __future__ import annotations

import numpy as np
import pytest

from mucaslam.slam.diagnose import InitReason, explain_initialisation
from mucaslam.slam.evaluation import StreamRow
from mucaslam.slam.worker import NOT_FED, FrameResult

pytest.importorskip("cv2", reason="opencv counts the keypoints")


def rows(n: int, state: str = "NOT_INITIALIZED", camera: str = "cam0") -> list[StreamRow]:
    pose = tuple(np.eye(4).ravel()) if state == "OK" else None
    return [StreamRow(camera, FrameResult(i, 10**18 + i * 50_000_000, camera, state, 0, pose, 10.0)) for i in range(n)]


def textured(k: int) -> np.ndarray:
    """A checkerboard of 8 px squares with random grey levels: hundreds of strong corners."""
    rng = np.random.default_rng(k)
    return np.kron(rng.integers(0, 256, (60, 80)), np.ones((8, 8))).astype(np.uint8)


def blank(k: int) -> np.ndarray:
    return np.full((480, 640), 128, np.uint8)


def driving(n: int, speed_m: float) -> np.ndarray:
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, 0, 3] = speed_m * np.arange(n)
    return poses


T = {"cam0": np.eye(4)}


def test_a_short_stream_is_too_short() -> None:
    init = explain_initialisation(rows(8), textured, body_poses=driving(8, 0.05), T_body_cam=T)
    assert not init.initialised and init.reasons == (InitReason.TOO_SHORT,)
    assert init.fed_frames == 8 and "too short" in init.describe()


def test_blank_views_are_too_little_texture_and_a_standing_robot_too_little_motion() -> None:
    init = explain_initialisation(rows(60), blank, body_poses=driving(60, 0.0), T_body_cam=T)
    assert init.reasons == (InitReason.TOO_LITTLE_TEXTURE, InitReason.TOO_LITTLE_MOTION)
    assert init.median_keypoints == 0 and init.camera_path_m == 0.0
    text = init.describe()
    assert "too little texture" in text and "too little motion" in text and "60 fed frames (3.0 s)" in text


def test_guessed_intrinsics_are_named_and_an_unclear_case_says_so() -> None:
    guessed = explain_initialisation(rows(60), textured, guessed=("cam0",), body_poses=driving(60, 0.05),
                                     T_body_cam=T)
    assert guessed.reasons == (InitReason.GUESSED_INTRINSICS,)
    unclear = explain_initialisation(rows(60), textured)  # no odometry or ground truth: motion unknown
    assert unclear.reasons == (InitReason.UNEXPLAINED,) and unclear.camera_path_m is None
    assert unclear.median_keypoints is not None and unclear.median_keypoints >= 100
    assert "no odometry or ground truth" in unclear.describe()


def test_frames_not_fed_do_not_count_and_a_tracking_stream_has_no_reasons() -> None:
    stream = rows(30)
    stream[5:] = [StreamRow("", FrameResult(i, 10**18 + i * 50_000_000, "cam0", NOT_FED, 0, None, 0.0))
                  for i in range(5, 30)]
    assert explain_initialisation(stream, textured).fed_frames == 5
    ok = explain_initialisation(rows(30, "OK"), textured)
    assert ok.initialised and ok.reasons == () and ok.describe().startswith("initialised")


def test_exactly_the_initialisers_minimum_is_too_little_texture(monkeypatch: pytest.MonkeyPatch) -> None:
    from mucaslam.slam import diagnose

    # ORB-SLAM3's monocular initialiser wants MORE than 100 keypoints: 100 is not enough, 101 is
    monkeypatch.setattr(diagnose, "count_keypoints", lambda image, options: diagnose.MIN_KEYPOINTS)
    at = explain_initialisation(rows(60), textured, body_poses=driving(60, 0.05), T_body_cam=T)
    assert at.reasons == (InitReason.TOO_LITTLE_TEXTURE,) and "at most 100" in at.describe()
    monkeypatch.setattr(diagnose, "count_keypoints", lambda image, options: diagnose.MIN_KEYPOINTS + 1)
    above = explain_initialisation(rows(60), textured, body_poses=driving(60, 0.05), T_body_cam=T)
    assert above.reasons == (InitReason.UNEXPLAINED,)
