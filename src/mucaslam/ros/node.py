"""The live ROS 1 node: N camera topics in, the best camera's image + CameraInfo out (``mucaslam ros1``).

Run it as ``mucaslam ros1 --image-topics /cam0/image_raw ...``, with ``rosrun mucaslam mucaslam_node``
or from a launch file (``mucaslam.launch`` wires it in front of an ORB-SLAM monocular node). Parameters come
from the parameter server (``~image_topics``, ``~policy``, ``~k``, ``~tolerance_ms``, ... see
:mod:`mucaslam.ros.config`); command-line options override them.

Threads: rospy calls each subscriber's callback in its own thread; callbacks only hand messages to the
:class:`~mucaslam.ros.core.LiveSynchronizer` (cheap). One worker thread takes released sets from a
drop-oldest queue, decodes only what the selector needs, scores, and publishes. The chosen image is the
original message re-published (header, stamp and encoding untouched); CompressedImage input is decoded
and published as a raw ``sensor_msgs/Image``.

The selection message is a ``std_msgs/String`` holding JSON (chosen cameras, every score, per-camera
stamps, latency): a custom message would need a catkin build and message generation on every machine
that reads it (and a registered type in every bag reader), which a pip-installed package cannot give.
"""

from __future__ import annotations

import importlib
import json
import logging
import threading
import time
from collections.abc import Sequence
from typing import Any

from mucaslam.core.config import to_jsonable
from mucaslam.core.errors import RosError
from mucaslam.core.extras import require
from mucaslam.core.recorder import LIVE, open_optional
from mucaslam.core.types import Image
from mucaslam.ros.config import (
    ResolvedConfig,
    is_compressed,
    parameter_names,
    resolve,
)
from mucaslam.ros.core import (
    DropOldestQueue,
    LiveSynchronizer,
    Received,
    Selection,
    SetSelector,
    SyncedSet,
    select_set,
)
from mucaslam.ros.stats import NodeStats
from mucaslam.sources.bagtopics import output_topic

log = logging.getLogger(__name__)


def _ros() -> Any:
    return require("rospy", "ros", "the ROS 1 node (apt-get install python3-rospy; scripts/link-ros.sh)")


def make_selector(cfg: ResolvedConfig, cameras: tuple[str, ...]) -> SetSelector:
    """The injected factory (``MODULE:FUNCTION``) or the real Selector with the chosen model and policy."""
    factory = cfg.node.selector_factory
    if factory:
        mod_name, sep, fn_name = factory.partition(":")
        if not sep:
            raise RosError(f"selector_factory {factory!r} is not MODULE:FUNCTION")
        try:
            fn = getattr(importlib.import_module(mod_name), fn_name)
        except (ImportError, AttributeError) as err:
            raise RosError(f"cannot import selector_factory {factory!r}: {err}") from err
        selector: SetSelector = fn(cfg.policy, cameras)
        return selector
    from mucaslam.select.selector import NonFinite, Selector, SelectorConfig

    # Live, a NaN score leaves that camera out of one set (counted as model_nan) instead of stopping the node.
    loaded: SetSelector = Selector.load(
        cfg.node.model, backend=cfg.node.backend, policy=cfg.policy, threads=cfg.node.threads,
        config=SelectorConfig(non_finite=NonFinite.ABSENT),
    )
    return loaded


class Ros1Node:
    """Subscribers, the worker thread and publishers around the ROS-free core."""

    def __init__(self, cfg: ResolvedConfig, selector: SetSelector) -> None:
        rospy = _ros()
        from sensor_msgs.msg import CameraInfo, CompressedImage
        from sensor_msgs.msg import Image as ImageMsg
        from std_msgs.msg import String

        self.rospy = rospy
        self.cfg = cfg
        self.cameras = cfg.node.resolved_cameras()
        self.selector = selector
        self.stats = NodeStats(self.cameras)
        self.sync: LiveSynchronizer[Any] = LiveSynchronizer(self.cameras, cfg.sync, self.stats)
        self.queue: DropOldestQueue[SyncedSet[Any]] = DropOldestQueue(
            cfg.sync.queue_size, round(cfg.sync.burst_ms * 1e6), cfg.sync.queue_size + cfg.sync.max_pending
        )
        self.infos: dict[str, Any] = {}
        self._image_cls = ImageMsg
        self._policy_name = cfg.policy.describe()
        self._warned: set[str] = set()
        n = cfg.n_outputs
        latch = False
        self.pub_images = [
            rospy.Publisher(output_topic(cfg.node.output_image_topic, i), ImageMsg, queue_size=2, latch=latch)
            for i in range(n)
        ]
        self.pub_infos = [
            rospy.Publisher(output_topic(cfg.node.output_info_topic, i), CameraInfo, queue_size=2) for i in range(n)
        ]
        self.pub_selection = rospy.Publisher(cfg.node.selection_topic, String, queue_size=20)
        self.pub_diag = self._diagnostics_publisher()
        self.compressed = {c: is_compressed(t) for c, t in zip(self.cameras, cfg.node.image_topics, strict=True)}
        buff = int(cfg.node.buff_size_mb) << 20
        self.subs = []
        for cam, topic, info in zip(self.cameras, cfg.node.image_topics, cfg.node.resolved_info_topics(), strict=True):
            msg_cls = CompressedImage if self.compressed[cam] else ImageMsg
            # queue of 4 (200 ms at 20 Hz): a callback thread starved for a moment must not lose frames;
            # the backlog the node refuses to build is bounded by max_pending/queue_size, not here
            self.subs.append(
                rospy.Subscriber(
                    topic, msg_cls, self._on_image, callback_args=cam, queue_size=4, buff_size=buff, tcp_nodelay=True
                )
            )
            self.subs.append(rospy.Subscriber(info, CameraInfo, self._on_info, callback_args=cam, queue_size=2))
        self._stop = threading.Event()
        self.fusion = _fusion_publisher(rospy, cfg, self.stats)
        self.worker = threading.Thread(target=self._work, name="mucaslam-select", daemon=True)
        self._last_diag = 0
        self.recorder = open_optional(cfg.node.rerun, (LIVE,), self.cameras)

    def _diagnostics_publisher(self) -> Any:
        try:
            from diagnostic_msgs.msg import DiagnosticArray
        except ImportError:
            from std_msgs.msg import String

            log.warning("diagnostic_msgs not installed: diagnostics go to mucaslam/diagnostics as JSON")
            self._diag_json = True
            return self.rospy.Publisher("mucaslam/diagnostics", String, queue_size=2)
        self._diag_json = False
        return self.rospy.Publisher(self.cfg.node.diagnostics_topic, DiagnosticArray, queue_size=2)

    # --- callbacks (rospy threads): cheap, never block --------------------------------------------------
    def _on_image(self, msg: Any, cam: str) -> None:
        now = time.monotonic_ns()
        self._enqueue(self.sync.add(cam, int(msg.header.stamp.to_nsec()), msg, now))

    def _on_info(self, msg: Any, cam: str) -> None:
        self.infos[cam] = msg

    def _enqueue(self, released: list[SyncedSet[Any]]) -> None:
        if not released:
            return
        dropped = self.queue.put_many(released, time.monotonic_ns())
        if dropped:
            self.stats.on_dropped(len(dropped))
            log.debug("selector behind: dropped %d set(s), oldest %d", len(dropped), dropped[0].index)

    # --- worker -------------------------------------------------------------------------------------------
    def start(self) -> None:
        self.worker.start()

    def stop(self) -> None:
        self._stop.set()
        self.queue.close()
        self.worker.join(timeout=5)
        self.write_stats()
        if self.recorder is not None:
            self.recorder.close()

    def _work(self) -> None:
        while not self._stop.is_set():
            synced = self.queue.get(timeout_s=0.05)
            now = time.monotonic_ns()
            if synced is None:
                self._enqueue(self.sync.poll(now))
            else:
                try:
                    self._process(synced)
                except Exception as err:  # one bad message or a failing model must not end the node
                    self.stats.count("select_error")
                    self._warn_once(type(err).__name__, f"set {synced.index} skipped (counted in diagnostics): {err}")
            if now - self._last_diag > self.cfg.node.diagnostics_period_s * 1e9:
                self._last_diag = now
                self.publish_diagnostics(now)

    def _process(self, synced: SyncedSet[Any]) -> None:
        cache: dict[str, Image] = {}

        def decode(r: Received[Any]) -> Image:
            from mucaslam.sources.rosimage import message_to_image

            kind = "CompressedImage" if self.compressed[r.camera] else "Image"
            img = message_to_image(r.payload, kind, f"ros:{r.camera}@{r.stamp_ns}")
            cache[r.camera] = img
            return img

        sel = select_set(synced, self.selector, decode, time.monotonic_ns, self.stats)
        self.publish(sel, cache)
        if self.recorder is not None:
            self.recorder.log_choice(LIVE, synced.stamp_ns, cache, sel.choice)

    def publish(self, sel: Selection[Any], decoded: dict[str, Image]) -> None:
        String = self.pub_selection.data_class
        for rank, cam in enumerate(sel.chosen[: len(self.pub_images)]):
            msg = sel.payload(cam)
            if self.compressed[cam]:
                msg = self._to_raw(msg, decoded.get(cam))
            self.pub_images[rank].publish(msg)
            info = self.infos.get(cam)
            if info is None:
                self.stats.count("no_camera_info", cam)
                self._warn_once(f"info-{cam}", f"no CameraInfo received for {cam} yet: image published without it")
            else:
                info.header.stamp = msg.header.stamp
                self.pub_infos[rank].publish(info)
        self.pub_selection.publish(String(data=json.dumps(sel.to_jsonable(self._policy_name))))
        if self.fusion is not None and sel.chosen:
            frame = sel.synced.frames.get(sel.chosen[0])
            if frame is not None:  # the SLAM pose of this image carries the image's stamp
                self.fusion.on_frame_set(frame.stamp_ns, sel.chosen[0])

    def _to_raw(self, msg: Any, img: Image | None) -> Any:
        from mucaslam.sources.rosimage import message_to_image

        if img is None:
            img = message_to_image(msg, "CompressedImage", "ros:compressed")
        out = self._image_cls()
        out.header = msg.header
        out.height, out.width = int(img.shape[0]), int(img.shape[1])
        out.encoding = "mono8" if img.ndim == 2 else "bgr8"
        out.step = int(img.strides[0])
        out.is_bigendian = 0
        out.data = img.tobytes()
        return out

    def publish_diagnostics(self, now_ns: int) -> None:
        statuses = self.stats.diagnostics(now_ns, self.cfg.sync.camera_timeout_s)
        if self._diag_json:
            String = self.pub_diag.data_class
            self.pub_diag.publish(String(data=json.dumps([to_jsonable(s) for s in statuses])))
        else:
            from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

            arr = DiagnosticArray()
            arr.header.stamp = self.rospy.Time.now()
            arr.status = [
                DiagnosticStatus(
                    level=s.level,
                    name=s.name,
                    message=s.message,
                    hardware_id="mucaslam",
                    values=[KeyValue(key=k, value=v) for k, v in s.values],
                )
                for s in statuses
            ]
            self.pub_diag.publish(arr)
        self.write_stats(now_ns)

    def write_stats(self, now_ns: int | None = None) -> None:
        if not self.cfg.node.stats_path:
            return
        from pathlib import Path

        from mucaslam.core.atomic import write_text_atomic

        snap = self.stats.snapshot(now_ns or time.monotonic_ns())
        snap["config"] = self.cfg.to_jsonable()
        write_text_atomic(Path(self.cfg.node.stats_path), json.dumps(snap, indent=1))

    def _warn_once(self, key: str, message: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            log.warning(message)


def _fusion_publisher(rospy: Any, cfg: ResolvedConfig, stats: NodeStats) -> Any:
    """The odometry fusion (:mod:`mucaslam.ros.fusion_node`), or None while ``~odometry_topic`` is unset."""
    from mucaslam.ros.fusion_node import make_fusion

    return make_fusion(rospy, cfg.fusion, stats)


def warm_up(selector: SetSelector, cameras: tuple[str, ...], size: tuple[int, int] = (480, 640)) -> None:
    """Score a few blank sets before subscribing: the first inferences of a backend are several times
    slower (allocation, kernel selection) and would otherwise overflow the queue on the first real sets."""
    import numpy as np

    from mucaslam.core.types import FrameRef, FrameSet

    blank = np.zeros(size, np.uint8)
    frames = {c: FrameRef(c, 0, 0, "warm-up", lambda: blank) for c in cameras}
    for _ in range(3):
        selector.choose(FrameSet(0, 0, frames), timestamp_ns=0, index=0)
    selector.reset()


def read_params(rospy: Any) -> dict[str, Any]:
    """The node's private parameters that are set (``~name``)."""
    out = {}
    for name in parameter_names():
        if rospy.has_param("~" + name):
            out[name] = rospy.get_param("~" + name)
    return out


def run_node(overrides: dict[str, Any], argv: Sequence[str] | None = None, node_name: str = "mucaslam") -> int:
    """Start the node, spin until shutdown (Ctrl-C, ``rosnode kill``, master gone)."""
    rospy = _ros()
    import rosgraph

    if not rosgraph.is_master_online():
        raise RosError(f"no ROS master at {rosgraph.get_master_uri()}: start roscore or set ROS_MASTER_URI")
    rospy.init_node(node_name, argv=list(argv) if argv is not None else None, disable_signals=False)
    cfg = resolve(read_params(rospy), overrides)
    cameras = cfg.node.resolved_cameras()
    selector = make_selector(cfg, cameras)
    warm_up(selector, cameras)
    node = Ros1Node(cfg, selector)
    rospy.on_shutdown(node.stop)
    node.start()
    log.info(
        "mucaslam node: %d cameras %s -> %s (%s)",
        len(cameras),
        list(cfg.node.image_topics),
        cfg.node.output_image_topic,
        cfg.policy.describe(),
    )
    rospy.spin()
    node.stop()
    return 0
