"""Wheel odometry from any source: a TUM file, a sequence of a dataset, or ``nav_msgs/Odometry`` in a ROS bag.

:func:`read_odometry` is the one entry point: a TUM file (``t x y z qx qy qz qw``), a sequence folder
holding ``odometry.txt``, a bag (ROS 1 ``.bag``, ROS 2 folder, ``.mcap``/``.db3``) or an open
:class:`~mucaslam.core.sequence.Sequence`. In a bag the single ``nav_msgs/Odometry`` topic is found by
itself; with several, name one (``topic=``, ``--odometry-topic``). Each message gives one body pose
``T_odom_body`` (``pose.pose``) at its header stamp (the bag's receive time where the stamp is zero).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from mucaslam.core.errors import SourceError
from mucaslam.core.odometry import Odometry, read_odometry_file
from mucaslam.core.poses import pose_matrix
from mucaslam.core.sequence import Dataset, Sequence
from mucaslam.sources.bagreader import is_bag, reading
from mucaslam.sources.folder import ODOMETRY_FILE

log = logging.getLogger(__name__)

ODOMETRY_TYPE = "nav_msgs/msg/Odometry"


def odometry_topic(path: Path, kinds: Mapping[str, str | None], topic: str | None) -> str | None:
    """The bag's odometry topic: ``topic`` (checked), else the only ``nav_msgs/Odometry`` topic, else None."""
    found = sorted(t for t, k in kinds.items() if k == ODOMETRY_TYPE)
    if topic is not None:
        if topic not in kinds:
            raise SourceError(f"bag {path}: odometry topic {topic} is not in the bag; nav_msgs/Odometry topics are "
                              f"{', '.join(found) or 'none'}; fix --odometry-topic")
        if kinds[topic] != ODOMETRY_TYPE:
            raise SourceError(f"bag {path}: topic {topic} is a {kinds[topic]}, not a {ODOMETRY_TYPE}")
        return topic
    if len(found) > 1:
        raise SourceError(f"bag {path} has several nav_msgs/Odometry topics ({', '.join(found)}); "
                          "pick one with --odometry-topic")
    return found[0] if found else None


def _pose_of(msg: Any) -> np.ndarray:
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    return pose_matrix(np.array([p.x, p.y, p.z]), np.array([q.x, q.y, q.z, q.w]))


def read_bag_odometry(path: Path, topic: str | None = None) -> Odometry | None:
    """The odometry of one bag, or None when it has no ``nav_msgs/Odometry`` topic (and none was named)."""
    path = Path(path)
    with reading(path) as reader:
        kinds = {name: info.msgtype for name, info in reader.topics.items()}
        chosen = odometry_topic(path, kinds, topic)
        if chosen is None:
            return None
        stamps: list[int] = []
        poses: list[np.ndarray] = []
        conns = [c for c in reader.connections if c.topic == chosen]
        for conn, log_time, raw in reader.messages(connections=conns):
            try:
                msg = reader.deserialize(raw, conn.msgtype)
            except Exception as err:  # rosbags raises several unrelated types on malformed bytes
                raise SourceError(f"{path}:{chosen}@{log_time}: cannot deserialise the odometry message ({err}); "
                                  "the bag is damaged here") from err
            stamp = int(msg.header.stamp.sec) * 10**9 + int(msg.header.stamp.nanosec)
            stamps.append(stamp if stamp else int(log_time))
            poses.append(_pose_of(msg))
    if not stamps:
        raise SourceError(f"bag {path}: odometry topic {chosen} holds no messages")
    arr = np.asarray(stamps, dtype=np.int64)
    order = np.argsort(arr, kind="stable")
    keep = np.ones(len(arr), dtype=bool)
    keep[1:] = arr[order][1:] != arr[order][:-1]
    if not keep.all() or not np.all(order == np.arange(len(arr))):
        log.warning("%s: %s had %d repeated and some out-of-order stamps; kept the first of each, sorted",
                    path.name, chosen, int((~keep).sum()))
    pose_arr = np.stack(poses)[order][keep]
    return Odometry(arr[order][keep], pose_arr, origin=f"{path}:{chosen}")


def read_odometry(source: Path | str | Sequence, topic: str | None = None) -> Odometry:
    """Odometry from a TUM file, a sequence folder with ``odometry.txt``, a bag, or an open sequence."""
    if isinstance(source, Sequence):
        odometry = source.odometry()
        if odometry is None:
            raise SourceError(f"sequence {source.name} has no odometry; give a TUM file (--odometry FILE)")
        return odometry
    path = Path(source)
    if not path.exists():
        raise SourceError(f"odometry source {path} does not exist")
    if is_bag(path):
        found = read_bag_odometry(path, topic)
        if found is None:
            raise SourceError(f"bag {path} has no {ODOMETRY_TYPE} topic")
        return found
    if path.is_dir():
        path = path / ODOMETRY_FILE
        if not path.is_file():
            raise SourceError(f"{path.parent} has no {ODOMETRY_FILE} (TUM body poses T_odom_body)")
    return read_odometry_file(path)


def attach_odometry(dataset: Dataset, path: Path) -> None:
    """Make the TUM file ``path`` the odometry of the dataset's sequence: its only one, or the one whose
    folder name is the file's parent folder (``seq1/odometry.txt``)."""
    path = Path(path)
    names = sorted(dataset.sequences)
    if len(names) == 1:
        target = names[0]
    elif path.parent.name in dataset.sequences:
        target = path.parent.name
    else:
        raise SourceError(f"--odometry {path}: the source has sequences {names}; put the file in a folder named "
                          "after its sequence (seq1/odometry.txt) or open one sequence")
    dataset.sequence(target).use_odometry_file(path)
