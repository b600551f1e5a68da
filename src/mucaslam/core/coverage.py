"""Inputs that only partly match the data they describe: one rule for every stage.

A choices file, a labels file or a ground truth describes frames of one recording. When some of those frames
have no row (another recording, stamps shifted by an offset, cameras left out), the stage would silently feed,
train or score on the rest. :func:`check_coverage` counts the frames that found their row: more than
:data:`MAX_UNMATCHED_SHARE` without one is refused with both counts; fewer is a warning with the counts.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING

from mucaslam.core.errors import MucaslamError

if TYPE_CHECKING:
    from mucaslam.core.sequence import Dataset

log = logging.getLogger(__name__)

# Up to 5 % of the frames may lack their row (warned with the counts): e.g. a few frames added to a recording
# after it was labelled. More is another recording, a shifted clock or missing cameras, and is refused.
MAX_UNMATCHED_SHARE = 0.05


def check_coverage(
    matched: int,
    total: int,
    *,
    source: Path | str,
    what: str,
    error: type[MucaslamError],
    hint: str = "",
) -> None:
    """Refuse (``error``) or warn about the ``total - matched`` of ``total`` ``what`` that ``source`` has no
    row for; silent when all match. ``hint`` says what the user should do (appended to the message)."""
    if total <= 0 or matched >= total:
        return
    missing = total - matched
    share = missing / total
    message = (f"{source} matches {matched} of {total} {what} ({missing} unmatched, {share:.0%})"
               + (f"; {hint}" if hint else ""))
    if share > MAX_UNMATCHED_SHARE:
        raise error(f"{message} (more than {MAX_UNMATCHED_SHARE:.0%} unmatched is refused)")
    log.warning("%s", message)


def check_frames(
    dataset: Dataset,
    rows: Iterable[tuple[str, str, int, int]],
    *,
    source: Path | str,
    error: type[MucaslamError],
) -> None:
    """Rows ``(sequence, camera, frame index, timestamp_ns)`` of a file (labels) against the dataset's frames:
    a row matches when the frame of that index exists and has that stamp. A labels file of another recording,
    or one whose stamps are all shifted, joins by index alone to the wrong frames: it is refused here."""
    from mucaslam.core.sequence import all_frames

    by_sequence: dict[str, list[tuple[str, int, int]]] = {}
    for seq, cam, index, stamp in rows:
        by_sequence.setdefault(str(seq), []).append((str(cam), int(index), int(stamp)))
    matched = total = 0
    first_miss: str | None = None
    for name, wanted in sorted(by_sequence.items()):
        total += len(wanted)
        if name not in dataset.sequences:
            first_miss = first_miss or f"sequence {name!r} is not in the dataset"
            continue
        stamps = {(f.camera, f.index): f.timestamp_ns for f in all_frames(dataset.sequences[name])}
        for cam, index, stamp in wanted:
            have = stamps.get((cam, index))
            if have == stamp:
                matched += 1
            elif first_miss is None:
                first_miss = (f"{name}/{cam} frame {index} is stamped {stamp} there but "
                              + (f"{have} in the dataset" if have is not None else "absent from the dataset"))
    check_coverage(matched, total, source=source, what="labelled frames by (sequence, camera, frame, timestamp_ns)",
                   error=error, hint=f"first: {first_miss}; label this dataset (mucaslam label)" if first_miss else "")
