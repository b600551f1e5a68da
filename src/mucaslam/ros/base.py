"""The live selection node, whichever ROS carries its messages: one core, one policy set, one stats path.

:class:`LiveNode` holds everything the ROS 1 node (:mod:`mucaslam.ros.node`) and the ROS 2 node
(:mod:`mucaslam.ros.node_ros2`) share: the :class:`~mucaslam.ros.core.LiveSynchronizer`, the drop-oldest
queue, the worker thread that decodes, scores and chooses, warm standby and sticky switching
(:mod:`mucaslam.select.policy`), the counters and ``/diagnostics`` content (:class:`~mucaslam.ros.stats.NodeStats`),
the optional odometry fusion (:class:`~mucaslam.ros.fusion_node.FusionBridge`) and what the node says on the
terminal. A subclass only moves messages: it makes the publishers, subscribes, calls :meth:`LiveNode.on_image`
/ :meth:`LiveNode.on_info`, and publishes the diagnostics (:meth:`LiveNode.publish_statuses`).

Threads: subscriber callbacks only hand messages to the synchroniser (cheap). One worker thread takes
released sets from the queue, decodes only what the selector needs, scores, and publishes. The chosen
image is the original message re-published (header, stamp and encoding untouched); CompressedImage input
is decoded and published as a raw ``sensor_msgs/Image``.
"""

from __future__ import annotations

import contextlib
import faulthandler
import json
import os
import sys
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from mucaslam.core.recorder import LIVE, open_optional
from mucaslam.core.types import Image
from mucaslam.ros.config import ResolvedConfig, is_compressed
from mucaslam.ros.core import (
    DropOldestQueue,
    LiveSynchronizer,
    Received,
    Selection,
    SetSelector,
    SyncedSet,
    select_set,
)
from mucaslam.ros.fusion_node import FusionBridge
from mucaslam.ros.stats import DiagStatus, NodeStats
from mucaslam.select.policy import Standby, sticky_order

SILENT_REPORT_S = 5.0  # after this long, the node names the topics that have not published yet


class LiveNode(ABC):
    """Sync, queue, worker, policies, stats and fusion of the live node; subclasses move the messages."""

    ros = "ros"  # "ros1" / "ros2": names the node on the terminal and in frame origins

    def __init__(self, cfg: ResolvedConfig, selector: SetSelector) -> None:
        self.cfg = cfg
        self.cameras = cfg.node.resolved_cameras()
        self.selector = selector
        self.stats = NodeStats(self.cameras)
        self.sync: LiveSynchronizer[Any] = LiveSynchronizer(self.cameras, cfg.sync, self.stats)
        self.queue: DropOldestQueue[SyncedSet[Any]] = DropOldestQueue(
            cfg.sync.queue_size, round(cfg.sync.burst_ms * 1e6), cfg.sync.queue_size + cfg.sync.max_pending
        )
        self.infos: dict[str, Any] = {}
        self.compressed = {c: is_compressed(t) for c, t in zip(self.cameras, cfg.node.image_topics, strict=True)}
        self.topics = dict(zip(self.cameras, cfg.node.image_topics, strict=True))
        self.sizes: dict[str, tuple[int, int]] = {}
        self.policy_name = cfg.policy.describe()
        self.standby = Standby(cfg.standby.standby, cfg.standby.standby_hold)
        self.fusion: FusionBridge | None = None  # set by the subclass when odometry_topic is set
        self._warned: set[str] = set()
        self._stop = threading.Event()
        self._stopped = False
        self._stop_lock = threading.Lock()
        self.worker = threading.Thread(target=self._work, name="mucaslam-select", daemon=True)
        self._last_diag = 0
        self._started_ns = time.monotonic_ns()
        self._first_out = False
        self._silent_said = False
        self.recorder = open_optional(cfg.node.rerun, (LIVE,), self.cameras)

    # --- plumbing: the subclass makes these publishers and message classes (rospy's and rclpy's publish alike)
    pub_images: list[Any]
    pub_infos: list[Any]
    pub_selection: Any
    _image_cls: Any
    _string: Any

    def publish_image(self, rank: int, msg: Any) -> None:
        """The chosen camera's image message on the rank's output topic."""
        self.pub_images[rank].publish(msg)

    def publish_info(self, rank: int, info: Any, image: Any) -> None:
        """The chosen camera's CameraInfo, stamped like ``image``."""
        info.header.stamp = image.header.stamp
        self.pub_infos[rank].publish(info)

    def publish_selection(self, text: str) -> None:
        """The selection JSON as ``std_msgs/String``."""
        self.pub_selection.publish(self._string(data=text))

    def raw_image(self, msg: Any, img: Image) -> Any:
        """A raw ``sensor_msgs/Image`` with ``msg``'s header holding ``img`` (for CompressedImage input)."""
        out = self._image_cls()
        out.header = msg.header
        out.height, out.width = int(img.shape[0]), int(img.shape[1])
        out.encoding = "mono8" if img.ndim == 2 else "bgr8"
        out.step = int(img.strides[0])
        out.is_bigendian = 0
        out.data = img.tobytes()
        return out

    @abstractmethod
    def publish_statuses(self, statuses: Sequence[DiagStatus]) -> None:
        """The diagnostics as ``diagnostic_msgs/DiagnosticArray`` (or JSON where that is not installed)."""

    # --- terminal ----------------------------------------------------------------------------------------
    def say(self, text: str) -> None:
        """One line on the terminal (stderr), whatever the ROS logging setup does with loggers."""
        print(f"mucaslam {self.ros}: {text}", file=sys.stderr, flush=True)

    def announce(self) -> None:
        lines = [f"{cam} <- {topic}" + (" (compressed)" if self.compressed[cam] else "")
                 for cam, topic in self.topics.items()]
        self.say(f"subscribed to {len(self.cameras)} cameras: " + ", ".join(lines))
        outs = [self.cfg.node.output_image_topic, self.cfg.node.selection_topic, self.cfg.node.diagnostics_topic]
        if self.fusion is not None:
            outs.append(self.cfg.fusion.fused_topic)
        self.say(f"policy {self.policy_name}; publishing {', '.join(outs)}")

    def silent_topics(self) -> list[str]:
        return [self.topics[c] for c in self.cameras if self.stats.last_seen_ns[c] is None]

    def _report_silent(self, now_ns: int) -> None:
        if self._silent_said or now_ns - self._started_ns < SILENT_REPORT_S * 1e9:
            return
        self._silent_said = True
        silent = self.silent_topics()
        if silent:
            self.say(f"no message after {SILENT_REPORT_S:.0f} s on: {', '.join(silent)} (check the topic names)")

    # --- callbacks: cheap, never block --------------------------------------------------------------------
    def on_image(self, cam: str, msg: Any, stamp_ns: int) -> None:
        now = time.monotonic_ns()
        if not self.compressed[cam] and not self._usable(cam, msg):
            return  # left out of its set (a gap), so it is counted even when the set is dropped later
        self._enqueue(self.sync.add(cam, stamp_ns, msg, now))

    def _usable(self, cam: str, msg: Any) -> bool:
        """Check a raw image's layout on arrival (no pixel read); count size changes and undecodable ones."""
        from mucaslam.sources.rosimage import raw_layout_problem

        width, height = int(msg.width), int(msg.height)
        problem = raw_layout_problem(width, height, str(msg.encoding), int(msg.step), len(memoryview(msg.data)))
        if problem is not None:
            self.stats.on_message(cam, time.monotonic_ns())  # it did arrive: the camera is not silent
            self.stats.count("bad_message", cam)
            self._warn_once(f"bad-{cam}", f"{self.topics[cam]}: {problem} (counted as bad_messages, left out)")
            return False
        if (width, height) != self.sizes.setdefault(cam, (width, height)):
            self.stats.count("resized", cam)  # still scored: the selector resizes; a new size is a new normal
            self.sizes[cam] = (width, height)
        return True

    def on_info(self, cam: str, msg: Any) -> None:
        self.infos[cam] = msg

    def _enqueue(self, released: list[SyncedSet[Any]]) -> None:
        if not released:
            return
        dropped = self.queue.put_many(released, time.monotonic_ns())
        if dropped:
            self.stats.on_dropped(len(dropped))

    # --- worker ---------------------------------------------------------------------------------------------
    def start(self) -> None:
        if self.cfg.standby.sticky and (self.fusion is None or not self.cfg.fusion.slam_pose_topic):
            self._warn_once("sticky", "sticky needs slam_pose_topic (the SLAM's poses say which camera tracks): "
                                      "off for this run")
        self.announce()
        self.worker.start()

    def stop(self) -> None:
        # rospy runs its shutdown hook on another thread while the main thread stops too: the second caller waits
        # for the first, so the process never exits half-way through writing the stats
        with self._stop_lock:
            if self._stopped:
                return
            self._stopped = True
            self._stop.set()
            self.queue.close()
            self.worker.join(timeout=5)
            self.write_stats()
            if self.recorder is not None:
                self.recorder.close()
            snap = self.stats.snapshot(time.monotonic_ns())
            self.say(f"stopped: {snap['selected']} sets selected, {snap['dropped_sets']} dropped, "
                     f"p95 latency {snap['latency_ms']['p95']:.1f} ms")
            silent = self.silent_topics()
            if silent:
                self.say(f"never published: {', '.join(silent)}")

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
            if self.fusion is not None:
                self.fusion.flush()  # SLAM-less sets are released by the clock (slam_wait_ms)
            if now - self._last_diag > self.cfg.node.diagnostics_period_s * 1e9:
                self._last_diag = now
                self.publish_diagnostics(now)
            self._report_silent(now)

    def _process(self, synced: SyncedSet[Any]) -> None:
        from mucaslam.sources.rosimage import message_to_image

        cache: dict[str, Image] = {}

        def decode(r: Received[Any]) -> Image:
            kind = "CompressedImage" if self.compressed[r.camera] else "Image"
            img = message_to_image(r.payload, kind, f"{self.ros}:{r.camera}@{r.stamp_ns}")
            cache[r.camera] = img
            return img

        sel = select_set(synced, self.selector, decode, time.monotonic_ns, self.stats)
        self.publish(sel, cache)
        if self.recorder is not None:
            self.recorder.log_choice(LIVE, synced.stamp_ns, cache, sel.choice)

    def streams(self, sel: Selection[Any]) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """(standby cameras, the cameras published in rank order): the policy's, then standby, with the camera
        whose SLAM tracks first when sticky."""
        present = [c for c in sel.synced.present]
        scores = {s.camera: s.score for s in sel.choice.scores}
        standby = self.standby.update(sel.chosen, scores, present)
        order = (*sel.chosen, *standby)
        if self.cfg.standby.sticky and self.fusion is not None:
            order = sticky_order(self.fusion.tracking_camera(), order, present)
        return standby, order

    def publish(self, sel: Selection[Any], decoded: dict[str, Image]) -> None:
        standby, order = self.streams(sel)
        for rank, cam in enumerate(order[: self.cfg.n_outputs]):
            msg = sel.payload(cam)
            if self.compressed[cam]:
                image = decoded.get(cam)  # an array: `or` would ask for its truth value
                msg = self.raw_image(msg, image if image is not None else self._decode_compressed(msg))
            self.publish_image(rank, msg)
            info = self.infos.get(cam)
            if info is None:
                self.stats.count("no_camera_info", cam)
                self._warn_once(f"info-{cam}", f"no CameraInfo received for {cam} yet: image published without it")
            else:
                self.publish_info(rank, info, msg)
        body = sel.to_jsonable(self.policy_name)
        body["standby"] = list(standby)
        body["published"] = list(order[: self.cfg.n_outputs])
        self.publish_selection(json.dumps(body))
        if not self._first_out:
            self._first_out = True
            self.say(f"first set out: {list(sel.synced.present)} present, chose {list(sel.chosen)} "
                     f"({sel.latency_ms:.1f} ms after its last frame)")
        if self.fusion is not None and order:
            frame = sel.synced.frames.get(order[0])
            if frame is not None:  # the SLAM pose of this image carries the image's stamp
                self.fusion.on_frame_set(frame.stamp_ns, order[0])

    def _decode_compressed(self, msg: Any) -> Image:
        from mucaslam.sources.rosimage import message_to_image

        return message_to_image(msg, "CompressedImage", f"{self.ros}:compressed")

    def publish_diagnostics(self, now_ns: int) -> None:
        self.publish_statuses(self.stats.diagnostics(now_ns, self.cfg.sync.camera_timeout_s))
        self.write_stats(now_ns)

    def write_stats(self, now_ns: int | None = None) -> None:
        if not self.cfg.node.stats_path:
            return
        from mucaslam.core.atomic import write_text_atomic

        snap = self.stats.snapshot(now_ns or time.monotonic_ns())
        snap["config"] = self.cfg.to_jsonable()
        write_text_atomic(Path(self.cfg.node.stats_path), json.dumps(snap, indent=1))

    def _warn_once(self, key: str, message: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self.say(message)


def make_selector(cfg: ResolvedConfig, cameras: tuple[str, ...]) -> SetSelector:
    """The injected factory (``MODULE:FUNCTION``) or the real Selector with the chosen model and policy."""
    import importlib

    from mucaslam.core.errors import RosError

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


SHUTDOWN_TIMEOUT_S = 20.0  # what a launch file or service manager waits for after Ctrl-C is usually 10-30 s


@contextlib.contextmanager
def shutdown_watchdog(
    name: str, timeout_s: float = SHUTDOWN_TIMEOUT_S, exit_process: Callable[[int], Any] | None = None
) -> Iterator[None]:
    """Bound the node's own shutdown steps (stop the worker, destroy the node, shut ROS down).

    If the block is still running ``timeout_s`` after it began, one line and every thread's stack go to stderr
    (so a hang can be read off the log) and the process exits 1: a node that does not exit on Ctrl-C holds up
    whoever stops it. ``exit_process`` defaults to ``os._exit``, with faulthandler's C watchdog armed 5 s later
    as a backstop: it fires even while native code (rclpy, Fast DDS) holds the GIL, which the Python timer
    cannot. Tests pass their own ``exit_process`` (no backstop)."""

    def hung() -> None:
        with contextlib.suppress(Exception):  # no usable stderr: exit all the same
            print(f"{name}: shutdown still running after {timeout_s:g} s; the threads' stacks follow; exiting "
                  "with 1", file=sys.stderr, flush=True)
            faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
        (exit_process or os._exit)(1)

    backstop = exit_process is None
    if backstop:
        with contextlib.suppress(Exception):  # stderr without a file descriptor: the Python timer alone
            faulthandler.dump_traceback_later(timeout_s + 5, exit=True, file=sys.stderr)
    timer = threading.Timer(timeout_s, hung)
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        timer.cancel()
        if backstop:
            faulthandler.cancel_dump_traceback_later()
