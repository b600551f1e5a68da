"""Loop closures at the odometry's revisits: the body's yaw between two visits of one place, from two images.

Monocular ORB-SLAM3 on long indoor drives loses its map at turns and blank walls and, via pyorbslam3, never
merged or closed a loop on the route renders; its maps' segments cannot fix the heading that odometry accumulates
between them. But a robot that comes back to a place sees it again, whichever map is active:

1. **candidates from odometry**: frame set ``j`` whose odometry position is within :data:`REVISIT_M` of an
   earlier frame set ``i`` at least :data:`MIN_GAP_S` and :data:`MIN_PATH_M` of driving before it (the nearest
   such ``i``; one candidate per :data:`EVERY_S`); odometry drifts a few per cent of the path, so the two really
   are near;
2. **two views**: for each camera at ``j``, the camera at ``i`` whose viewing direction (by odometry) is closest,
   if within :data:`VIEW_TOLERANCE_DEG`; ORB features of both frames, matched, an essential matrix by RANSAC
   (at least :data:`MIN_INLIERS` inliers after the cheirality check) gives camera ``j``'s rotation in camera
   ``i``, mapped into the body with the rig's ``T_body_cam``;
3. **checked against odometry**: a body yaw more than :data:`AGREE_DEG` from odometry's between ``i`` and ``j``
   is a wrong match (odometry's heading drifts a few degrees over a 150 s drive); the median of the camera
   pairs that pass is the revisit's yaw, their range its spread (:class:`mucaslam.fusion.Revisit`).

Only the yaw is kept: the robot drives on a floor, and a two-view rotation's roll and pitch are its least
certain part. The fusion adds each revisit as a yaw-only factor under the robust loss, with a sigma of the camera
pairs' spread, at least ``FusionConfig.revisit_yaw_rad``, and 3x that for a single pair
(:func:`mucaslam.fusion.core.revisit_sigma`). On the tuning render (route seed 11) the revisits' yaw erred 0.9 deg
(median) against ground truth, odometry's 1.7 deg over the same spans (``experiments/fusion_ceiling.py``).

Cost: ORB on two frames per camera pair and candidate, about 12 frames per candidate; a 150 s drive with
revisits has a few dozen candidates (seconds).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.types import Camera, DistortionModel, Image
from mucaslam.fusion import Revisit

log = logging.getLogger(__name__)

REVISIT_M = 1.0  # odometry back within this distance of an earlier pose
MIN_GAP_S = 10.0  # between the two visits, at least (a shorter gap is the local odometry's and the map's to hold)
MIN_PATH_M = 3.0  # driven between the two visits, at least (a robot that stands still revisits nothing)
EVERY_S = 1.0  # between two candidates
VIEW_TOLERANCE_DEG = 30.0  # between the two cameras' viewing directions, by odometry
MIN_INLIERS = 100  # essential-matrix inliers of an accepted camera pair
AGREE_DEG = 10.0  # a two-view yaw further from odometry's is a wrong match

FrameLoader = Callable[[int, str], "Image | None"]  # (frame set position, camera) -> the frame, or None


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _yaw(R: NDArray[np.float64]) -> float:
    return math.atan2(float(R[1, 0]), float(R[0, 0]))


def candidates(stamps_ns: NDArray[np.int64], odometry: NDArray[np.float64]) -> list[tuple[int, int]]:
    """``(i, j)`` frame-set pairs where the odometry comes back within :data:`REVISIT_M` of an earlier pose."""
    t = np.asarray(stamps_ns, dtype=np.int64)
    every_ns, gap_ns = round(EVERY_S * 1e9), round(MIN_GAP_S * 1e9)
    xy = np.asarray(odometry, dtype=np.float64)[:, :2, 3]
    path = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    out: list[tuple[int, int]] = []
    last: int | None = None
    for j in range(len(t)):
        if last is not None and t[j] - last < every_ns:
            continue
        # the path only grows, so both conditions keep a prefix of the frame sets
        earlier = min(int(np.searchsorted(t, t[j] - gap_ns, side="right")),
                      int(np.searchsorted(path, path[j] - MIN_PATH_M, side="right")))
        if earlier == 0:
            continue
        d = np.linalg.norm(xy[:earlier] - xy[j], axis=1)
        i = int(np.argmin(d))
        if d[i] < REVISIT_M:
            out.append((i, j))
            last = int(t[j])
    return out


def _normalised(points: NDArray[np.float32], cam: Camera) -> NDArray[np.float64]:
    """Pixel points as undistorted normalised image coordinates ``(N, 2)``."""
    import cv2

    pts = np.asarray(points, dtype=np.float64).reshape(-1, 1, 2)
    if cam.distortion_model is DistortionModel.EQUIDISTANT:
        out = cv2.fisheye.undistortPoints(pts, cam.K, np.asarray(cam.distortion, dtype=np.float64))
    else:
        out = cv2.undistortPoints(pts, cam.K, np.asarray(cam.distortion, dtype=np.float64) if cam.distortion else None)
    return np.asarray(out, dtype=np.float64).reshape(-1, 2)


def two_view_rotation(a: Image, b: Image, cam_a: Camera, cam_b: Camera) -> NDArray[np.float64] | None:
    """Camera ``b``'s orientation in camera ``a``'s frame from one image each, or None (too few inliers)."""
    import cv2

    from mucaslam.labels.orb import LabelConfig, extract, match

    config = LabelConfig()
    fa, fb = extract(a, config), extract(b, config)
    ia, ib = match(fa, fb, config)
    if len(ia) < MIN_INLIERS:
        return None
    pa, pb = _normalised(fa.points[ia], cam_a), _normalised(fb.points[ib], cam_b)
    try:
        E, mask = cv2.findEssentialMat(pa, pb, np.eye(3), cv2.RANSAC, 0.999, 1.0 / cam_a.fx)
    except cv2.error:  # a degenerate minimal sample (OpenCV 5 raises instead of returning nothing)
        return None
    if E is None or E.shape != (3, 3):
        return None
    inliers, R, _, _ = cv2.recoverPose(E, pa, pb, np.eye(3), mask=mask)
    return np.asarray(R, dtype=np.float64).T if inliers >= MIN_INLIERS else None


def find_revisits(
    stamps_ns: NDArray[np.int64],
    odometry: NDArray[np.float64],
    cameras: Sequence[Camera],
    frame: FrameLoader,
) -> list[Revisit]:
    """Revisits of a drive: ``odometry`` is ``(N, 4, 4)`` ``T_odom_body`` at the frame sets' ``stamps_ns``."""
    odometry = np.asarray(odometry, dtype=np.float64)

    def view(k: int, cam: Camera) -> float:
        z = (odometry[k] @ cam.pose)[:3, 2]
        return math.atan2(float(z[1]), float(z[0]))

    found: list[Revisit] = []
    pairs = candidates(stamps_ns, odometry)
    for i, j in pairs:
        yaw_odo = _yaw(odometry[i][:3, :3].T @ odometry[j][:3, :3])
        offsets = []  # each camera pair's yaw minus odometry's: the median never straddles +-180 deg
        for cam_j in cameras:
            cam_i = min(cameras, key=lambda c: abs(_wrap(view(i, c) - view(j, cam_j))))
            if abs(_wrap(view(i, cam_i) - view(j, cam_j))) > math.radians(VIEW_TOLERANCE_DEG):
                continue
            a, b = frame(i, cam_i.name), frame(j, cam_j.name)
            if a is None or b is None:
                continue
            R = two_view_rotation(a, b, cam_i, cam_j)
            if R is None:
                continue
            body = cam_i.pose[:3, :3] @ R @ cam_j.pose[:3, :3].T  # body j in body i
            offset = _wrap(_yaw(body) - yaw_odo)
            if abs(offset) <= math.radians(AGREE_DEG):
                offsets.append(offset)
        if offsets:
            found.append(Revisit(i, j, _wrap(yaw_odo + float(np.median(offsets))), len(offsets),
                                 float(max(offsets) - min(offsets))))
    log.info("revisits: %d of %d odometry candidates confirmed by two views", len(found), len(pairs))
    return found
