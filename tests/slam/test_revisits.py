"""Loop closures at the odometry's revisits (slam.revisits): candidates, two-view yaw, the check against odometry."""

from __future__ import annotations

import numpy as np
import pytest

from mucaslam.core.rig import default_rig
from mucaslam.slam.revisits import AGREE_DEG, candidates, find_revisits
from odometry_sim import yaw_pose

RATE_NS = 50_000_000


def excursion(n: int, back_at: int, yaw_back: float) -> np.ndarray:
    """Body poses: at the origin at frame 0, 3 m away in between, back near the origin from ``back_at`` on."""
    poses = [yaw_pose(0.0, 3.0, 0.0) for _ in range(n)]
    poses[0] = yaw_pose(0.0)
    for k in range(back_at, n):
        poses[k] = yaw_pose(yaw_back, 0.25, 0.1)
    return np.array(poses)


def test_candidates_need_a_place_seen_at_least_10_s_before() -> None:
    stamps = np.arange(400, dtype=np.int64) * RATE_NS
    back = candidates(stamps, excursion(400, 300, 0.0))  # back after 15 s: one candidate per second
    assert back and all(i == 0 and j >= 300 for i, j in back)
    assert [j for _, j in back] == list(range(300, 400, 20))
    assert candidates(stamps[:199], excursion(199, 150, 0.0)) == []  # back after 7.5 s, gone by 10 s: no revisit


def test_two_views_give_the_true_yaw_not_odometrys() -> None:
    pytest.importorskip("skimage", reason="scikit-image (synth extra) provides the room's textures")
    from slam_scene import render, textures

    rig, tex = default_rig(), textures()
    true_yaw = np.radians(4.0)
    gt = excursion(301, 300, true_yaw)
    odom = gt.copy()
    odom[300] = yaw_pose(true_yaw + np.radians(3.0), 0.25, 0.1)  # odometry's heading has drifted 3 deg
    frames = {(k, c.name): render(gt[k] @ c.pose, c.K, tex) for k in (0, 300) for c in rig.cameras}
    stamps = np.arange(301, dtype=np.int64) * RATE_NS
    (revisit,) = find_revisits(stamps, odom, rig.cameras, lambda k, cam: frames.get((k, cam)))
    assert (revisit.first, revisit.second) == (0, 300) and revisit.views >= 2
    assert abs(np.degrees(revisit.yaw_rad) - 4.0) < 0.5, np.degrees(revisit.yaw_rad)
    # odometry 90 deg off: every two-view yaw disagrees by more than AGREE_DEG, so no revisit
    odom[300] = yaw_pose(true_yaw + np.radians(90.0), 0.25, 0.1)
    assert AGREE_DEG < 90 and find_revisits(stamps, odom, rig.cameras, lambda k, cam: frames.get((k, cam))) == []
