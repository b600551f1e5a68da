"""``mucaslam convert``: any source to the folder layout plus ``rig.yaml``; a rerun resumes.

The output remembers its source by content: while it is written, ``<out>/.convert-source.json`` holds the
digest of every source file and the rig (:meth:`mucaslam.core.sequence.Dataset.digest`); when it is
complete, ``<out>/stamp.json`` (:class:`mucaslam.core.stamps.Stamp`) records that digest and every frame
written. Converting another source into the same folder is refused (it would mix two recordings, or keep
the first one's pixels under the second one's name); the same source resumes, trusting the frames already
there only when this source's own interrupted run wrote them. In a folder that no record vouches for,
every frame already there is compared with the source and rewritten when it differs.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mucaslam.core.atomic import clean_stale_temps, write_text_atomic
from mucaslam.core.config import opt
from mucaslam.core.errors import ImageDecodeError, SourceError
from mucaslam.core.outputs import output_lock, refuse_folder_aliases
from mucaslam.core.progress import progress_bar
from mucaslam.core.sequence import Dataset, all_frames
from mucaslam.core.stamps import Stamp
from mucaslam.sources.folder import RIG_FILE, FolderWriter
from mucaslam.sources.images import read_image
from mucaslam.sources.options import SourceConfig

log = logging.getLogger(__name__)

STAGE = "convert"
IN_PROGRESS = ".convert-source.json"


def _refuse(out: Path, origin: object) -> SourceError:
    return SourceError(f"{out} already holds a conversion of another source ({origin}); choose another output "
                       f"folder or delete {out}")


def _plan(dataset: Dataset, out: Path, stamp: Stamp) -> tuple[bool, bool]:
    """``(up_to_date, trust_existing)`` for converting ``dataset`` into ``out``; raises for another source."""
    old = Stamp.read(out)
    if old is not None:
        if old.get("stage") != STAGE:
            raise SourceError(f"{out} holds the output of `mucaslam {old.get('stage')}`; choose another output "
                              "folder for convert")
        if old.get("inputs", {}).get("source") != stamp.inputs["source"]:
            raise _refuse(out, old.get("config", {}).get("origin", "unknown"))
        recorded = [out / name for name in old.get("outputs", {})]
        reason = stamp.check(out, recorded)
        if reason is None:
            return True, True
        log.info("%s: converting again (%s); frames already there are checked against the source", out, reason)
        return False, False
    try:
        progress = json.loads((out / IN_PROGRESS).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False, False
    if not isinstance(progress, dict) or progress.get("source") != stamp.inputs["source"]:
        raise _refuse(out, progress.get("origin", "unknown") if isinstance(progress, dict) else "unknown")
    log.info("%s: resuming the interrupted conversion of the same source", out)
    return False, True


def _same_pixels(path: Path, image: np.ndarray) -> bool:
    try:
        old = read_image(path)
    except ImageDecodeError:
        return False
    return old.shape == image.shape and np.array_equal(old, image)


@dataclass(frozen=True)
class ConvertConfig:
    """Which source to convert, how to open it, and the folder to write."""

    dataset: Path = opt(Path("."), "bag, bag folder, .mcap, EuRoC, video folder or folder dataset", cli=False,
                        was=("source",))
    out: Path = opt(Path("data"), "output folder (<out>/<sequence>/<camera>/<timestamp_ns>.png + rig.yaml)", cli=False)
    source: SourceConfig = opt(SourceConfig(), "how the source is opened (--rig, --topics, --fps)", cli=False,
                               was=("options",))
    progress: bool = opt(True, "show a progress bar (on a terminal)", cli=False)


def run(config: ConvertConfig) -> Path:
    """As :func:`_run`, holding the output's write lock (:func:`mucaslam.core.outputs.output_lock`): one run
    at a time writes it; a second waits briefly, then refuses naming the first."""
    dataset = config.source.open(config.dataset)
    # before the lock: nothing is written beside an input; converting beside a bag is fine, over its frames not
    refuse_folder_aliases("output", Path(config.out), [RIG_FILE, *dataset.sequences], *dataset.inputs())
    with output_lock(Path(config.out)):
        return _run(config, dataset)


def _run(config: ConvertConfig, dataset: Dataset) -> Path:
    """Write every frame of every sequence as ``out/<seq>/<cam>/<timestamp_ns>.png`` (see the module notes)."""
    out, progress = Path(config.out), config.progress
    if out.exists() and not out.is_dir():
        raise SourceError(f"output {out} is a file; convert writes a folder: choose another output")
    origin = str(dataset.root) if dataset.root is not None else "unknown"
    stamp = Stamp(STAGE, {"origin": origin, "layout": "folder/png"}, {"source": dataset.digest()})
    done, trust = _plan(dataset, out, stamp)
    if done:
        log.info("%s is up to date: same source content (%s), same frames; delete it to convert again", out, origin)
        return out
    writer = FolderWriter(out, dataset.rig)
    write_text_atomic(out / IN_PROGRESS, json.dumps({"source": stamp.inputs["source"], "origin": origin}) + "\n")
    outputs = [out / RIG_FILE]
    for name, seq in dataset.sequences.items():
        for cam in dataset.rig.names:
            clean_stale_temps(out / name / cam)  # temporary frames of a killed run
        total = sum(seq.frame_count(c) for c in dataset.rig.names)
        written = skipped = rewritten = undecodable = 0
        with progress_bar(total=total, desc=f"convert {name}", unit="frame", disable=not progress) as bar:
            for frame in all_frames(seq):
                bar.update(1)
                path = writer.frame_path(name, frame.camera, frame.timestamp_ns)
                if trust and path.is_file():
                    skipped += 1
                    outputs.append(path)
                    continue
                try:
                    image = frame.load()
                except ImageDecodeError as err:  # one damaged message must not stop a long conversion
                    undecodable += 1
                    log.warning("%s; not written (a gap in the output)", err)
                    if path.exists():  # a frame of other content must not stand in for the gap
                        path.unlink()
                    continue
                if path.is_file():
                    if _same_pixels(path, image):
                        skipped += 1
                        outputs.append(path)
                        continue
                    rewritten += 1
                    if rewritten == 1:
                        log.warning("%s held other pixels than the source frame %s; rewritten", path, frame.origin)
                writer.write(name, frame.camera, frame.timestamp_ns, image)
                outputs.append(path)
                written += 1
        log.info("sequence %s: %d frames written, %d already there", name, written, skipped)
        if rewritten:
            log.warning("sequence %s: %d frame(s) already in %s had other pixels than the source and were rewritten",
                        name, rewritten, out)
        if undecodable:
            log.warning("sequence %s: %d frame(s) could not be decoded and are gaps in %s (see above)",
                        name, undecodable, out)
    stamp.write(out, outputs)
    (out / IN_PROGRESS).unlink(missing_ok=True)
    return out
