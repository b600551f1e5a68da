"""Training labels: ORB features of a frame that survive matching to the camera's next frame and an F-RANSAC.

``run(config, dataset)`` labels a dataset into ``labels.parquet`` (resumable, chunked, local pool or Dask).
"""

from __future__ import annotations

from mucaslam.labels.orb import (
    Extractor,
    Features,
    LabelConfig,
    Matcher,
    count_good,
    count_pair,
    extract,
    labels_config,
)
from mucaslam.labels.stage import LabelRun, labels_file, run
from mucaslam.labels.table import NO_LABEL, SCHEMA, read_frame_table, read_labels, read_labels_table

__all__ = [
    "NO_LABEL",
    "SCHEMA",
    "Extractor",
    "Features",
    "LabelConfig",
    "LabelRun",
    "Matcher",
    "count_good",
    "count_pair",
    "extract",
    "labels_config",
    "labels_file",
    "read_frame_table",
    "read_labels",
    "read_labels_table",
    "run",
]
