"""The shared node base without any ROS: a recording subclass stands in for the rospy / rclpy plumbing."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Sequence
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from mucaslam.ros.base import LiveNode, shutdown_watchdog
from mucaslam.ros.config import resolve
from mucaslam.ros.stats import DiagStatus
from ros_support import standin_selector

CAMS = ("cam0", "cam1", "cam2")
TOPICS = [f"/{c}/image_raw" for c in CAMS]


class RecordingNode(LiveNode):
    ros = "test"

    def __init__(self, params: dict[str, Any]) -> None:
        cfg = resolve({"image_topics": TOPICS, **params}, {})
        super().__init__(cfg, standin_selector(cfg.policy, CAMS))
        self.images: list[tuple[int, str]] = []
        self.infos: dict[str, Any] = {}
        self.selections: list[dict[str, Any]] = []
        self.statuses: list[Sequence[DiagStatus]] = []

    def publish_image(self, rank: int, msg: Any) -> None:
        self.images.append((rank, msg.header.frame_id))

    def publish_info(self, rank: int, info: Any, image: Any) -> None:
        pass

    def publish_selection(self, text: str) -> None:
        self.selections.append(json.loads(text))

    def publish_statuses(self, statuses: Sequence[DiagStatus]) -> None:
        self.statuses.append(statuses)

    def raw_image(self, msg: Any, img: Any) -> Any:
        return msg


def image(cam: str, contrast: float, width: int = 64, height: int = 48, **broken: Any) -> SimpleNamespace:
    rng = np.random.default_rng(0)
    px = np.clip(110 + contrast * (rng.random((height, width)) * 255 - 128), 0, 255).astype(np.uint8)
    fields = dict(width=width, height=height, encoding="mono8", step=width, is_bigendian=0, data=px.tobytes(),
                  header=SimpleNamespace(frame_id=cam))
    fields.update(broken)
    return SimpleNamespace(**fields)


def feed(node: RecordingNode, k: int, contrast: dict[str, float], **per_camera: dict[str, Any]) -> None:
    for cam in CAMS:
        msg = image(cam, contrast.get(cam, 0.2), **per_camera.get(cam, {}))
        node.on_image(cam, msg, 1_000_000_000 + k * 50_000_000)


def run(node: RecordingNode, n_sets: int, wait_s: float = 5.0) -> None:
    node.start()
    deadline = time.monotonic() + wait_s
    while len(node.selections) < n_sets and time.monotonic() < deadline:
        time.sleep(0.01)
    node.stop()


def test_the_policy_camera_then_warm_standby_go_out_in_rank_order(capfd: pytest.CaptureFixture[str]) -> None:
    node = RecordingNode({"standby": 1, "standby_hold": 20})
    assert node.cfg.n_outputs == 2
    for k in range(6):
        feed(node, k, {"cam0": 0.9 if k < 3 else 0.1, "cam1": 0.5, "cam2": 0.9 if k >= 3 else 0.1})
    run(node, 5)
    sel = node.selections
    assert [s["chosen"] for s in sel[:5]] == [["cam0"]] * 3 + [["cam2"]] * 2
    assert [s["standby"] for s in sel[:5]] == [["cam1"]] * 5  # held, although cam0 outscores it from set 3 on
    assert [s["published"] for s in sel[:2]] == [["cam0", "cam1"]] * 2
    assert node.images[:4] == [(0, "cam0"), (1, "cam1"), (0, "cam0"), (1, "cam1")]
    err = capfd.readouterr().err
    assert "mucaslam test: subscribed to 3 cameras: cam0 <- /cam0/image_raw" in err
    assert "first set out: ['cam0', 'cam1', 'cam2'] present, chose ['cam0']" in err
    assert "stopped: " in err and "never published" not in err


def test_bad_and_resized_images_are_counted_on_arrival_and_silent_topics_named(
        capfd: pytest.CaptureFixture[str]) -> None:
    node = RecordingNode({"image_topics": [*TOPICS, "/cam3/image_raw"], "cameras": [*CAMS, "cam3"]})
    feed(node, 0, {})
    feed(node, 1, {}, cam1={"step": 10})
    feed(node, 2, {}, cam1={"encoding": "weird16"})
    feed(node, 3, {}, cam2={"width": 32, "height": 24, "step": 32, "data": bytes(32 * 24)})
    feed(node, 4, {}, cam1={"data": b"\0" * 100})
    feed(node, 5, {})
    run(node, 4)
    snap = node.stats.snapshot(time.monotonic_ns())
    cams = snap["cameras"]
    assert cams["cam1"]["bad_messages"] == 3 and cams["cam1"]["messages"] == 6  # arrived, counted, left out
    assert cams["cam2"]["resized"] == 2 and cams["cam2"]["bad_messages"] == 0  # to 32x24 and back
    assert all("cam1" not in s["chosen"] and s["frame_stamps_ns"]["cam1"] is None for s in node.selections[1:3])
    err = capfd.readouterr().err
    assert "/cam1/image_raw: step 10 is smaller than a row" in err  # once per camera, then only counted
    assert err.count("counted as bad_messages") == 1
    assert "never published: /cam3/image_raw" in err


class _Tracking:
    """Stands in for the fusion bridge: the camera whose SLAM gave the latest pose."""

    def __init__(self, camera: str | None) -> None:
        self.camera = camera
        self.sets: list[tuple[int, str]] = []

    def tracking_camera(self) -> str | None:
        return self.camera

    def on_frame_set(self, stamp_ns: int, camera: str) -> None:
        self.sets.append((stamp_ns, camera))

    def flush(self) -> None:
        pass


def test_sticky_keeps_the_tracking_camera_in_the_lead_while_it_has_a_frame() -> None:
    node = RecordingNode({"sticky": True, "standby": 1, "slam_pose_topic": "/orb_slam/pose"})
    tracking = _Tracking("cam2")
    node.fusion = tracking  # type: ignore[assignment]
    feed(node, 0, {"cam0": 0.9, "cam1": 0.5, "cam2": 0.1})
    feed(node, 1, {"cam0": 0.9, "cam1": 0.5}, cam2={"step": 1})  # cam2's frame is unusable: the policy's order
    feed(node, 2, {"cam0": 0.9, "cam1": 0.5, "cam2": 0.1})
    run(node, 3)
    sel = node.selections
    assert [s["chosen"] for s in sel] == [["cam0"]] * 3  # the policy itself is unchanged
    assert [s["published"] for s in sel] == [["cam2", "cam0"], ["cam0", "cam1"], ["cam2", "cam0"]]
    assert [cam for _, cam in tracking.sets] == ["cam2", "cam0", "cam2"]  # the fusion follows the lead camera


def test_a_shutdown_that_hangs_prints_the_stacks_and_exits_1(capfd: pytest.CaptureFixture[str]) -> None:
    exits: list[int] = []
    hung = threading.Event()
    with shutdown_watchdog("mucaslam test", timeout_s=0.2,
                           exit_process=lambda code: (exits.append(code), hung.set())):
        assert hung.wait(5)  # the stuck shutdown step: the watchdog fires while the block still runs
    assert exits == [1]
    err = capfd.readouterr().err
    assert "mucaslam test: shutdown still running after 0.2 s" in err and "exiting with 1" in err
    assert "test_a_shutdown_that_hangs" in err  # this thread's stack, from faulthandler


def test_a_shutdown_that_finishes_in_time_exits_normally() -> None:
    exits: list[int] = []
    with shutdown_watchdog("mucaslam test", timeout_s=0.2, exit_process=exits.append):
        pass
    time.sleep(0.4)  # past the timeout: the cancelled watchdog never fires
    assert exits == []


def test_a_node_process_whose_shutdown_hangs_exits_1_with_the_stacks() -> None:
    import subprocess
    import sys

    code = ("import time; from mucaslam.ros.base import shutdown_watchdog\n"
            "with shutdown_watchdog('mucaslam test', timeout_s=0.3):\n"
            "    time.sleep(30)  # the stuck step\n")
    start = time.monotonic()
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 1 and time.monotonic() - start < 20
    assert "mucaslam test: shutdown still running after 0.3 s" in done.stderr
    assert 'File "<string>", line 3' in done.stderr  # the main thread's stack: where it hung
