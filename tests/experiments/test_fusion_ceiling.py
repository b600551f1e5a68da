"""experiments/fusion_ceiling.py: ground truth in place of SLAM poses, one map per camera, refined keyframes."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import numpy as np

from mucaslam.core.poses import write_tum
from mucaslam.fusion import Observation, Revisit
from mucaslam.slam.evaluation import StreamRow
from mucaslam.slam.keyframes import snapshot_path
from mucaslam.slam.worker import FrameResult
from odometry_sim import yaw_pose

STAMPS = np.arange(6, dtype=np.int64) * 50_000_000 + 1_700_000_000_000_000_000


def test_ground_truth_replaces_the_poses_and_can_merge_a_cameras_maps(script: Callable[[str], ModuleType]) -> None:
    ceiling = script("fusion_ceiling")
    obs = [[Observation("stream/cam0:0", "cam0", np.eye(4), 50)], [],
           [Observation("stream/cam0:1", "cam0", np.eye(4), 50)]]
    gt = {"cam0": np.stack([yaw_pose(0.1 * k, k, 0.0) for k in range(3)])}
    as_run = ceiling.with_ground_truth(obs, gt, one_map_per_camera=False)
    merged = ceiling.with_ground_truth(obs, gt, one_map_per_camera=True)
    assert [o.segment for k in (0, 2) for o in as_run[k]] == ["stream/cam0:0", "stream/cam0:1"]
    assert [o.segment for k in (0, 2) for o in merged[k]] == ["cam0", "cam0"]
    assert np.allclose(merged[2][0].pose_wc, gt["cam0"][2]) and merged[1] == []


def test_true_revisits_take_the_ground_truth_yaw(script: Callable[[str], ModuleType]) -> None:
    ceiling = script("fusion_ceiling")
    gt = np.stack([yaw_pose(0.2 * k) for k in range(5)])
    (r,) = ceiling.true_revisits([Revisit(1, 4, 0.0, 3)], gt)
    assert (r.first, r.second, r.views) == (1, 4, 3) and np.isclose(r.yaw_rad, 0.6)


def test_keyframe_observations_use_the_last_map_file_of_each_segment(script: Callable[[str], ModuleType],
                                                                     tmp_path: Path) -> None:
    ceiling = script("fusion_ceiling")
    raw = tuple(np.eye(4).ravel())
    rows = [StreamRow("cam0", FrameResult(k, int(t), "cam0", "NOT_INITIALIZED" if k == 0 else "OK", 200,
                                          None if k == 0 else raw, 1.0)) for k, t in enumerate(STAMPS)]
    maps = tmp_path / "trajectories" / "cam0" / "maps"
    maps.mkdir(parents=True)
    # an earlier, superseded file of the same map, then the last one: keyframes at frames 0 (the initialisation's
    # reference, not a tracked row), 1, 3 and 5
    write_tum(snapshot_path(maps, 4, 1), STAMPS[[0, 1, 3]], np.stack([yaw_pose(9.0)] * 3))
    write_tum(snapshot_path(maps, 6, 1), STAMPS[[0, 1, 3, 5]], np.stack([yaw_pose(0.1 * k) for k in range(4)]))
    observations, pairs = ceiling.keyframe_observations(tmp_path, {"stream": rows}, STAMPS)
    assert [k for k, obs in enumerate(observations) if obs] == [1, 3, 5]
    assert np.allclose(observations[3][0].pose_wc, yaw_pose(0.2))
    assert pairs == [("cam0", 1, 3), ("cam0", 3, 5)]
