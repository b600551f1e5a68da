"""Chunks of frames to label, the labelling of one chunk, and the local process pool that maps them.

A chunk is a run of consecutive frames of one camera; its last frame is paired with the first frame of
the next chunk, so chunks are independent. :mod:`mucaslam.labels.stage` plans and resumes them;
:mod:`mucaslam.labels.dask_map` maps the same chunks on a Dask cluster.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import threading
import time
import zlib
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from itertools import islice
from multiprocessing.context import BaseContext
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
import pyarrow as pa

from mucaslam.core.config import to_json
from mucaslam.core.errors import ImageDecodeError, LabelError
from mucaslam.core.sequence import Dataset, Sequence
from mucaslam.core.threads import opencv_threads
from mucaslam.core.types import FrameRef
from mucaslam.labels.orb import MIN_FRAME_SIDE, Features, LabelConfig, count_pair, extract
from mucaslam.labels.table import (
    NO_LABEL,
    rows_table,
)

if TYPE_CHECKING:
    from mucaslam.sources.options import SourceConfig

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ChunkJob:
    """Frames ``start .. start + len(timestamps) - 1`` of one camera stream.

    ``has_successor[k]`` says whether frame ``start + k`` is paired with the next frame;
    ``successor_ts`` is the stamp of frame ``start + len(timestamps)`` when the last frame needs it;
    ``content`` is the digest of the frames it reads (:func:`mucaslam.labels.content.with_content`).
    """

    sequence: str
    camera: str
    start: int
    timestamps: tuple[int, ...]
    has_successor: tuple[bool, ...]
    successor_ts: int | None
    content: str = ""

    @property
    def stop(self) -> int:
        return self.start + len(self.timestamps)

    @property
    def name(self) -> str:
        """File name of the chunk's part file (safe characters plus a hash of the real names)."""
        def safe(s: str) -> str:
            return "".join(c if c.isalnum() or c in "-." else "_" for c in s)[:40]

        # The successor's stamp is in the hash: frames appended after a run change the chunk's last label.
        tag = zlib.crc32(f"{self.sequence}\0{self.camera}\0{self.successor_ts}".encode())
        return f"{safe(self.sequence)}__{safe(self.camera)}__{tag:08x}__{self.start:08d}-{self.stop:08d}.parquet"


@dataclass(frozen=True)
class ChunkResult:
    job: ChunkJob
    n_keypoints: tuple[int, ...]
    n_matches: tuple[int, ...]
    n_good: tuple[int, ...]
    cpu_s: float = 0.0  # CPU seconds of the thread that counted it (throughput independent of machine load)

    def table(self) -> pa.Table:
        j = self.job
        frames = list(range(j.start, j.stop))
        return rows_table(j.sequence, j.camera, frames, j.timestamps, self.n_keypoints, self.n_matches, self.n_good)


def successors(timestamps: np.ndarray[Any, np.dtype[np.int64]], max_gap_periods: float) -> list[bool]:
    """Per frame: is the next frame of the stream close enough (``<= k x`` median period) to pair with?"""
    n = len(timestamps)
    if n < 2:
        return [False] * n
    gaps = np.diff(timestamps)
    period = float(np.median(gaps))
    return [bool(g <= max_gap_periods * period) for g in gaps] + [False]


def plan_chunks(dataset: Dataset, config: LabelConfig) -> list[ChunkJob]:
    """Every frame of every camera of every sequence, cut into jobs of ``chunk_frames`` frames."""
    jobs: list[ChunkJob] = []
    for seq_name in sorted(dataset.sequences):
        seq = dataset.sequences[seq_name]
        for cam in dataset.rig.names:
            ts = np.asarray(seq.timestamps(cam), dtype=np.int64)
            if len(ts) == 0:
                log.info("sequence %s has no frames of camera %s: no rows for it", seq_name, cam)
                continue
            succ = successors(ts, config.max_gap_periods)
            for a in range(0, len(ts), config.chunk_frames):
                b = min(a + config.chunk_frames, len(ts))
                nxt = int(ts[b]) if b < len(ts) and succ[b - 1] else None
                jobs.append(ChunkJob(seq_name, cam, a, tuple(int(t) for t in ts[a:b]), tuple(succ[a:b]), nxt))
    return jobs


_datasets: dict[tuple[str, str], Dataset] = {}
_datasets_lock = threading.Lock()


def open_source(dataset_path: str, source: SourceConfig | None, fresh: bool = False) -> Dataset:
    """The dataset, opened once per process (workers call this for every chunk); ``fresh`` reopens it
    (a new run must see frames written since the last one)."""
    key = (dataset_path, to_json(source) if source is not None else "")
    with _datasets_lock:
        if fresh or key not in _datasets:
            from mucaslam.sources.options import SourceConfig

            _datasets[key] = (source or SourceConfig()).open(Path(dataset_path))
        return _datasets[key]


def _frame_refs(seq: Sequence, camera: str, start: int, count: int) -> list[FrameRef]:
    frame = getattr(seq, "frame", None)
    if callable(frame):  # random access (folder sources): no walk over earlier frames
        return [frame(camera, i) for i in range(start, start + count)]
    return list(islice(seq.frames(camera), start, start + count))


def label_chunk(job: ChunkJob, dataset_path: str, source: SourceConfig | None, config: LabelConfig) -> ChunkResult:
    """Count one chunk (runs in a worker). Each image is decoded and extracted once."""
    cpu_start = time.thread_time()
    seq = open_source(dataset_path, source).sequence(job.sequence)
    wanted = list(job.timestamps) + ([job.successor_ts] if job.successor_ts is not None else [])
    refs = _frame_refs(seq, job.camera, job.start, len(wanted))
    if [r.timestamp_ns for r in refs] != wanted:
        raise LabelError(
            f"{job.sequence}/{job.camera} frames {job.start}..{job.start + len(wanted) - 1} changed while "
            "labelling (timestamps differ from the plan); rerun 'mucaslam label' once the data is stable"
        )
    cache: dict[int, tuple[Features, tuple[int, ...]] | None] = {}

    def features(k: int) -> tuple[Features, tuple[int, ...]] | None:
        if k not in cache:
            cache.pop(k - 2, None)
            try:
                img = refs[k].load()
            except ImageDecodeError as err:
                log.warning("unreadable frame, labelled %d: %s", NO_LABEL, err)
                cache[k] = None
            else:
                if min(img.shape[:2]) < MIN_FRAME_SIDE:
                    log.warning("%s is %dx%d, smaller than ORB can use (%d px a side): labelled %d",
                                refs[k].origin, img.shape[1], img.shape[0], MIN_FRAME_SIDE, NO_LABEL)
                    cache[k] = None
                else:
                    cache[k] = (extract(img, config), img.shape[:2])
        return cache[k]

    n_kp: list[int] = []
    n_m: list[int] = []
    n_g: list[int] = []
    for k in range(len(job.timestamps)):
        f0 = features(k)
        if f0 is None:
            counts = (NO_LABEL, NO_LABEL, NO_LABEL)
        elif not job.has_successor[k]:
            counts = (len(f0[0]), NO_LABEL, NO_LABEL)
        else:
            f1 = features(k + 1)
            if f1 is None:
                counts = (len(f0[0]), NO_LABEL, NO_LABEL)
            elif f1[1] != f0[1]:
                _warn_size(job, refs[k], refs[k + 1], f0[1], f1[1])
                counts = (len(f0[0]), NO_LABEL, NO_LABEL)
            else:
                counts = (len(f0[0]), *count_pair(f0[0], f1[0], config))
        n_kp.append(counts[0])
        n_m.append(counts[1])
        n_g.append(counts[2])
    return ChunkResult(job, tuple(n_kp), tuple(n_m), tuple(n_g), time.thread_time() - cpu_start)


def _warn_size(job: ChunkJob, a: FrameRef, b: FrameRef, size_a: tuple[int, ...], size_b: tuple[int, ...]) -> None:
    # Matching across a resolution change says nothing about tracking: no label rather than a wrong one.
    log.warning(
        "%s/%s: frame %s is %dx%d but its successor %s is %dx%d; the pair is not labelled (n_good %d). "
        "Frames of one camera must share one size: re-export them at the camera's resolution",
        job.sequence, job.camera, a.origin, size_a[1], size_a[0], b.origin, size_b[1], size_b[0], NO_LABEL,
    )


def init_worker(parent_pid: int | None = None) -> None:
    """One OpenCV thread per worker process (the processes are the parallelism); with ``parent_pid``,
    exit as soon as that process is gone, so a ``kill -9`` of the run leaves no idle workers behind."""
    cv2.setNumThreads(1)
    if parent_pid is not None:
        threading.Thread(target=_exit_with_parent, args=(parent_pid,), daemon=True).start()


def _exit_with_parent(parent_pid: int) -> None:
    while True:
        time.sleep(1.0)
        try:
            os.kill(parent_pid, 0)
        except ProcessLookupError:
            os._exit(1)
        except PermissionError:  # alive, owned by someone else (cannot happen for our parent)
            pass


Mapper = Callable[[list[ChunkJob], str, "SourceConfig | None", LabelConfig], Iterator[ChunkResult]]


def map_local(
    jobs: list[ChunkJob], dataset_path: str, source: SourceConfig | None, config: LabelConfig
) -> Iterator[ChunkResult]:
    """Results in completion order, from ``config.workers`` processes (or this process for 1)."""
    workers = min(config.resolved_workers(), len(jobs))
    if workers <= 1:
        with opencv_threads(1):
            for job in jobs:
                yield label_chunk(job, dataset_path, source, config)
        return
    # forkserver: workers start from a clean process, never a fork of a parent holding torch threads
    ctx: BaseContext
    if "forkserver" in mp.get_all_start_methods():
        server = mp.get_context("forkserver")
        server.set_forkserver_preload([__name__])  # import cv2 & co once in the server, not in every worker
        ctx = server
    else:
        ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=ctx, initializer=init_worker, initargs=(os.getpid(),)) as pool:
        futures = [pool.submit(label_chunk, job, dataset_path, source, config) for job in jobs]
        try:
            for fut in as_completed(futures):
                try:
                    result = fut.result()
                except BrokenProcessPool as err:
                    raise LabelError(
                        "a labelling worker process died (killed, or out of memory); the chunks finished so "
                        "far are kept: rerun the same command to resume (or use fewer --workers)"
                    ) from err
                yield result
        finally:
            for fut in futures:
                fut.cancel()
