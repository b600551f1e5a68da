"""``mucaslam inspect``: what a source holds, how well it synchronises, and a contact sheet to look at."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from mucaslam.core.config import opt
from mucaslam.core.errors import ImageDecodeError, SourceError
from mucaslam.core.odometry import drift
from mucaslam.core.poses import read_tum
from mucaslam.core.sequence import Dataset, Sequence, SyncConfig
from mucaslam.core.types import FrameRef, Image
from mucaslam.sources.folder import FolderSequence
from mucaslam.sources.options import SourceConfig

log = logging.getLogger(__name__)


def _pick_frames(sequence: Sequence, columns: int) -> dict[str, dict[int, FrameRef]]:
    """Evenly spaced frames of every camera, gathered in ONE pass over the source (bags are read once)."""
    from mucaslam.core.sequence import all_frames

    wanted = {}
    for cam in sequence.rig.names:
        n = sequence.frame_count(cam)
        wanted[cam] = {int(v) for v in np.linspace(0, n - 1, columns).round()} if n else set()
    picked: dict[str, dict[int, FrameRef]] = {cam: {} for cam in sequence.rig.names}
    remaining = sum(len(w) for w in wanted.values())
    if remaining == 0:
        return picked
    for frame in all_frames(sequence):
        if frame.index in wanted.get(frame.camera, ()) and frame.index not in picked[frame.camera]:
            picked[frame.camera][frame.index] = frame
            remaining -= 1
            if remaining == 0:
                break
    return picked


def contact_sheet(sequence: Sequence, columns: int = 8, thumb_width: int = 200) -> Image:
    """``(rows*h, columns*w, 3)`` mosaic: one row per camera, evenly spaced frames.

    A camera without frames is a dark grey row; a frame that cannot be decoded is a red tile (and a
    counted warning), so one bad message does not hide the rest of the recording.
    """
    picked = _pick_frames(sequence, columns)
    rows = []
    bad = 0
    for cam in sequence.rig.names:
        cam_info = sequence.rig.camera(cam)
        th = max(1, round(thumb_width * cam_info.height / cam_info.width))
        tiles = []
        frames = [picked[cam][i] for i in sorted(picked[cam])]
        for k in range(columns):
            tile = np.full((th, thumb_width, 3), 40, np.uint8)
            if frames:
                frame = frames[min(len(frames) - 1, round(k * (len(frames) - 1) / max(1, columns - 1)))]
                try:
                    img = frame.load()
                except ImageDecodeError as err:
                    bad += 1
                    log.warning("contact sheet: %s", err)
                    img = np.zeros((th, thumb_width, 3), np.uint8)
                    img[:, :, 2] = 200
                if img.ndim == 2:
                    img = np.asarray(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR), np.uint8)
                tile = np.asarray(cv2.resize(img, (thumb_width, th), interpolation=cv2.INTER_AREA), np.uint8)
            tiles.append(tile)
        row = np.concatenate(tiles, axis=1)
        cv2.putText(row, cam, (6, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(row, cam, (6, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (0, 255, 255), 1, cv2.LINE_AA)
        rows.append(row)
    if bad:
        log.warning("contact sheet of %s: %d frame(s) could not be decoded (red tiles)", sequence.name, bad)
    return np.concatenate(rows, axis=0)


def describe(dataset: Dataset, sync: SyncConfig | None = None) -> list[str]:
    """Human-readable summary lines of a dataset (first line: ``N cameras``)."""
    rig = dataset.rig
    lines = [f"{len(rig)} cameras: {', '.join(rig.names)}", f"{len(dataset.sequences)} sequence(s)"]
    for name, seq in dataset.sequences.items():
        plan = seq.sync(sync)
        starts = [seq.timestamps(c)[0] for c in rig.names if seq.frame_count(c)]
        ends = [seq.timestamps(c)[-1] for c in rig.names if seq.frame_count(c)]
        span = (max(ends) - min(starts)) / 1e9 if starts else 0.0
        lines.append(f"sequence {name}: {len(plan.timestamps)} synchronised frame sets, {span:.2f} s")
        for cam in rig.names:
            lines.append(f"  {cam}: {seq.frame_count(cam)} frames, {seq.rate_hz(cam):.2f} Hz")
        lines += ["  " + line for line in plan.report.lines()]
        lines += ["  " + line for line in odometry_lines(seq)]
        lines += [f"  warning: {w}" for w in getattr(seq, "warnings", ())]  # what a reader repaired or found
    return lines


def odometry_lines(seq: Sequence) -> list[str]:
    """What the sequence's odometry holds and, with ``groundtruth_body.txt``, how far it drifts from it."""
    try:
        odometry = seq.odometry()
    except SourceError as err:
        return [f"odometry: unreadable: {err}"]
    if odometry is None:
        return ["odometry: none"]
    lines = [f"odometry: {odometry.origin}, {len(odometry)} poses, {odometry.rate_hz:.1f} Hz, "
             f"{odometry.duration_s:.2f} s, path {odometry.path_length_m:.2f} m"]
    gt_path = seq.groundtruth_path("body") if isinstance(seq, FolderSequence) else None
    if gt_path is None:
        return lines
    stamps, poses = read_tum(gt_path)
    try:
        d = drift(odometry, stamps, poses)
    except SourceError as err:
        return [*lines, f"odometry drift: not measured ({err})"]
    lines.append(f"odometry drift vs {gt_path.name} ({d.poses} poses, path {d.path_length_m:.2f} m): final position "
                 f"error {d.final_error_m:.3f} m = {d.final_error_pct:.2f} % of the path, heading "
                 f"{d.heading_error_deg:+.2f} deg, ATE {d.ate_rmse_m:.3f} m after SE(3) alignment, "
                 f"length ratio {d.length_ratio:.4f}")
    return lines


@dataclass(frozen=True)
class InspectConfig:
    """Which source to summarise, how to open and synchronise it, and where the contact sheets go."""

    dataset: Path = opt(Path("."), "bag, bag folder, .mcap, EuRoC, video folder or folder dataset", cli=False,
                        was=("source",))
    out: Path | None = opt(None, "contact-sheet PNG (or a folder for several sequences); None: no sheet", cli=False,
                           was=("sheet",))
    source: SourceConfig = opt(SourceConfig(), "how the source is opened (--rig, --topics, --fps)", cli=False,
                               was=("options",))
    sync: SyncConfig = opt(SyncConfig(), "how frame sets are formed (--mode, --tolerance-ms, ...)", cli=False)


def run(config: InspectConfig) -> Path | None:
    """Print the summary; write one contact sheet per sequence at ``config.out`` (a PNG path or folder);
    returns the last sheet written (None without one)."""
    dataset, out = config.source.open(config.dataset), config.out
    for line in describe(dataset, config.sync):
        print(line)
    if out is None:
        return None
    from mucaslam.sources.images import write_png

    written = None
    for name, seq in dataset.sequences.items():
        path = out if (out.suffix == ".png" and len(dataset.sequences) == 1) else Path(out) / f"contact_{name}.png"
        write_png(path, contact_sheet(seq))
        print(f"contact sheet: {path}")
        written = path
    return written
