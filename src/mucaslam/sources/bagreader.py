"""Opening ROS bags with ``rosbags`` and decoding their image messages (used by :mod:`mucaslam.sources.bag`).

Which paths are bags, an ``AnyReader`` whose opening errors name the repair command for the format,
and the FrameRef loader that deserialises one raw Image/CompressedImage message and decodes its pixels.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from mucaslam.core.errors import ImageDecodeError, SourceError
from mucaslam.core.types import Image
from mucaslam.sources.rosimage import message_to_image

BAG_FILE_SUFFIXES = (".bag", ".mcap", ".db3")


def is_bag(path: Path) -> bool:
    """A ROS 1 bag file, a bare ``.mcap``/``.db3`` file or a ROS 2 bag folder (with ``metadata.yaml``)."""
    path = Path(path)
    return (path.is_file() and path.suffix.lower() in BAG_FILE_SUFFIXES) or (path / "metadata.yaml").is_file()


def bag_paths(path: Path) -> list[Path]:
    """The bags a path holds: itself, or the bags directly inside a folder (sorted)."""
    path = Path(path)
    if is_bag(path):
        return [path]
    if path.is_dir():
        return sorted(p for p in path.iterdir() if is_bag(p) and not p.name.startswith("."))
    return []


def open_reader(path: Path) -> Any:
    """An open ``AnyReader``; opening errors become :class:`SourceError`."""
    from rosbags.highlevel import AnyReader, AnyReaderError
    from rosbags.rosbag1 import ReaderError as Reader1Error
    from rosbags.rosbag2 import ReaderError as Reader2Error
    from rosbags.typesys import Stores, get_typestore

    ros2 = path.suffix != ".bag"
    # ROS 2 bags without embedded definitions (old sqlite3) fall back to the standard message types
    default = get_typestore(Stores.LATEST) if ros2 else None
    try:
        reader = AnyReader([path], default_typestore=default)
        reader.open()
    except (AnyReaderError, Reader1Error, Reader2Error, FileNotFoundError, OSError, KeyError, ValueError) as err:
        raise SourceError(f"cannot open bag {path}: {err}; {_repair_hint(path)}") from err
    return reader


def _repair_hint(path: Path) -> str:
    if path.suffix == ".bag":
        return f"if the recording was interrupted, repair a copy with 'rosbag reindex {path.name}' (ROS 1)"
    if path.suffix == ".mcap":
        return f"if the file is truncated, recover it with 'mcap recover {path.name} -o fixed.mcap'"
    if path.is_dir():
        return f"check its metadata.yaml and storage files ('ros2 bag reindex {path}' rebuilds metadata.yaml)"
    return "expected a ROS 1 .bag, a ROS 2 bag folder with metadata.yaml, or an .mcap/.db3 file"


def close_quietly(reader: Any) -> None:
    with contextlib.suppress(Exception):  # at interpreter exit the reader may be half torn down
        reader.close()


@contextmanager
def reading(path: Path) -> Iterator[Any]:
    """An open reader for a `with` block, closed afterwards."""
    reader = open_reader(path)
    try:
        yield reader
    finally:
        reader.close()


@functools.cache
def _standard_typestore(ros2: bool) -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.LATEST if ros2 else Stores.ROS1_NOETIC)


def decode_message(raw: bytes, msgtype: str, ros2: bool, origin: str) -> Image:
    """Deserialise one raw Image/CompressedImage message and decode its pixels (the FrameRef loader)."""
    store = _standard_typestore(ros2)
    try:
        msg = store.deserialize_cdr(raw, msgtype) if ros2 else store.deserialize_ros1(raw, msgtype)
    except Exception as err:  # rosbags raises several unrelated types on malformed bytes
        raise ImageDecodeError(
            f"{origin}: cannot deserialise the {msgtype} message ({err}); the bag is damaged here"
        ) from err
    return message_to_image(msg, msgtype, origin)
