"""The package's exceptions: one base, one subclass per stage.

The CLI turns any :class:`MucaslamError` into one line and exit code 1; anything else is a bug and
keeps its traceback. Messages name the bad value and say what to do.
"""

from __future__ import annotations


class MucaslamError(Exception):
    """Base of every error mucaslam raises on purpose."""


class ConfigError(MucaslamError):
    """A configuration value is invalid."""


class RigError(MucaslamError):
    """A rig / calibration file is missing, malformed or inconsistent."""


class SourceError(MucaslamError):
    """A data source (folder, EuRoC, bag, video) cannot be read."""


class ImageDecodeError(SourceError):
    """One image (file or message) is corrupt, truncated or in an unknown encoding."""


class SyncError(MucaslamError):
    """Timestamps cannot be synchronised (backwards, duplicate, no overlap)."""


class SynthError(MucaslamError):
    """The synthetic data generator failed (renderer missing, bad preset)."""


class LabelError(MucaslamError):
    """Labelling failed or a label file is malformed."""


class ChoicesError(MucaslamError):
    """A choices file (``mucaslam select`` output) is missing or malformed."""


class DatasetError(MucaslamError):
    """The training dataset cannot be assembled (no labels, empty split)."""


class ModelError(MucaslamError):
    """A model preset, checkpoint or weight file is unknown or invalid."""


class TrainError(MucaslamError):
    """Training cannot start or resume."""


class EvaluateError(MucaslamError):
    """Evaluation inputs are inconsistent."""


class SelectorError(MucaslamError):
    """The selector cannot score a frame set or a policy is misconfigured."""


class ExportError(MucaslamError):
    """ONNX export or its parity check failed."""


class SlamError(MucaslamError):
    """The SLAM integration failed (vocabulary, worker, settings)."""


class FusionError(SlamError):
    """The odometry + SLAM fusion cannot run on its inputs (lengths, stamps, unknown cameras, degenerate poses)."""


class RosError(MucaslamError):
    """The ROS integration failed (no ROS, no master, bad topic)."""


class RecorderError(MucaslamError):
    """A Rerun recording target cannot be opened or written, or its inputs cannot be read."""


class OutputError(MucaslamError):
    """An output cannot be written safely: another run holds it, it aliases an input, it resolves outside its
    folder, or another stage owns it."""


class MissingExtraError(MucaslamError):
    """An optional dependency is not installed; the message names the extra to install."""

    def __init__(self, extra: str, module: str, purpose: str) -> None:
        self.extra = extra
        self.module = module
        super().__init__(
            f"{purpose} needs the Python module '{module}', which is not installed: "
            f"pip install 'mucaslam[{extra}]'"
        )
