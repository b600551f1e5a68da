"""Rerun recordings of cameras, scores, choices and trajectories (extra ``rerun``): one schema, offline and live.

Every writer of a recording (``mucaslam view``, ``select --rerun``, ``slam --rerun``, the ROS 1 node's
``--rerun``) goes through :class:`Recorder`, so the recordings look alike. It sits in core because the stages
that record while they run (select, slam, ros) may import only what is above them; it imports nothing of
mucaslam but core, and ``rerun`` only when a recorder is opened.

Entity paths (``SEQ`` is the sequence, ``live`` for the ROS node; ``CAM`` a camera of the rig), all on one
timeline ``stamp`` (the frame-set stamp, ``timestamp_ns``):

* ``SEQ/cameras/CAM/image`` — the frame, downscaled to :data:`THUMB_WIDTH` px wide, JPEG;
  ``SEQ/cameras/CAM/image/frame`` — a box around it labelled with the score and good features, green
  and thick for a chosen camera, grey for the others;
* ``SEQ/scores/CAM``, ``SEQ/good_features/CAM`` — scalar time series;
* ``SEQ/choice`` — text: the chosen camera(s) of each frame set; ``SEQ/switches`` — text: ``cam1 -> cam4``
  whenever the first choice changes;
* ``SEQ/world/ground_truth``, ``SEQ/world/fused/STREAM``, ``SEQ/world/slam/STREAM`` — trajectories (line strips);
  ``SEQ/world/body`` — the body pose at each stamp (from ground truth); ``SEQ/world/body/CAM`` — the rig's
  camera frustums (``T_body_cam``, intrinsics), the chosen one green.
"""

from __future__ import annotations

import logging
import os
import sys
import zlib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.errors import RecorderError
from mucaslam.core.extras import require
from mucaslam.core.sequence import Dataset
from mucaslam.core.types import Choice, Image, Rig

log = logging.getLogger(__name__)

TIMELINE = "stamp"
THUMB_WIDTH = 160
JPEG_QUALITY = 80
CHOSEN = (40, 200, 70)
OTHER = (150, 150, 150)
TRAJECTORY_COLORS = {"ground_truth": (230, 230, 230), "fused": (255, 140, 0)}
SLAM_COLORS = ((80, 160, 255), (255, 90, 90), (200, 100, 255), (90, 220, 220), (255, 220, 80), (160, 255, 120))
BODY_MATCH_NS = 100_000_000  # a ground-truth pose farther than this from a stamp does not place the body
FRUSTUM_DEPTH_M = 0.15
LIVE = "live"


def _rerun() -> Any:
    # telemetry off unless the user chose otherwise; it must be set before rerun is imported
    os.environ.setdefault("RERUN_TELEMETRY_ENABLED", "false")
    return require("rerun", "rerun", "Rerun recordings (mucaslam view, --rerun)")


def thumbnail_jpeg(image: Image, width: int = THUMB_WIDTH) -> bytes:
    """The image scaled to ``width`` px wide (aspect kept; never enlarged), JPEG-encoded."""
    import cv2

    h, w = image.shape[:2]
    small: Any = image
    if w > width:
        small = cv2.resize(image, (width, max(1, round(h * width / w))), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise RecorderError(f"cannot JPEG-encode an image of shape {image.shape}")
    return bytes(buf.tobytes())


def blueprint(sequences: Sequence[str], cameras: Sequence[str]) -> Any:
    """The default layout: per sequence a grid of camera images, the score and good-feature series, the 3D
    world and the choice and switch logs (tabs when there are several sequences)."""
    rrb = _rerun().blueprint

    def tab(seq: str) -> Any:
        images = rrb.Grid(*[rrb.Spatial2DView(origin=f"{seq}/cameras/{c}", name=c) for c in cameras])
        series = rrb.Vertical(
            rrb.TimeSeriesView(origin=f"{seq}/scores", name="scores"),
            rrb.TimeSeriesView(origin=f"{seq}/good_features", name="good features"),
        )
        logs = rrb.Horizontal(rrb.TextLogView(origin=f"{seq}/choice", name="choice"),
                              rrb.TextLogView(origin=f"{seq}/switches", name="switches"))
        world = rrb.Spatial3DView(origin=f"{seq}/world", name="world")
        right = rrb.Vertical(world, logs, row_shares=[3, 1])
        return rrb.Horizontal(rrb.Vertical(images, series, row_shares=[3, 2]), right, column_shares=[3, 2],
                              name=seq)

    tabs = [tab(s) for s in sequences]
    root = tabs[0] if len(tabs) == 1 else rrb.Tabs(*tabs)
    return rrb.Blueprint(root, collapse_panels=True)


class Recorder:
    """Logs mucaslam's entities to one Rerun recording stream (a file, a spawned viewer or a remote one)."""

    def __init__(self, stream: Any, rr: Any, target: str, part: Path | None = None) -> None:
        self.stream = stream
        self.rr = rr
        self.target = target
        self._part = part
        self._last: dict[str, str | None] = {}
        self._gt: dict[str, tuple[NDArray[np.int64], NDArray[np.float64]]] = {}
        self._rigs: dict[str, Rig] = {}
        self._closed = False

    # --- context: what does not change over time --------------------------------------------------------
    def log_rig(self, sequence: str, rig: Rig) -> None:
        """The rig's camera frustums on the body, and the series' names and colours."""
        rr = self.rr
        self._rigs[sequence] = rig
        # mucaslam's worlds (synthetic, EuRoC, ground truth files) are z-up
        self.stream.log(f"{sequence}/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for k, cam in enumerate(rig.cameras):
            base = f"{sequence}/world/body/{cam.name}"
            T = cam.pose
            self.stream.log(base, rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]), static=True)
            self._log_frustum(sequence, cam.name, chosen=False, static=True)
            color = SLAM_COLORS[k % len(SLAM_COLORS)]
            for kind in ("scores", "good_features"):
                self.stream.log(f"{sequence}/{kind}/{cam.name}", rr.SeriesLines(names=cam.name, colors=color),
                                static=True)

    def _log_frustum(self, sequence: str, camera: str, chosen: bool, static: bool = False) -> None:
        cam = self._rigs[sequence].camera(camera)
        self.stream.log(
            f"{sequence}/world/body/{camera}",
            self.rr.Pinhole(image_from_camera=cam.K, resolution=(cam.width, cam.height),
                            image_plane_distance=FRUSTUM_DEPTH_M, color=CHOSEN if chosen else OTHER,
                            line_width=0.012 if chosen else 0.004),  # metres: frustums are scene objects
            static=static,
        )

    def log_trajectory(self, sequence: str, name: str, poses: NDArray[np.float64],
                       stamps_ns: NDArray[np.int64] | None = None) -> None:
        """A whole trajectory (``(N, 4, 4)`` body poses in the world) as a line strip at ``SEQ/world/NAME``;
        ``ground_truth`` also places the body at each logged stamp."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
        if name == "ground_truth" and stamps_ns is not None:
            self._gt[sequence] = (np.asarray(stamps_ns, dtype=np.int64), poses)
        color = TRAJECTORY_COLORS.get(name.split("/")[0]) or SLAM_COLORS[zlib.crc32(name.encode()) % len(SLAM_COLORS)]
        if len(poses) == 0:
            return
        self.stream.log(f"{sequence}/world/{name}",
                        self.rr.LineStrips3D([poses[:, :3, 3]], colors=color, radii=self.rr.Radius.ui_points(2.0)),
                        static=True)

    def log_dataset_context(self, dataset: Dataset, sequence: str) -> None:
        """Rig frustums, and ground truth when the dataset has ``SEQ/groundtruth_body.txt`` (TUM)."""
        self.log_rig(sequence, dataset.rig)
        if dataset.root is None:
            return
        path = Path(dataset.root) / sequence / "groundtruth_body.txt"
        if path.is_file():
            from mucaslam.core.poses import read_tum

            stamps, poses = read_tum(path)
            self.log_trajectory(sequence, "ground_truth", poses, stamps)

    # --- per frame set -----------------------------------------------------------------------------------
    def set_time(self, timestamp_ns: int) -> None:
        self.stream.set_time(TIMELINE, timestamp=np.datetime64(int(timestamp_ns), "ns"))

    def log_frameset(
        self,
        sequence: str,
        timestamp_ns: int,
        images: Mapping[str, Image | None],
        scores: Mapping[str, float] | None = None,
        chosen: Sequence[str] = (),
        good: Mapping[str, int] | None = None,
    ) -> None:
        """One frame set: every present camera's thumbnail with its score and label, the choice, switches."""
        rr = self.rr
        self.set_time(timestamp_ns)
        scores = scores or {}
        good = good or {}
        for cam, img in images.items():
            score = scores.get(cam)
            n_good = good.get(cam)
            if score is not None and np.isfinite(score):
                self.stream.log(f"{sequence}/scores/{cam}", rr.Scalars(float(score)))
            if n_good is not None and n_good >= 0:
                self.stream.log(f"{sequence}/good_features/{cam}", rr.Scalars(float(n_good)))
            if img is None:
                continue
            self.stream.log(f"{sequence}/cameras/{cam}/image",
                            rr.EncodedImage(contents=thumbnail_jpeg(img), media_type="image/jpeg"))
            h, w = img.shape[:2]
            scale = min(1.0, THUMB_WIDTH / w)
            text = [cam]
            if score is not None and np.isfinite(score):
                text.append(f"score {score:.3g}")
            if n_good is not None and n_good >= 0:
                text.append(f"good {n_good}")
            picked = cam in chosen
            if picked:
                text.append("CHOSEN")
            self.stream.log(f"{sequence}/cameras/{cam}/image/frame", rr.Boxes2D(
                mins=[1, 1], sizes=[w * scale - 2, h * scale - 2], labels=" · ".join(text),
                colors=CHOSEN if picked else OTHER, radii=2.0 if picked else 0.5))
        if chosen:
            self.stream.log(f"{sequence}/choice", rr.TextLog(", ".join(chosen), level="INFO"))
        first = chosen[0] if chosen else None
        last = self._last.get(sequence)
        if sequence in self._last and first != last:
            self.stream.log(f"{sequence}/switches", rr.TextLog(f"{last} -> {first}", level="WARN"))
        if sequence in self._rigs and (sequence not in self._last or first != last):
            for cam in self._rigs[sequence].names:  # recolour the frustums only when the choice changes
                self._log_frustum(sequence, cam, chosen=cam in chosen)
        self._last[sequence] = first
        self._place_body(sequence, timestamp_ns)

    def log_choice(self, sequence: str, timestamp_ns: int, images: Mapping[str, Image | None], choice: Choice,
                   good: Mapping[str, int] | None = None) -> None:
        """:meth:`log_frameset` with a policy's :class:`~mucaslam.core.types.Choice` (its scores and chosen)."""
        self.log_frameset(sequence, timestamp_ns, images, {s.camera: s.score for s in choice.scores}, choice.chosen,
                          good)

    def log_poses(self, sequence: str, name: str, stamps_ns: Sequence[int],
                  poses: Sequence[NDArray[np.float64]]) -> None:
        """:meth:`log_trajectory` from parallel lists of stamps and ``(4, 4)`` poses."""
        self.log_trajectory(sequence, name, np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4),
                            np.asarray(stamps_ns, dtype=np.int64))

    def _place_body(self, sequence: str, timestamp_ns: int) -> None:
        if sequence not in self._gt:
            return
        stamps, poses = self._gt[sequence]
        k = int(np.searchsorted(stamps, timestamp_ns))
        near = [i for i in (k - 1, k) if 0 <= i < len(stamps)]
        if not near:
            return
        best = min(near, key=lambda i: abs(int(stamps[i]) - timestamp_ns))
        if abs(int(stamps[best]) - timestamp_ns) > BODY_MATCH_NS:
            return
        T = poses[best]
        self.stream.log(f"{sequence}/world/body", self.rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))

    # --- end -------------------------------------------------------------------------------------------------
    def close(self, keep: bool = True) -> None:
        """Flush and, for a file, move the finished recording into place; ``keep=False`` (a failed run) and a
        killed run leave only ``FILE.rrd.part``."""
        if self._closed:
            return
        self._closed = True
        try:
            self.stream.flush()
        except Exception as err:  # rerun raises its own (gRPC) errors when a viewer went away
            raise RecorderError(f"the Rerun target {self.target!r} did not take the recording: {err}") from err
        if self._part is not None:
            self.stream.disconnect()
            if keep:
                os.replace(self._part, self.target)

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, kind: type[BaseException] | None, *exc: object) -> None:
        self.close(keep=kind is None)


def check_target(target: str | Path | None) -> None:
    """Refuse, before any work, a ``spawn`` target where no viewer window can open: on Linux without
    ``DISPLAY`` or ``WAYLAND_DISPLAY`` the viewer dies and the run would fail only when it flushes."""
    if str(target) != "spawn" or not sys.platform.startswith("linux"):
        return
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise RecorderError("Rerun target 'spawn' needs a display (DISPLAY and WAYLAND_DISPLAY are unset): "
                            "record to a file (FILE.rrd, open it later with 'rerun FILE.rrd') or use 'serve'")


def open_recorder(target: str | Path, sequences: Sequence[str], cameras: Sequence[str],
                  recording: str = "mucaslam") -> Recorder:
    """A recorder for ``target``: a ``.rrd`` file, ``spawn`` (start a local viewer), ``serve`` (a web viewer
    at http://localhost:9090) or a ``rerun+http://HOST:PORT/proxy`` URL of a running viewer."""
    check_target(target)
    rr = _rerun()
    text = str(target)
    stream = rr.RecordingStream("mucaslam", recording_id=recording)
    stream.set_log_time_enabled(False)  # one timeline: the frame-set stamps
    stream.set_log_tick_enabled(False)
    layout = blueprint(sequences, cameras)
    part = None
    try:
        if text == "spawn":
            stream.spawn(default_blueprint=layout)
        elif text == "serve":
            url = stream.serve_grpc(default_blueprint=layout)
            rr.serve_web_viewer(connect_to=url, open_browser=False)
            log.info("Rerun web viewer at http://localhost:9090/?url=%s", url)
        elif text.startswith(("rerun://", "rerun+http://", "rerun+https://")):
            stream.connect_grpc(text, default_blueprint=layout)
        elif text.endswith(".rrd"):
            path = Path(text)
            path.parent.mkdir(parents=True, exist_ok=True)
            part = path.with_name(path.name + ".part")
            stream.save(part, default_blueprint=layout)
        else:
            raise RecorderError(f"Rerun target {text!r}: give a FILE.rrd, 'spawn', 'serve' or a rerun+http:// URL")
    except (OSError, RuntimeError) as err:
        raise RecorderError(f"cannot open the Rerun target {text!r}: {err}") from err
    return Recorder(stream, rr, text, part)


def open_optional(target: str | Path | None, sequences: Sequence[str], cameras: Sequence[str]) -> Recorder | None:
    """:func:`open_recorder` when a stage was given ``--rerun TARGET``, else ``None`` (the hook's one call)."""
    return None if target is None else open_recorder(target, sequences, cameras)
