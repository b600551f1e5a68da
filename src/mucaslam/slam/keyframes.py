"""Each ORB-SLAM3 map's keyframes as its bundle adjustment left them (``trajectories/<instance>/maps``).

The pose a track call returns is ORB-SLAM3's first estimate of that frame and is never corrected; a map's
keyframes keep being optimised while the map lives. pyorbslam3 gives out a monocular map's optimised poses only
as a keyframe file of the active map, so each worker writes one when its map stops tracking and, for a map still
tracking at the end, one then: ``map_<frame index>_<pid>.txt``, TUM (``t x y z qx qy qz qw``, seconds,
``T_map_cam``), written by ORB-SLAM3's ``SaveKeyFrameTrajectoryTUM``. The frame index is the stream position of
the first frame the map did not track (one past the last fed frame for the end-of-run file); a map written again
later, after a relocalisation, supersedes its earlier file. On the route renders these keyframes err about half as
much as the per-frame poses between the same two frames (``experiments/fusion_ceiling.py``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.errors import SlamError, SourceError
from mucaslam.core.poses import read_tum
from mucaslam.slam.outputs import snap_stamps

MAPS_DIR = "maps"  # per instance, under the stream's trajectories/<instance>/


def snapshot_path(folder: Path, index: int, pid: int) -> Path:
    """Where a worker writes the keyframes of the map that stops tracking at stream position ``index`` (one past the
    last fed frame at the end of the run)."""
    return Path(folder) / f"map_{int(index):07d}_{int(pid)}.txt"


@dataclass(frozen=True)
class MapSnapshot:
    """One map's keyframes at the moment they were written."""

    path: Path
    index: int  # stream position the file was written at (later files supersede earlier ones)
    stamps_ns: NDArray[np.int64]  # keyframe stamps snapped to the frame sets' stamps
    poses_wc: NDArray[np.float64]  # (K, 4, 4) T_map_cam


def read_snapshots(folder: Path, frame_stamps_ns: NDArray[np.int64]) -> list[MapSnapshot]:
    """The map files under ``folder``, oldest first, stamps snapped to the nearest frame-set stamp (ORB-SLAM3
    writes seconds with 6 decimals; :func:`~mucaslam.slam.outputs.snap_stamps`); keyframes further than its
    :data:`~mucaslam.slam.outputs.SNAP_NS` (1 ms) from every frame set are an error."""
    stamps = np.sort(np.asarray(frame_stamps_ns, dtype=np.int64))
    if not len(stamps):
        raise SlamError("reading keyframe files needs the stream's frame-set stamps (none given)")
    out = []
    for path in sorted(Path(folder).glob("map_*.txt")):
        try:
            index = int(path.stem.split("_")[1])
            ns, poses = read_tum(path)
        except (ValueError, IndexError, SourceError) as err:
            raise SlamError(f"{path}: not a keyframe file written by a SLAM worker ({err})") from err
        if not len(ns):
            continue  # a map without keyframes (ORB-SLAM3 writes the file all the same)
        near = snap_stamps(ns, stamps)
        if not np.isin(near, stamps).all():
            raise SlamError(f"{path}: keyframe stamps are not those of the stream's frame sets")
        out.append(MapSnapshot(path, index, near, poses))
    return sorted(out, key=lambda s: s.index)
