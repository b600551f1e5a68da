"""A short synthetic drive for the live fusion test (not a test module; the ROS part runs in a child process).

:func:`make_drive` gives the ground truth, a drifting wheel odometry at 40 Hz and the 20 Hz image stamps;
:func:`play` (a child process on the private master) publishes two camera topics, the odometry and, as the
external ORB-SLAM node would, the chosen camera's pose ``T_map_cam`` in a map with an unknown scale (with a
gap), and records what the selection node publishes: fused ``nav_msgs/Odometry``, TF, diagnostics.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from odometry_sim import OdometryNoise, simulate_odometry, yaw_pose

T0_NS = 1000 * 1_000_000_000
ODOM_PERIOD_NS = 25_000_000  # 40 Hz wheel odometry
FRAME_PERIOD_NS = 50_000_000  # 20 Hz cameras
FRAME_OFFSET_NS = 10_000_000  # images fall between odometry samples: the node interpolates
DURATION_S = 4.0
MAP_SCALE = 3.0  # the SLAM map is 3x the metric world, unknown to the node
SLAM_GAP = range(44, 52)  # frames without a SLAM pose (lost track for 0.4 s)
BAD_ODOMETRY = {30: "nan", 50: "zero quaternion"}  # odometry samples sent malformed (the node skips them)
DRIFT = OdometryNoise(wheel_scale=0.005, track_scale=-0.08, slip_per_rad=0.05, heading_drift_per_m=0.1,
                      trans_noise_m=0.0005)
CAMERAS = ("cam0", "cam1")


def body_pose(t: float) -> NDArray[np.float64]:
    """``T_odom_body`` at ``t`` s: 1 s straight at 0.8 m/s, a 90 degree turn on the spot in 1 s, then an arc."""
    v, turn = 0.8, np.pi / 2
    if t < 1.0:
        x, y, yaw = v * t, 0.0, 0.0
    elif t < 2.0:
        x, y, yaw = v, 0.0, turn * (t - 1.0)
    else:
        w, s = 0.4, t - 2.0  # arc: 0.8 m/s forward, 0.4 rad/s
        x = v + v / w * (np.sin(turn + w * s) - np.sin(turn))
        y = -v / w * (np.cos(turn + w * s) - np.cos(turn))
        yaw = turn + w * s
    return yaw_pose(yaw, x, y)


def map_frame() -> NDArray[np.float64]:
    """Where the SLAM map sits: rotated about x and offset (any frame the SLAM happened to start in)."""
    S, a = np.eye(4), 0.7
    S[:3, :3] = [[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]]
    S[:3, 3] = [5.0, -1.0, 2.0]
    return S


@dataclass(frozen=True)
class Drive:
    odom_stamps: NDArray[np.int64]
    odometry: NDArray[np.float64]  # (N, 4, 4) drifting T_odom_body at odom_stamps
    frame_stamps: NDArray[np.int64]
    truth: NDArray[np.float64]  # (M, 4, 4) true T_odom_body at frame_stamps


def make_drive(seed: int = 3) -> Drive:
    n_odom = int(DURATION_S * 1e9 / ODOM_PERIOD_NS) + 2  # odometry runs past the last image
    odom_stamps = T0_NS + np.arange(n_odom, dtype=np.int64) * ODOM_PERIOD_NS
    truth_at_odom = np.stack([body_pose((t - T0_NS) / 1e9) for t in odom_stamps])
    frame_stamps = T0_NS + FRAME_OFFSET_NS + np.arange(int(DURATION_S * 1e9 / FRAME_PERIOD_NS), dtype=np.int64) \
        * FRAME_PERIOD_NS
    truth = np.stack([body_pose((t - T0_NS) / 1e9) for t in frame_stamps])
    return Drive(odom_stamps, simulate_odometry(truth_at_odom, seed, DRIFT), frame_stamps, truth)


def slam_pose(truth: NDArray[np.float64], T_body_cam: NDArray[np.float64]) -> NDArray[np.float64]:
    """The camera pose an ORB-SLAM map would report: ``T_map_cam`` with the translation at the map's scale."""
    T = map_frame() @ truth @ T_body_cam
    T[:3, 3] *= MAP_SCALE
    return T


def _pose_msg(pose_msg, T: NDArray[np.float64], malformed: str | None = None) -> None:
    from mucaslam.core.poses import matrix_to_quat

    x, y, z = (float("nan"),) * 3 if malformed == "nan" else (float(v) for v in T[:3, 3])
    pose_msg.position.x, pose_msg.position.y, pose_msg.position.z = x, y, z
    o = pose_msg.orientation
    o.x, o.y, o.z, o.w = (0.0,) * 4 if malformed == "zero quaternion" else matrix_to_quat(T[:3, :3])


def _frame(rng: np.random.Generator, contrast: float, height: int = 48, width: int = 64) -> bytes:
    from ros_support import textured_frame

    return textured_frame(rng, contrast, height, width).tobytes()


def play(out: str, fused_topic: str = "/mucaslam/odometry_fused", slam_topic: str = "/orb_slam3/camera_pose") -> None:
    """Publish the drive in real time and write what came back to ``out`` (JSON)."""
    import rospy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import Image
    from std_msgs.msg import String
    from tf2_msgs.msg import TFMessage

    from mucaslam.core.rig import default_rig

    drive = make_drive()
    rig = {c.name: c.pose for c in default_rig().cameras}
    truth_by_stamp = {int(t): T for t, T in zip(drive.frame_stamps, drive.truth, strict=True)}
    gap_stamps = {int(drive.frame_stamps[k]) for k in SLAM_GAP}
    got: dict[str, list] = {"fused": [], "tf": [], "diagnostics": [], "selection": [], "slam_sent": []}

    rospy.init_node("fusion_drive", anonymous=True, disable_signals=True)
    pub_images = {c: rospy.Publisher(f"/{c}/image_raw", Image, queue_size=50) for c in CAMERAS}
    pub_odom = rospy.Publisher("/odom", Odometry, queue_size=100)
    pub_slam = rospy.Publisher(slam_topic, PoseStamped, queue_size=50)

    def on_selection(msg: String) -> None:  # the external SLAM: fed the chosen image, answers with its pose
        sel = json.loads(msg.data)
        got["selection"].append(sel)
        camera = sel["chosen"][0] if sel["chosen"] else None
        stamp = sel["frame_stamps_ns"].get(camera) if camera else None
        if stamp is None or stamp in gap_stamps or stamp not in truth_by_stamp:
            return
        out_msg = PoseStamped()
        out_msg.header.stamp = rospy.Time(stamp // 1_000_000_000, stamp % 1_000_000_000)
        out_msg.header.frame_id = "map"
        _pose_msg(out_msg.pose, slam_pose(truth_by_stamp[stamp], rig[camera]))
        pub_slam.publish(out_msg)
        got["slam_sent"].append(stamp)

    def on_fused(msg: Odometry) -> None:
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        got["fused"].append({"stamp_ns": msg.header.stamp.to_nsec(), "frame_id": msg.header.frame_id,
                             "child_frame_id": msg.child_frame_id, "xyz": [p.x, p.y, p.z],
                             "quat": [q.x, q.y, q.z, q.w]})

    def on_tf(msg: TFMessage) -> None:
        for t in msg.transforms:
            got["tf"].append({"stamp_ns": t.header.stamp.to_nsec(), "parent": t.header.frame_id,
                              "child": t.child_frame_id,
                              "xyz": [t.transform.translation.x, t.transform.translation.y,
                                      t.transform.translation.z]})

    def on_diagnostics(msg: DiagnosticArray) -> None:
        got["diagnostics"].append({s.name: {"level": int(s.level), "message": s.message,
                                            "values": {kv.key: kv.value for kv in s.values}} for s in msg.status})

    subs = [rospy.Subscriber(fused_topic, Odometry, on_fused, queue_size=500),
            rospy.Subscriber("/tf", TFMessage, on_tf, queue_size=500),
            rospy.Subscriber("/diagnostics", DiagnosticArray, on_diagnostics, queue_size=50),
            rospy.Subscriber("/mucaslam/selection", String, on_selection, queue_size=100)]
    waiting = [*pub_images.values(), pub_odom, pub_slam, *subs]
    deadline = time.monotonic() + 60
    while any(x.get_num_connections() == 0 for x in waiting) and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)

    rng = np.random.default_rng(0)
    frames = {int(t): k for k, t in enumerate(drive.frame_stamps)}
    start = time.monotonic()
    for j, stamp in enumerate(drive.odom_stamps):
        odom = Odometry()
        odom.header.stamp = rospy.Time(int(stamp) // 1_000_000_000, int(stamp) % 1_000_000_000)
        odom.header.frame_id, odom.child_frame_id = "odom", "base_link"
        _pose_msg(odom.pose.pose, drive.odometry[j], BAD_ODOMETRY.get(j))
        pub_odom.publish(odom)
        image_stamp = int(stamp) + FRAME_OFFSET_NS
        if image_stamp in frames:
            for cam, pub in pub_images.items():  # cam0 is textured, cam1 nearly flat: the node picks cam0
                img = Image(height=48, width=64, encoding="mono8", is_bigendian=0, step=64)
                img.header.stamp = rospy.Time(image_stamp // 1_000_000_000, image_stamp % 1_000_000_000)
                img.data = _frame(rng, 1.0 if cam == "cam0" else 0.05)
                pub.publish(img)
        time.sleep(max(0.0, start + (j + 1) * ODOM_PERIOD_NS / 1e9 - time.monotonic()))
    time.sleep(1.5)  # the last releases and one more diagnostics message
    for s in subs:
        s.unregister()
    Path(out).write_text(json.dumps(got))
