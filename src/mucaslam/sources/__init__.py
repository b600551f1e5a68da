"""Data sources: every reader yields a :class:`~mucaslam.core.types.Dataset` of lazily loaded sequences.

:func:`open_dataset` picks the reader from what ``path`` is: a ROS 1 bag, a ROS 2 bag folder
(sqlite3 or mcap), an ``.mcap`` file, a folder of videos, an EuRoC folder, or the folder layout.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from mucaslam.core.errors import SourceError
from mucaslam.core.odometry import Odometry
from mucaslam.core.sequence import Dataset, Sequence
from mucaslam.core.types import Rig

BAG_SUFFIXES = (".bag", ".mcap", ".db3")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov", ".webm", ".m4v")


def detect_kind(path: Path) -> str:
    """One of ``bag``, ``video``, ``euroc``, ``folder`` for a path."""
    path = Path(path)
    if not path.exists():
        raise SourceError(f"{path} does not exist")
    if path.is_file():
        if path.suffix.lower() in BAG_SUFFIXES:
            return "bag"
        if path.suffix.lower() in VIDEO_SUFFIXES:
            return "video"
        raise SourceError(
            f"{path}: unknown file type {path.suffix!r}; expected a bag ({', '.join(BAG_SUFFIXES)}), "
            f"a video ({', '.join(VIDEO_SUFFIXES)}) or a folder"
        )
    if (path / "metadata.yaml").exists():
        return "bag"
    from mucaslam.sources.bagreader import bag_paths
    from mucaslam.sources.euroc import is_euroc

    subdirs = [d for d in path.iterdir() if d.is_dir()]
    if is_euroc(path) or any(is_euroc(d) for d in subdirs):
        return "euroc"
    from mucaslam.sources.folder import RIG_FILE, _is_sequence_dir

    # convert/synth output (rig.yaml + sequence folders) stays a folder dataset even with a bag lying beside it
    if (path / RIG_FILE).exists() and any(_is_sequence_dir(d, None) for d in subdirs):
        return "folder"
    if bag_paths(path):
        return "bag"
    # videos sit at <root>/<cam>.mp4 or <root>/<seq>/<cam>.mp4; never walk a whole image tree
    if any(f.suffix.lower() in VIDEO_SUFFIXES and f.is_file() for d in [path, *subdirs] for f in d.iterdir()):
        return "video"
    return "folder"


def open_dataset(path: Path, rig: Rig | None = None, **options: Any) -> Dataset:
    """Open any supported source. ``options`` go to the reader (topics, fps, ...)."""
    kind = detect_kind(Path(path))
    if kind == "bag":
        from mucaslam.sources.bagsplit import open_bag

        return open_bag(Path(path), rig=rig, **options)
    if kind == "video":
        from mucaslam.sources.video import open_video

        return open_video(Path(path), rig=rig, **options)
    if options:
        raise SourceError(f"options {sorted(options)} do not apply to a {kind} source ({path})")
    if kind == "euroc":
        from mucaslam.sources.euroc import open_euroc

        return open_euroc(Path(path), rig=rig)
    from mucaslam.sources.folder import open_folder

    return open_folder(Path(path), rig=rig)


def read_odometry(source: Path | str | Sequence, topic: str | None = None) -> Odometry:
    """Odometry of a TUM file, sequence folder, bag or sequence: :func:`mucaslam.sources.odometry.read_odometry`."""
    from mucaslam.sources.odometry import read_odometry as _read

    return _read(source, topic)


__all__ = ["detect_kind", "open_dataset", "read_odometry"]
