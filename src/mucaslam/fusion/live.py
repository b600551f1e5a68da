"""Live odometry + SLAM fusion, ROS-free: the node hands in messages, this releases fused body poses.

Inputs, each with its stamp: wheel odometry ``T_odom_body`` (``nav_msgs/Odometry``), the frame sets the
node publishes (the chosen camera's image stamp and name) and, optionally, the pose an external ORB-SLAM
node computed for that image (``T_map_cam``, ``geometry_msgs/PoseStamped``). A frame set is released in
order once odometry reaches its stamp and either its SLAM pose has arrived or ``slam_wait_ms`` has passed
(the SLAM lost track, or there is none); the release adds it to the iSAM2 graph of
:class:`mucaslam.fusion.core.IncrementalFusion` (the same factors as the offline fusion) and returns the
fused pose.

The external SLAM does not say which map a pose is in, so a segment is a run of SLAM poses: a gap of more
than ``gap_frames`` frame sets without one starts a new segment (a new map after a reset is never joined
to the old one); within a segment a camera switch is mapped through each pose's own ``T_body_cam``, and
the scale check and robust loss of the fusion catch a relocalisation that went wrong.
"""

from __future__ import annotations

import bisect
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.config import opt
from mucaslam.fusion.core import IncrementalFusion, Observation
from mucaslam.fusion.graph import FusionConfig


@dataclass(frozen=True)
class FusionNodeConfig:
    """Odometry fusion of the live node (off while ``odometry_topic`` is unset)."""

    odometry_topic: str | None = opt(None, "nav_msgs/Odometry topic of the wheel odometry: turns the fusion on")
    slam_pose_topic: str | None = opt(
        None, "geometry_msgs/PoseStamped camera pose (T_map_cam) of the ORB-SLAM node fed by this node"
    )
    rig: str | None = opt(None, "rig.yaml with the cameras' T_body_cam (default: the paper's rig)")
    fused_topic: str = opt("mucaslam/odometry_fused", "nav_msgs/Odometry of the fused body pose")
    odom_frame: str = opt("odom", "frame of the fused pose (and the TF parent)")
    base_frame: str = opt("base_link", "body frame (the TF child)")
    publish_tf: bool = opt(True, "also broadcast TF odom_frame -> base_frame")
    slam_wait_ms: float = opt(300.0, "how long a frame set waits for its SLAM pose before odometry bridges it")
    slam_gap_frames: int = opt(10, "frame sets without a SLAM pose after which the next pose starts a new segment")
    # the robot's own odometry noise: the defaults follow synth's drift model; a drifting base needs larger ones
    odom_trans_per_m: float = opt(FusionConfig.odom_trans_per_m, "odometry translation sigma per metre driven")
    odom_rot_per_rad: float = opt(FusionConfig.odom_rot_per_rad, "odometry rotation sigma per radian turned")
    odom_rot_per_m: float = opt(FusionConfig.odom_rot_per_m, "odometry heading sigma (rad) per metre driven")
    odom_turn_correlation_steps: int = opt(FusionConfig.odom_turn_correlation_steps, "steps over which odometry's "
                                           "per-radian error is correlated (docs/fusion.md)")
    # and the SLAM's: the default is what monocular ORB-SLAM3 measured on synth's route renders (docs/fusion.md)
    slam_rot_rad: float = opt(FusionConfig.slam_rot_rad, "SLAM relative rotation sigma per frame set (rad)")
    live_gate: bool = opt(FusionConfig.live_gate, "admit the SLAM's factors one window at a time, only where they "
                                                  "agree with odometry (docs/fusion.md, the live gate)")


@dataclass(frozen=True)
class FusedPose:
    stamp_ns: int
    pose: NDArray[np.float64]
    source: str  # "both" (this frame set had a SLAM pose) or "odometry"


class LiveFusion:
    """Buffers odometry, frame sets and SLAM poses; releases fused poses in stamp order."""

    def __init__(
        self,
        T_body_cam: Mapping[str, NDArray[np.float64]],
        config: FusionNodeConfig | None = None,
        fusion: FusionConfig | None = None,
        max_odometry: int = 4000,
        stamp_tolerance_ns: int = 1_000_000,
    ) -> None:
        self.config = config or FusionNodeConfig()
        if fusion is None:
            cfg = self.config
            fusion = FusionConfig(odom_trans_per_m=cfg.odom_trans_per_m, odom_rot_per_rad=cfg.odom_rot_per_rad,
                                  odom_rot_per_m=cfg.odom_rot_per_m,
                                  odom_turn_correlation_steps=cfg.odom_turn_correlation_steps,
                                  slam_rot_rad=cfg.slam_rot_rad, live_gate=cfg.live_gate)
        self.fusion = IncrementalFusion(T_body_cam, fusion)
        self.odom_stamps: deque[int] = deque(maxlen=max_odometry)
        self.odom_poses: deque[NDArray[np.float64]] = deque(maxlen=max_odometry)
        self.pending: list[tuple[int, str, int]] = []  # (image stamp, camera, arrival)
        self.slam: dict[int, NDArray[np.float64]] = {}
        self.tolerance = stamp_tolerance_ns
        self.segment = 0
        self.without_slam = 0
        self.last_released: int | None = None
        self.dropped = 0

    def add_odometry(self, stamp_ns: int, pose: NDArray[np.float64]) -> None:
        if self.odom_stamps and stamp_ns <= self.odom_stamps[-1]:
            self.dropped += 1  # out of order or repeated: the interpolation needs increasing stamps
            return
        self.odom_stamps.append(int(stamp_ns))
        self.odom_poses.append(np.asarray(pose, dtype=np.float64))

    def add_frame_set(self, stamp_ns: int, camera: str, now_ns: int) -> None:
        if self.last_released is not None and stamp_ns <= self.last_released:
            self.dropped += 1
            return
        bisect.insort(self.pending, (int(stamp_ns), camera, int(now_ns)))

    def add_slam_pose(self, stamp_ns: int, pose_wc: NDArray[np.float64]) -> None:
        self.slam[int(stamp_ns)] = np.asarray(pose_wc, dtype=np.float64).reshape(4, 4)

    def _slam_at(self, stamp_ns: int) -> NDArray[np.float64] | None:
        for t in (stamp_ns, *(s for s in self.slam if abs(s - stamp_ns) <= self.tolerance)):
            if t in self.slam:
                return self.slam.pop(t)
        return None

    def poll(self, now_ns: int) -> list[FusedPose]:
        """Fused poses of the frame sets that are ready now, oldest first."""
        out: list[FusedPose] = []
        wait_ns = round(self.config.slam_wait_ms * 1e6)
        while self.pending and self.odom_stamps:
            stamp, camera, arrival = self.pending[0]
            if stamp > self.odom_stamps[-1]:
                break  # odometry has not reached it yet
            has_slam = any(abs(s - stamp) <= self.tolerance for s in self.slam)
            if not has_slam and self.config.slam_pose_topic is not None and now_ns - arrival < wait_ns:
                break
            self.pending.pop(0)
            if stamp < self.odom_stamps[0]:
                self.dropped += 1
                continue
            out.append(self._release(stamp, camera))
        return out

    def _odometry_at(self, stamp: int) -> NDArray[np.float64]:
        from mucaslam.core.odometry import Odometry

        if len(self.odom_stamps) == 1:  # the first sample: hold it
            return self.odom_poses[0]
        odometry = Odometry(np.asarray(self.odom_stamps, dtype=np.int64), np.asarray(self.odom_poses))
        return np.asarray(odometry.at(stamp)[0], dtype=np.float64)

    def _release(self, stamp: int, camera: str) -> FusedPose:
        odom = self._odometry_at(stamp)
        pose_wc = self._slam_at(stamp)
        observations = []
        if pose_wc is not None:
            if self.without_slam > self.config.slam_gap_frames:
                self.fusion.end_segment(f"live:{self.segment}")  # the live gate judges its last window
                self.segment += 1
            self.without_slam = 0
            observations.append(Observation(f"live:{self.segment}", camera, pose_wc))
        else:
            self.without_slam += 1
        for old in [s for s in self.slam if s < stamp - self.tolerance]:
            del self.slam[old]  # poses of frame sets already released
        fused = self.fusion.step(stamp, odom, observations)
        self.last_released = stamp
        return FusedPose(stamp, fused, "both" if observations else "odometry")
