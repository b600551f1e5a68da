"""``mucaslam inspect``: what a source holds, how well it synchronises, and a contact sheet to look at."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import cv2
import numpy as np

from mucaslam.sources.options import add_source_arguments, source_from_args
from mucaslam.sources.sync import SyncConfig
from mucaslam.types import Dataset, Image, Sequence

log = logging.getLogger(__name__)


def contact_sheet(sequence: Sequence, columns: int = 8, thumb_width: int = 200) -> Image:
    """``(rows*h, columns*w, 3)`` mosaic: one row per camera, evenly spaced frames; gaps are dark grey."""
    rows = []
    for cam in sequence.rig.names:
        n = sequence.frame_count(cam)
        cam_info = sequence.rig.camera(cam)
        th = max(1, round(thumb_width * cam_info.height / cam_info.width))
        tiles = []
        picks = [int(v) for v in np.linspace(0, n - 1, columns).round()] if n else []
        frames = {}
        if n:
            wanted = set(int(p) for p in picks)
            for f in sequence.frames(cam):
                if f.index in wanted:
                    frames[f.index] = f
                if f.index >= max(wanted):
                    break
        for k in range(columns):
            tile = np.full((th, thumb_width, 3), 40, np.uint8)
            if n:
                img = frames[picks[k]].load()
                if img.ndim == 2:
                    img = np.asarray(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR), np.uint8)
                tile = np.asarray(cv2.resize(img, (thumb_width, th), interpolation=cv2.INTER_AREA), np.uint8)
            tiles.append(tile)
        row = np.concatenate(tiles, axis=1)
        cv2.putText(row, cam, (6, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(row, cam, (6, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (0, 255, 255), 1, cv2.LINE_AA)
        rows.append(row)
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
    return lines


def run(
    source: Path, out: Path | None = None, sync: SyncConfig | None = None, dataset: Dataset | None = None
) -> Path | None:
    """Print the summary; write one contact sheet per sequence beside ``out`` (a PNG path or folder)."""
    if dataset is None:
        from mucaslam.sources import open_dataset

        dataset = open_dataset(source)
    for line in describe(dataset, sync):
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


def add_cli(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("source", type=Path, help="bag, bag folder, .mcap, EuRoC, video folder or folder dataset")
    parser.add_argument("--sheet", type=Path, default=Path("contact_sheet.png"),
                        help="contact-sheet PNG (or a folder for several sequences); 'none' to skip")
    add_source_arguments(parser)


def cli(args: argparse.Namespace) -> int:
    source_cfg, sync_cfg = source_from_args(args)
    dataset = source_cfg.open(args.source)
    sheet = None if str(args.sheet).lower() == "none" else args.sheet
    run(args.source, sheet, sync_cfg, dataset=dataset)
    return 0
