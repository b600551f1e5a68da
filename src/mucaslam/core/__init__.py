"""The floor every stage stands on: records, rigs, poses, sequences and their sync, configs, errors, atomic files.

Imports nothing else of mucaslam.
"""

from __future__ import annotations

from mucaslam.core.atomic import atomic_path, open_atomic, sha256_file, write_bytes_atomic, write_text_atomic
from mucaslam.core.config import add_arguments, build, from_namespace, opt, to_json, to_jsonable
from mucaslam.core.errors import (
    ConfigError,
    DatasetError,
    EvaluateError,
    ExportError,
    ImageDecodeError,
    LabelError,
    MissingExtraError,
    ModelError,
    MucaslamError,
    OutputError,
    RecorderError,
    RigError,
    RosError,
    SelectorError,
    SlamError,
    SourceError,
    SyncError,
    SynthError,
    TrainError,
)
from mucaslam.core.extras import require
from mucaslam.core.odometry import Drift, Odometry, drift, read_odometry_file
from mucaslam.core.poses import matrix_to_quat, pose_matrix, quat_to_matrix, read_tum, write_tum
from mucaslam.core.rig import default_rig, load_rig, save_rig
from mucaslam.core.sequence import (
    Dataset,
    Sequence,
    SyncConfig,
    SyncMode,
    SyncResult,
    all_frames,
    iter_framesets,
    synchronise,
)
from mucaslam.core.types import Camera, Choice, DistortionModel, FrameRef, FrameSet, Image, LabelRow, Rig, Score

__all__ = [
    "Camera",
    "Choice",
    "ConfigError",
    "Dataset",
    "DatasetError",
    "DistortionModel",
    "Drift",
    "EvaluateError",
    "ExportError",
    "FrameRef",
    "FrameSet",
    "Image",
    "ImageDecodeError",
    "LabelError",
    "LabelRow",
    "MissingExtraError",
    "ModelError",
    "MucaslamError",
    "Odometry",
    "OutputError",
    "RecorderError",
    "Rig",
    "RigError",
    "RosError",
    "Score",
    "SelectorError",
    "Sequence",
    "SlamError",
    "SourceError",
    "SyncConfig",
    "SyncError",
    "SyncMode",
    "SyncResult",
    "SynthError",
    "TrainError",
    "add_arguments",
    "all_frames",
    "atomic_path",
    "build",
    "default_rig",
    "drift",
    "from_namespace",
    "iter_framesets",
    "load_rig",
    "matrix_to_quat",
    "open_atomic",
    "opt",
    "pose_matrix",
    "quat_to_matrix",
    "read_odometry_file",
    "read_tum",
    "require",
    "save_rig",
    "sha256_file",
    "synchronise",
    "to_json",
    "to_jsonable",
    "write_bytes_atomic",
    "write_text_atomic",
    "write_tum",
]
