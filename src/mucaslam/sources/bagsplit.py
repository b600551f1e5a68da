"""ROS 1 split bags (``rosbag record --split``: ``run_0.bag``, ``run_1.bag``, ...) read as one sequence.

:func:`split_groups` groups a folder's bags by name: ``<stem>_<k>.bag`` files with the same stem (two or
more) are parts of one recording, in the order of ``k``. :class:`JoinedBagSequence` chains the parts'
:class:`~mucaslam.sources.bag.BagSequence` objects: each camera's timestamps are the parts' stamps one
after the other and frame indices run on across parts, so "the next frame of the same camera" crosses a
file boundary like any other frame. Parts whose stamps overlap are not one split recording; the caller
then keeps them as separate sequences (:func:`join_parts` returns None).
"""

from __future__ import annotations

import dataclasses
import logging
import re
from collections.abc import Iterator, Mapping
from collections.abc import Sequence as Seq
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.errors import SourceError
from mucaslam.core.odometry import Odometry
from mucaslam.core.sequence import Dataset, Sequence
from mucaslam.core.types import FrameRef, Rig
from mucaslam.sources.bag import BagSequence, index_bag
from mucaslam.sources.bagreader import bag_paths

log = logging.getLogger(__name__)

_SPLIT = re.compile(r"^(?P<stem>.+)_(?P<part>\d+)$")


def split_groups(bags: Seq[Path]) -> list[tuple[str, list[Path]]]:
    """``(sequence name, files)`` per recording: split ROS 1 parts together (by part number), others alone."""
    parts: dict[str, list[tuple[int, Path]]] = {}
    for bag in bags:
        m = _SPLIT.match(bag.stem) if bag.suffix == ".bag" and bag.is_file() else None
        if m:
            parts.setdefault(m["stem"], []).append((int(m["part"]), bag))
    groups: list[tuple[str, list[Path]]] = []
    joined: set[Path] = set()
    for bag in bags:
        m = _SPLIT.match(bag.stem) if bag.suffix == ".bag" and bag.is_file() else None
        if m and len(parts[m["stem"]]) > 1:
            if bag in joined:
                continue
            members = sorted(parts[m["stem"]])
            numbers = [k for k, _ in members]
            if numbers != list(range(numbers[0], numbers[0] + len(numbers))):
                log.warning("split bag %s: parts %s are not consecutive; the missing ones show up as gaps",
                            m["stem"], numbers)
            groups.append((m["stem"], [p for _, p in members]))
            joined.update(p for _, p in members)
        else:
            groups.append((bag.stem if bag.is_file() else bag.name, [bag]))
    return groups


class JoinedBagSequence(Sequence):
    """Several :class:`BagSequence` parts of one recording, one after the other in time."""

    def __init__(self, name: str, parts: Seq[BagSequence]) -> None:
        if len(parts) < 2:
            raise SourceError(f"split bag {name}: a joined sequence needs two or more parts, got {len(parts)}")
        self.name = name
        self.parts = list(parts)
        self.rig = self.parts[0].rig
        self.path = self.parts[0].path
        self.warnings = [w for p in self.parts for w in p.warnings]
        self._offsets: dict[str, NDArray[np.int64]] = {}
        self._stamps: dict[str, NDArray[np.int64]] = {}
        for cam in self.rig.names:
            per_part = [p.timestamps(cam) if cam in p.index else np.zeros(0, np.int64) for p in self.parts]
            self._stamps[cam] = np.concatenate(per_part).astype(np.int64)
            self._offsets[cam] = np.cumsum([0, *(len(s) for s in per_part)]).astype(np.int64)


    def source_files(self) -> tuple[Path, ...]:
        return tuple(f for part in self.parts for f in part.source_files())

    def own_odometry(self) -> Odometry | None:
        """The parts' odometry one after the other (None when no part has any)."""
        found = [o for o in (p.odometry() for p in self.parts) if o is not None]
        if not found:
            return None
        return Odometry(np.concatenate([o.stamps_ns for o in found]), np.concatenate([o.poses for o in found]),
                        origin=" + ".join(o.origin for o in found))

    def in_time_order(self) -> bool:
        """True when every camera's stamps increase across the part boundaries (a real split recording)."""
        return all(bool(np.all(np.diff(s) > 0)) for s in self._stamps.values())

    def timestamps(self, camera: str) -> NDArray[np.int64]:
        if camera not in self._stamps:
            raise SourceError(f"split bag {self.name} has no camera {camera!r}; cameras are {sorted(self._stamps)}")
        return self._stamps[camera]

    def _shift(self, ref: FrameRef, part: int) -> FrameRef:
        return dataclasses.replace(ref, index=ref.index + int(self._offsets[ref.camera][part]))

    def frame(self, camera: str, index: int) -> FrameRef:
        """Random access across parts (see :meth:`BagSequence.frame`)."""
        self.timestamps(camera)  # names the cameras when this one is unknown
        offsets = self._offsets[camera]
        if not 0 <= index < int(offsets[-1]):
            raise SourceError(f"split bag {self.name}: camera {camera} has {int(offsets[-1])} frames, no frame {index}")
        part = int(np.searchsorted(offsets, index, side="right")) - 1
        return self._shift(self.parts[part].frame(camera, index - int(offsets[part])), part)

    def frames(self, camera: str) -> Iterator[FrameRef]:
        self.timestamps(camera)
        for k, part in enumerate(self.parts):
            if camera in part.index:
                for ref in part.frames(camera):
                    yield self._shift(ref, k)

    def iter_all_frames(self) -> Iterator[FrameRef]:
        """Every camera's frames, one pass per part file, parts in time order."""
        for k, part in enumerate(self.parts):
            for ref in part.iter_all_frames():
                yield self._shift(ref, k)

    def close(self) -> None:
        for part in self.parts:
            part.close()


def join_parts(name: str, parts: Seq[BagSequence]) -> JoinedBagSequence | None:
    """The parts as one sequence, or None when their stamps overlap (then they are not one split recording)."""
    joined = JoinedBagSequence(name, parts)
    if joined.in_time_order():
        log.info("split bag %s: %d parts joined into one sequence", name, len(parts))
        return joined
    log.warning("bags %s are named like split parts but their stamps overlap; they stay separate sequences",
                [p.path.name for p in parts])
    return None


def open_bag(path: Path, rig: Rig | None = None, topics: Mapping[str, str] | None = None,
             odometry_topic: str | None = None) -> Dataset:
    """Open one bag (one sequence) or a folder of bags (one sequence each, sharing the first bag's rig).

    ROS 1 split parts in a folder (``run_0.bag``, ``run_1.bag``, ...) become one sequence ``run``
    (:func:`split_groups`, :class:`JoinedBagSequence`).
    """
    path = Path(path)
    bags = bag_paths(path)
    if not bags:
        raise SourceError(f"{path}: no bag found (a .bag, .mcap or .db3 file, or a folder with metadata.yaml)")
    groups = split_groups(bags)
    first = index_bag(groups[0][1][0], rig, topics, odometry_topic)
    mapping = {c: first.index[c].topic for c in first.rig.names}
    seqs: dict[str, Sequence] = {}
    for name, files in groups:
        parts = [first if f == first.path else index_bag(f, first.rig, mapping, odometry_topic) for f in files]
        joined = join_parts(name, parts) if len(parts) > 1 else None
        for seq in [joined] if joined is not None else parts:
            if seq.name in seqs:
                raise SourceError(f"{path}: two bags are both named {seq.name!r}; rename one")
            seqs[seq.name] = seq
    return Dataset(rig=first.rig, sequences=seqs, root=path)


__all__ = ["JoinedBagSequence", "join_parts", "open_bag", "split_groups"]
