"""What a chunk's labels were computed from: a content digest of its frames and of the successor it pairs with.

A label depends on two images (a frame and the camera's next frame), so a chunk's digest covers the
timestamps and content of its frames plus the successor frame. Part files and the finished labels file
store these digests (:data:`~mucaslam.labels.table.CHUNKS_KEY`); a rerun reuses a chunk only when its
digest is the same, so a frame re-exported or replaced under the same name, size and modification time
is labelled again. A frame stored as its own file is digested by its bytes; a frame inside a container
(bag, video) by the digest of the sequence's container files, so any change to the container relabels
the sequence.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from pathlib import Path

from mucaslam.core.sequence import Dataset, Sequence
from mucaslam.core.stamps import digest_file, digest_files, digest_json, regular_file
from mucaslam.labels.chunks import ChunkJob


def _stream_digests(seq: Sequence, camera: str, container: list[str]) -> list[str]:
    """Per frame of one camera stream (in stream order): the digest of the frame's content."""
    digests = []
    for ref in seq.frames(camera):
        if regular_file(Path(ref.origin)):
            digests.append(digest_file(Path(ref.origin)))
        else:  # inside a container (or not a regular file: refused when loaded, labelled NO_LABEL)
            if not container:
                container.append(digest_files(seq.source_files()))
            digests.append(digest_json([container[0], ref.origin]))
    return digests


def with_content(dataset: Dataset, jobs: Iterable[ChunkJob]) -> list[ChunkJob]:
    """The jobs with :attr:`ChunkJob.content` filled in (reads every frame file once)."""
    streams: dict[tuple[str, str], list[str]] = {}
    containers: dict[str, list[str]] = {}
    out = []
    for job in jobs:
        key = (job.sequence, job.camera)
        if key not in streams:
            container = containers.setdefault(job.sequence, [])
            streams[key] = _stream_digests(dataset.sequence(job.sequence), job.camera, container)
        digests = streams[key]
        successor = digests[job.stop] if job.successor_ts is not None and job.stop < len(digests) else None
        content = digest_json({
            "timestamps": list(job.timestamps),
            "has_successor": list(job.has_successor),
            "frames": digests[job.start : job.stop],
            "successor": [job.successor_ts, successor],
        })
        out.append(dataclasses.replace(job, content=content))
    return out
