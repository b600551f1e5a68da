"""The EuRoC / ASL layout: ``<seq>/mav0/camN/data.csv`` + ``data/*.png`` + ``sensor.yaml``.

``T_BS`` of each camera's ``sensor.yaml`` is its pose in the body (IMU) frame, which becomes the rig's
``T_body_cam``. A root holding several EuRoC sequences (each with its own ``mav0``) is one dataset.
"""

from __future__ import annotations

import csv
import functools
import logging
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from mucaslam.core.errors import RigError, SourceError
from mucaslam.core.odometry import Odometry, read_odometry_file
from mucaslam.core.rig import rig_from_dict, yaml_problem
from mucaslam.core.sequence import Dataset, Sequence, check_increasing
from mucaslam.core.types import FrameRef, Rig
from mucaslam.sources.images import read_image

log = logging.getLogger(__name__)

_DIST = {"radial-tangential": "radtan", "radtan": "radtan", "equidistant": "equidistant", "fisheye": "equidistant"}


def is_euroc(path: Path) -> bool:
    return (Path(path) / "mav0").is_dir()


def _camera_dirs(mav0: Path) -> list[Path]:
    return sorted(d for d in mav0.iterdir() if d.is_dir() and d.name.startswith("cam") and (d / "data.csv").exists())


def _read_sensor(cam_dir: Path) -> dict[str, Any]:
    path = cam_dir / "sensor.yaml"
    try:
        text = path.read_text(encoding="utf-8")
        # OpenCV-style files start with '%YAML:1.0', which is not a YAML directive PyYAML accepts: made a
        # comment, so the parser's line numbers stay those of the file
        data = yaml.safe_load("#" + text if text.startswith("%YAML:") else text)
    except (OSError, UnicodeDecodeError) as err:
        raise RigError(f"cannot read EuRoC camera calibration {path}: {err}") from err
    except yaml.YAMLError as err:
        raise RigError(f"EuRoC camera calibration {path} is not valid YAML ({yaml_problem(err)})") from err
    try:
        T = data["T_BS"]["data"] if isinstance(data["T_BS"], dict) else data["T_BS"]
        return {
            "name": cam_dir.name,
            "resolution": data["resolution"],
            "intrinsics": data["intrinsics"],
            "distortion_model": _DIST.get(str(data.get("distortion_model", "radtan")), data.get("distortion_model")),
            "distortion": data.get("distortion_coefficients", []),
            "T_body_cam": np.asarray(T, dtype=np.float64).reshape(4, 4),
            "rate_hz": data.get("rate_hz"),
        }
    except (KeyError, TypeError, ValueError) as err:
        raise RigError(f"{path}: missing or malformed key ({err}); needs T_BS, resolution, intrinsics") from err


def euroc_rig(seq_root: Path) -> Rig:
    mav0 = Path(seq_root) / "mav0"
    cams = [_read_sensor(d) for d in _camera_dirs(mav0)]
    if not cams:
        raise SourceError(f"{mav0}: no camN/data.csv found")
    return rig_from_dict({"name": Path(seq_root).name, "cameras": cams}, where=str(mav0))


class EurocSequence(Sequence):
    def __init__(self, root: Path, rig: Rig) -> None:
        self.root = Path(root)
        self.name = self.root.name
        self.rig = rig

    def source_files(self) -> tuple[Path, ...]:
        """Frame images plus each camera's ``data.csv`` and ``sensor.yaml`` (stamps and calibration)."""
        extra = [self.root / "mav0" / c / n for c in self.rig.names for n in ("data.csv", "sensor.yaml")]
        return tuple(sorted({*super().source_files(), *(p for p in extra if p.is_file())}))

    def own_odometry(self) -> Odometry | None:
        """``<sequence>/odometry.txt`` or ``<sequence>/mav0/odometry.txt`` (TUM ``T_odom_body``) when present."""
        for path in (self.root / "odometry.txt", self.root / "mav0" / "odometry.txt"):
            if path.is_file():
                return read_odometry_file(path)
        return None

    @functools.cache  # noqa: B019
    def _index(self, camera: str) -> tuple[NDArray[np.int64], tuple[Path, ...]]:
        cam_dir = self.root / "mav0" / camera
        csv_path = cam_dir / "data.csv"
        if not csv_path.exists():
            log.warning("sequence %s has no %s: camera %s is a gap throughout", self.name, csv_path, camera)
            return np.zeros(0, dtype=np.int64), ()
        stamps: list[int] = []
        paths: list[Path] = []
        with open(csv_path, newline="", encoding="utf-8") as fh:
            try:
                rows = list(csv.reader(fh))
            except UnicodeDecodeError as err:
                raise SourceError(f"{csv_path}: not UTF-8 text (byte {err.start}); expected lines "
                                  "'timestamp_ns,filename'") from err
            for lineno, row in enumerate(rows, 1):
                if not row or row[0].lstrip().startswith("#"):
                    continue
                if len(row) < 2:
                    raise SourceError(f"{csv_path}:{lineno}: expected 'timestamp_ns,filename', got {row}")
                try:
                    stamps.append(int(row[0].strip()))
                except ValueError as err:
                    raise SourceError(f"{csv_path}:{lineno}: bad timestamp {row[0]!r}") from err
                paths.append(cam_dir / "data" / row[1].strip())
        arr = np.asarray(stamps, dtype=np.int64)
        check_increasing(camera, arr, str(csv_path))
        return arr, tuple(paths)

    def timestamps(self, camera: str) -> NDArray[np.int64]:
        return self._index(camera)[0]

    def frame(self, camera: str, index: int) -> FrameRef:
        stamps, paths = self._index(camera)
        path = paths[index]
        return FrameRef(camera, int(stamps[index]), index, str(path), functools.partial(read_image, path))

    def frames(self, camera: str) -> Iterator[FrameRef]:
        for i in range(len(self._index(camera)[1])):
            yield self.frame(camera, i)


def open_euroc(root: Path, rig: Rig | None = None) -> Dataset:
    """One EuRoC sequence (``root/mav0``) or a folder of them."""
    root = Path(root)
    seq_roots = [root] if is_euroc(root) else sorted(d for d in root.iterdir() if d.is_dir() and is_euroc(d))
    if not seq_roots:
        raise SourceError(f"{root}: no EuRoC sequence (a folder with mav0/camN/data.csv)")
    rig = rig or euroc_rig(seq_roots[0])
    return Dataset(rig=rig, sequences={s.name: EurocSequence(s, rig) for s in seq_roots}, root=root)
