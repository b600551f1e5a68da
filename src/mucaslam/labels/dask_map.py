"""Labelling on a Dask distributed cluster (``mucaslam label --scheduler tcp://HOST:PORT``).

Same chunks, same :func:`~mucaslam.labels.chunks.label_chunk`, same part files and resume as the local
path; only who computes a chunk changes. Every worker must see the dataset under the same absolute
path (a shared file system) and have mucaslam installed. Needs ``pip install 'mucaslam[dask]'``.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

from mucaslam.core.errors import LabelError
from mucaslam.core.extras import require
from mucaslam.labels.chunks import ChunkJob, ChunkResult, init_worker, label_chunk
from mucaslam.labels.orb import LabelConfig

if TYPE_CHECKING:
    from mucaslam.sources.options import SourceConfig

log = logging.getLogger(__name__)


def connect(address: str) -> Any:
    """A ``distributed.Client`` for ``address``; a clear error when the scheduler cannot be reached."""
    distributed = require("distributed", "dask", "labelling on a Dask cluster (--scheduler)")
    try:
        return distributed.Client(address, timeout="20s")
    except (OSError, TimeoutError) as err:
        raise LabelError(
            f"cannot reach the Dask scheduler at {address!r} ({err}); start one with 'dask scheduler' "
            "and workers with 'dask worker ADDRESS', or drop --scheduler to label on this machine"
        ) from err


def map_dask(
    jobs: list[ChunkJob], dataset_path: str, source: SourceConfig | None, config: LabelConfig
) -> Iterator[ChunkResult]:
    """Results in completion order, computed by the workers of ``config.scheduler``."""
    if not config.scheduler:
        raise LabelError("map_dask needs LabelConfig.scheduler (tcp://HOST:PORT)")
    distributed = require("distributed", "dask", "labelling on a Dask cluster (--scheduler)")
    client = connect(config.scheduler)
    try:
        client.run(init_worker)
        futures = client.map(
            label_chunk, jobs, dataset_path=dataset_path, source=source, config=config, pure=False
        )
        log.info("%d chunks sent to %s", len(futures), config.scheduler)
        try:
            for fut in distributed.as_completed(futures):
                result: ChunkResult = fut.result()
                fut.release()
                yield result
        finally:
            client.cancel(futures)
    finally:
        client.close()
