"""Dataset.digest: the content fingerprint every stage's up-to-date check uses for its input frames."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

from mucaslam.core.rig import default_rig, save_rig
from mucaslam.sources import open_dataset
from mucaslam.sources.folder import FolderWriter
from rosbag_writer import CamSpec, write_bag


def _folder(root: Path) -> list[Path]:
    writer = FolderWriter(root, default_rig(2, width=32, height=24))
    rng = np.random.default_rng(0)
    return [writer.write("seq1", f"cam{c}", 10**9 + k * 50_000_000, rng.integers(0, 255, (24, 32), np.uint8))
            for c in range(2) for k in range(3)]


def test_folder_digest_sees_replaced_pixels_deleted_frames_and_the_rig(tmp_path: Path) -> None:
    frames = _folder(tmp_path)
    first = open_dataset(tmp_path).digest()
    assert open_dataset(tmp_path).digest() == first
    before = frames[0].stat()
    frames[0].write_bytes(frames[1].read_bytes())  # other pixels, same name
    os.utime(frames[0], ns=(before.st_atime_ns, before.st_mtime_ns))
    replaced = open_dataset(tmp_path).digest()
    assert replaced != first
    frames[2].unlink()
    assert open_dataset(tmp_path).digest() not in (first, replaced)
    ds = open_dataset(tmp_path)
    assert ds.digest(["seq1"]) == ds.digest()
    cams = tuple(dataclasses.replace(c, fx=c.fx + 1.0) for c in ds.rig.cameras)  # other intrinsics
    save_rig(dataclasses.replace(ds.rig, cameras=cams), tmp_path / "rig.yaml")
    assert open_dataset(tmp_path).digest() != ds.digest()


def test_bag_digest_covers_the_bag_file(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "a.bag", "ros1", [CamSpec("cam0"), CamSpec("cam1")], n_frames=3)
    ds = open_dataset(bag)
    assert ds.sequence(next(iter(ds.sequences))).source_files() == (bag,)
    first = ds.digest()
    other = write_bag(tmp_path / "b.bag", "ros1", [CamSpec("cam0"), CamSpec("cam1")], n_frames=4)
    os.replace(other, bag)
    assert open_dataset(bag).digest() != first
