"""``mucaslam convert``: any source to the folder layout plus ``rig.yaml``; a rerun resumes."""

from __future__ import annotations

import logging
from pathlib import Path

from tqdm import tqdm

from mucaslam.core.errors import ImageDecodeError
from mucaslam.core.sequence import Dataset, all_frames
from mucaslam.sources.folder import FolderWriter

log = logging.getLogger(__name__)


def run(dataset: Dataset, out: Path, progress: bool = True) -> Path:
    """Write every frame of every sequence as ``out/<seq>/<cam>/<timestamp_ns>.png``; existing files are kept."""
    writer = FolderWriter(out, dataset.rig)
    for name, seq in dataset.sequences.items():
        total = sum(seq.frame_count(c) for c in dataset.rig.names)
        written = skipped = undecodable = 0
        with tqdm(total=total, desc=f"convert {name}", unit="frame", disable=not progress) as bar:
            for frame in all_frames(seq):
                bar.update(1)
                if writer.exists(name, frame.camera, frame.timestamp_ns):
                    skipped += 1
                    continue
                try:
                    image = frame.load()
                except ImageDecodeError as err:  # one damaged message must not stop a long conversion
                    undecodable += 1
                    log.warning("%s; not written (a gap in the output)", err)
                    continue
                writer.write(name, frame.camera, frame.timestamp_ns, image)
                written += 1
        log.info("sequence %s: %d frames written, %d already there", name, written, skipped)
        if undecodable:
            log.warning("sequence %s: %d frame(s) could not be decoded and are gaps in %s (see above)",
                        name, undecodable, out)
    return Path(out)
