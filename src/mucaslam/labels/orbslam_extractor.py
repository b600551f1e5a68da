"""An ORB-SLAM-style ORB extractor: per-level grid FAST with a threshold fallback and a quadtree spread.

ORB-SLAM2/3's ``ORBextractor`` differs from ``cv2.ORB`` in how keypoints are chosen, not in the
descriptor: for every pyramid level it runs FAST in 30 px cells at ``iniThFAST`` and, only in cells where
that finds nothing, at ``minThFAST``; then a quadtree (``ExtractorNode``) splits the level until it has
about as many nodes as the level's feature budget and keeps the strongest corner of each node. Budgets
per level fall geometrically with the scale (``N (1 - 1/s) / (1 - (1/s)^L)`` at level 0). OpenCV's ORB
instead keeps the globally strongest Harris-ranked corners, which bunch up on high-contrast texture.

Two shortcuts keep this fast in Python, both measured to change nothing that matters here:

* FAST runs once per level over the whole detection area at ``minThFAST`` and cells are filled from
  it: a corner is a corner at ``iniThFAST`` exactly when its FAST score is ``>= iniThFAST``, so this
  equals the per-cell double pass except for non-maximum suppression across cell borders.
* Where the quadtree ends with a few nodes more than the budget (ORB-SLAM keeps them), the weakest are
  dropped, so a frame never has more than ``n_features`` keypoints; a level with no more corners than its
  budget keeps them all (ORB-SLAM's tree can stop one round early there and drop one or two).

Orientation is the intensity centroid on the radius-15 circular patch (ORB-SLAM's ``IC_Angle``);
descriptors come from ``cv2.ORB.compute`` (same 256-bit pattern, same 7x7 sigma-2 blur per level).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from mucaslam.core.types import Image

EDGE_THRESHOLD = 19
PATCH_SIZE = 31
HALF_PATCH_SIZE = 15
CELL_SIZE = 30
_FAST_RADIUS = 3


def features_per_level(n_features: int, scale_factor: float, n_levels: int) -> list[int]:
    """ORB-SLAM's per-level feature budget (geometric in the scale; the last level takes the rest)."""
    if n_levels == 1:
        return [n_features]
    factor = 1.0 / scale_factor
    desired = n_features * (1 - factor) / (1 - factor**n_levels)
    budget: list[int] = []
    for _ in range(n_levels - 1):
        budget.append(round(desired))
        desired *= factor
    budget.append(max(n_features - sum(budget), 0))
    return budget


def _circle_offsets() -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """``(dx, dy)`` of the pixels of ORB-SLAM's symmetric radius-15 patch (its ``umax`` table)."""
    hp = HALF_PATCH_SIZE
    vmax = math.floor(hp * math.sqrt(2) / 2 + 1)
    vmin = math.ceil(hp * math.sqrt(2) / 2)
    umax = [0] * (hp + 2)
    for v in range(vmax + 1):
        umax[v] = round(math.sqrt(hp * hp - v * v))
    v0 = 0
    for v in range(hp, vmin - 1, -1):
        while umax[v0] == umax[v0 + 1]:
            v0 += 1
        umax[v] = v0
        v0 += 1
    dx: list[int] = []
    dy: list[int] = []
    for v in range(-hp, hp + 1):
        for u in range(-umax[abs(v)], umax[abs(v)] + 1):
            dx.append(u)
            dy.append(v)
    return np.asarray(dx, dtype=np.intp), np.asarray(dy, dtype=np.intp)


_DX, _DY = _circle_offsets()


def ic_angles(level_image: Image, xy: NDArray[np.float32]) -> NDArray[np.float32]:
    """``(K,)`` intensity-centroid orientations in degrees [0, 360) of keypoints ``xy (K, 2)``.

    Keypoints must lie at least 15 px inside ``level_image`` (the detector keeps 19 px).
    """
    if len(xy) == 0:
        return np.zeros(0, dtype=np.float32)
    x = np.rint(xy[:, 0]).astype(np.intp)
    y = np.rint(xy[:, 1]).astype(np.intp)
    img = np.ascontiguousarray(level_image)
    offsets = _DY * img.shape[1] + _DX  # flat indexing: several times faster than 2-D fancy indexing
    patches = np.take(img.ravel(), (y * img.shape[1] + x)[:, None] + offsets[None, :]).astype(np.float32)
    m10 = patches @ _DX.astype(np.float32)  # float32 matmul goes through BLAS, integer matmul does not
    m01 = patches @ _DY.astype(np.float32)
    angles: NDArray[np.float32] = np.mod(np.degrees(np.arctan2(m01, m10)), 360.0).astype(np.float32)
    return angles


IntArray = NDArray[np.int64]


def _splittable(boxes: IntArray, counts: IntArray) -> NDArray[np.bool_]:
    return (counts > 1) & ((boxes[:, 2] - boxes[:, 0] > 1) | (boxes[:, 3] - boxes[:, 1] > 1))


def _divide(
    boxes: IntArray, nid: IntArray, xy: NDArray[np.float32], split: NDArray[np.bool_]
) -> tuple[IntArray, IntArray]:
    """Replace every node with ``split`` by its non-empty quadrants (ORB-SLAM's ``DivideNode``).

    ``boxes (M, 4)`` are ``x0, y0, x1, y1`` per node, ``nid (K,)`` the node of each keypoint; returns the
    new ``(boxes, nid)``, nodes numbered in (old node, quadrant) order.
    """
    mid_x = boxes[:, 0] + -((boxes[:, 0] - boxes[:, 2]) // 2)  # x0 + ceil(width / 2)
    mid_y = boxes[:, 1] + -((boxes[:, 1] - boxes[:, 3]) // 2)
    right = xy[:, 0] >= mid_x[nid]
    below = xy[:, 1] >= mid_y[nid]
    quad = np.where(split[nid], right.astype(np.int64) + 2 * below.astype(np.int64), 0)
    key = nid * 4 + quad
    occupied = np.bincount(key, minlength=4 * len(boxes)) > 0  # dense relabelling: no sort needed
    keys = np.flatnonzero(occupied)
    new_nid = (np.cumsum(occupied) - 1)[key]
    parent, q = keys // 4, keys % 4
    b = boxes[parent].copy()
    s = split[parent]
    b[:, 0] = np.where(s & (q % 2 == 1), mid_x[parent], b[:, 0])
    b[:, 2] = np.where(s & (q % 2 == 0), mid_x[parent], b[:, 2])
    b[:, 1] = np.where(s & (q >= 2), mid_y[parent], b[:, 1])
    b[:, 3] = np.where(s & (q < 2), mid_y[parent], b[:, 3])
    return b, new_nid.astype(np.int64).reshape(-1)


def distribute_quadtree(
    xy: NDArray[np.float32], response: NDArray[np.float32], width: int, height: int, n: int
) -> NDArray[np.intp]:
    """Indices of at most ``n`` keypoints spread by ORB-SLAM's quadtree (``DistributeOctTree``).

    ``xy (K, 2)`` are coordinates inside the ``width x height`` detection area; each final node keeps
    its strongest ``response``. Each round splits every node holding more than one keypoint; once a
    full round would overshoot ``n``, the most crowded nodes are split first until there are ``n``.
    """
    if n <= 0 or len(xy) == 0 or width <= 0 or height <= 0:
        return np.zeros(0, dtype=np.intp)
    if len(xy) <= n:  # every corner fits the budget (ORB-SLAM may stop early and drop one or two here)
        return np.arange(len(xy), dtype=np.intp)
    n_ini = max(1, round(width / height))
    h_x = width / n_ini
    edges = [int(h_x * i) for i in range(n_ini)] + [width]
    boxes = np.asarray([[edges[i], 0, edges[i + 1], height] for i in range(n_ini)], dtype=np.int64)
    nid = np.clip((xy[:, 0] / h_x).astype(np.int64), 0, n_ini - 1)
    boxes, nid = _divide(boxes, nid, xy, np.zeros(len(boxes), dtype=bool))  # drop empty initial nodes
    while True:
        split = _splittable(boxes, np.bincount(nid, minlength=len(boxes)))
        if not split.any():
            break
        prev = len(boxes)
        boxes, nid = _divide(boxes, nid, xy, split)
        if len(boxes) >= n or len(boxes) == prev:  # ORB-SLAM also stops when a round adds no node
            break
        expandable = _splittable(boxes, np.bincount(nid, minlength=len(boxes)))
        if len(boxes) + 3 * int(expandable.sum()) > n:
            boxes, nid = _split_largest_first(boxes, nid, xy, expandable, n)
            break
    order = np.lexsort((-response, nid))
    first = np.ones(len(order), dtype=bool)
    first[1:] = nid[order][1:] != nid[order][:-1]
    best = order[first]
    if len(best) > n:
        best = best[np.argsort(-response[best], kind="stable")[:n]]
    return np.sort(best).astype(np.intp)


def _split_largest_first(
    boxes: IntArray, nid: IntArray, xy: NDArray[np.float32], expandable: NDArray[np.bool_], n: int
) -> tuple[IntArray, IntArray]:
    """ORB-SLAM's last rounds: split the most crowded nodes one by one, stop as soon as there are ``n``."""
    while expandable.any():
        counts = np.bincount(nid, minlength=len(boxes))
        cand = np.flatnonzero(expandable)
        cand = cand[np.argsort(-counts[cand], kind="stable")]
        # How many nodes each candidate's split adds: its occupied quadrants minus itself.
        trial_split = np.zeros(len(boxes), dtype=bool)
        trial_split[cand] = True
        trial_boxes, trial_nid = _divide(boxes, nid, xy, trial_split)
        parent_of_child = np.zeros(len(trial_boxes), dtype=np.int64)
        parent_of_child[trial_nid] = nid
        gain = np.bincount(parent_of_child, minlength=len(boxes))[cand] - 1
        reached = np.flatnonzero(len(boxes) + np.cumsum(gain) >= n)
        chosen = cand[: reached[0] + 1] if len(reached) else cand
        split = np.zeros(len(boxes), dtype=bool)
        split[chosen] = True
        before = len(boxes)
        boxes, nid = _divide(boxes, nid, xy, split)
        if len(reached) or len(boxes) == before:
            break
        expandable = _splittable(boxes, np.bincount(nid, minlength=len(boxes)))
    return boxes, nid


@dataclass(frozen=True)
class LevelKeypoints:
    """Keypoints of one image: ``xy (N, 2)`` level-0 pixels, ``level (N,)``, ``angle (N,)`` degrees,
    ``response (N,)`` FAST score."""

    xy: NDArray[np.float32]
    level: NDArray[np.int32]
    angle: NDArray[np.float32]
    response: NDArray[np.float32]

    def __len__(self) -> int:
        return len(self.xy)


class OrbSlamExtractor:
    """ORB keypoints chosen like ORB-SLAM's ``ORBextractor``; not thread-safe (one per thread)."""

    def __init__(
        self, n_features: int = 1000, scale_factor: float = 1.2, n_levels: int = 8,
        ini_th_fast: int = 20, min_th_fast: int = 7,
    ) -> None:
        self.n_features = n_features
        self.scale_factor = scale_factor
        self.n_levels = n_levels
        self.ini_th_fast = ini_th_fast
        self.min_th_fast = min_th_fast
        self.budget = features_per_level(n_features, scale_factor, n_levels)
        self._fast = cv2.FastFeatureDetector.create(min_th_fast, True)
        self._orb = cv2.ORB.create(
            max(n_features, 1), scale_factor, n_levels, EDGE_THRESHOLD, 0, 2, cv2.ORB_HARRIS_SCORE, PATCH_SIZE,
            ini_th_fast,
        )

    def pyramid(self, gray: Image) -> list[Image]:
        h, w = gray.shape[:2]
        levels = [gray]
        for lv in range(1, self.n_levels):
            inv = self.scale_factor**-lv
            size = (round(w * inv), round(h * inv))
            if min(size) < 2 * EDGE_THRESHOLD:
                break
            levels.append(np.asarray(cv2.resize(levels[-1], size, interpolation=cv2.INTER_LINEAR), np.uint8))
        return levels

    def _level_keypoints(self, img: Image, n: int) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """``(xy (K, 2), response (K,))`` in level pixels, at most ``n``."""
        border = EDGE_THRESHOLD - _FAST_RADIUS
        h, w = img.shape[:2]
        width, height = w - 2 * border, h - 2 * border
        empty = (np.zeros((0, 2), np.float32), np.zeros(0, np.float32))
        if n <= 0 or width <= 2 * _FAST_RADIUS or height <= 2 * _FAST_RADIUS:
            return empty
        kps = self._fast.detect(img[border : h - border, border : w - border])
        if not kps:
            return empty
        xy = np.asarray(cv2.KeyPoint.convert(kps), dtype=np.float32).reshape(-1, 2)
        response = np.asarray([k.response for k in kps], dtype=np.float32)
        n_cols, n_rows = max(1, width // CELL_SIZE), max(1, height // CELL_SIZE)
        w_cell, h_cell = math.ceil(width / n_cols), math.ceil(height / n_rows)
        cx = np.clip(((xy[:, 0] - _FAST_RADIUS) // w_cell).astype(np.intp), 0, n_cols - 1)
        cy = np.clip(((xy[:, 1] - _FAST_RADIUS) // h_cell).astype(np.intp), 0, n_rows - 1)
        cell = cy * n_cols + cx
        strong = response >= self.ini_th_fast
        cell_has_strong = np.zeros(n_rows * n_cols, dtype=bool)
        cell_has_strong[cell[strong]] = True
        keep = strong | ~cell_has_strong[cell]
        xy, response = xy[keep], response[keep]
        chosen = distribute_quadtree(xy, response, width, height, n)
        return xy[chosen] + np.float32(border), response[chosen]

    def detect(self, gray: Image) -> LevelKeypoints:
        """Keypoints of an ``(H, W)`` uint8 image, at most ``n_features``."""
        xys, levels, angles, responses = [], [], [], []
        for lv, img in enumerate(self.pyramid(gray)):
            xy, response = self._level_keypoints(img, self.budget[lv])
            if not len(xy):
                continue
            angles.append(ic_angles(img, xy))
            xys.append(xy * np.float32(self.scale_factor**lv))
            levels.append(np.full(len(xy), lv, dtype=np.int32))
            responses.append(response)
        if not xys:
            return LevelKeypoints(
                np.zeros((0, 2), np.float32), np.zeros(0, np.int32), np.zeros(0, np.float32), np.zeros(0, np.float32)
            )
        return LevelKeypoints(
            np.concatenate(xys), np.concatenate(levels), np.concatenate(angles), np.concatenate(responses)
        )

    def detect_and_compute(self, gray: Image) -> tuple[NDArray[np.float32], NDArray[np.uint8]]:
        """``(points (N, 2) float32, descriptors (N, 32) uint8)``; ``N`` may be 0."""
        kp = self.detect(gray)
        if not len(kp):
            return np.zeros((0, 2), np.float32), np.zeros((0, 32), np.uint8)
        cv_kps = [
            cv2.KeyPoint(float(x), float(y), PATCH_SIZE * self.scale_factor ** int(lv), float(a), float(r), int(lv))
            for (x, y), lv, a, r in zip(kp.xy, kp.level, kp.angle, kp.response, strict=True)
        ]
        kept, desc = self._orb.compute(gray, cv_kps)
        if desc is None or not kept:
            return np.zeros((0, 2), np.float32), np.zeros((0, 32), np.uint8)
        points = np.asarray(cv2.KeyPoint.convert(kept), dtype=np.float32).reshape(-1, 2)
        return points, np.asarray(desc, dtype=np.uint8)
