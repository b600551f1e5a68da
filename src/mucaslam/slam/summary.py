"""The SLAM run's summaries (``mucaslam slam``): their one reader and writer.

Two files, both JSON objects:

- ``OUT/<label>/summary.json``, one stream: the resolved config, frame count, wall ``seconds`` and ``slam_cpu_s``,
  crashes and map resets, per-stream metrics, ``initialisation`` and ``warnings``, and with odometry the ``fusion``
  block (see docs/fusion.md, "Outputs");
- ``OUT/summary.json``, every stream run into OUT: ``{"runs": {label: <that stream's summary>}}``.

Every error is a :class:`~mucaslam.core.errors.SlamError` naming the file.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from mucaslam.core.errors import SlamError

SUMMARY_NAME = "summary.json"


def summary_path(folder: Path) -> Path:
    """The summary of a stream folder (``OUT/<label>``) or of a run folder (``OUT``)."""
    return Path(folder) / SUMMARY_NAME


def read_summary(path: Path) -> dict[str, Any]:
    """A summary file as a dict; a clear error when it is missing, not JSON or not an object."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError as err:
        raise SlamError(f"no SLAM summary at {path}: run 'mucaslam slam' into {path.parent.parent} first") from err
    except (OSError, ValueError) as err:
        raise SlamError(f"cannot read the SLAM summary {path} ({err}): rerun the stream with --overwrite") from err
    if not isinstance(data, dict):
        raise SlamError(f"the SLAM summary {path} is not a JSON object: rerun the stream with --overwrite")
    return data


def write_summary(path: Path, data: dict[str, Any]) -> Path:
    """Write a summary atomically; returns ``path``."""
    from mucaslam.core.atomic import write_text_atomic

    write_text_atomic(Path(path), json.dumps(data, indent=2))
    return Path(path)


def read_runs(path: Path) -> dict[str, dict[str, Any]]:
    """The streams of a run folder's ``summary.json``, by label."""
    runs = read_summary(path).get("runs")
    if not isinstance(runs, dict):
        raise SlamError(f"{path} has no 'runs' object: it is a stream's summary, not a run folder's")
    return runs


def merge_summary(out: Path, label: str, result: dict[str, Any]) -> Path:
    """Add one stream's result to ``out/summary.json`` (the runs made into one output folder); returns that file.

    A run folder summary that cannot be read is started afresh: each stream's own summary still holds its result."""
    path = summary_path(out)
    merged: dict[str, Any] = {}
    if path.exists():
        try:
            merged = read_summary(path)
        except SlamError:
            merged = {}
    merged.setdefault("runs", {})[label] = result
    return write_summary(path, merged)
