"""Labelling on a Dask distributed cluster (``mucaslam label --scheduler tcp://HOST:PORT``).

Same chunks, same :func:`~mucaslam.labels.chunks.label_chunk`, same part files and resume as the local
path; only who computes a chunk changes. Every worker must see the dataset under the same absolute
path (a shared file system: NFS, a bind mount, the same disk) and have mucaslam installed; before any chunk
is sent, each worker is asked whether it sees that path, and a worker that does not is named in the error.
A worker that dies mid-run (``kill -9``) has its chunks recomputed by the others (Dask reschedules them);
a scheduler that goes away ends the run with one line, and the rerun resumes from the chunks already
written to ``<out>.parts/``. Needs ``pip install 'mucaslam[dask]'``.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

from mucaslam.core.errors import LabelError, MucaslamError
from mucaslam.core.extras import require
from mucaslam.labels.chunks import ChunkJob, ChunkResult, init_worker, label_chunk
from mucaslam.labels.orb import LabelConfig

if TYPE_CHECKING:
    from mucaslam.sources.options import SourceConfig

log = logging.getLogger(__name__)

WORKER_WAIT_S = 30.0  # how long a scheduler without workers is given to get one


def connect(address: str) -> Any:
    """A ``distributed.Client`` for ``address``; a clear error when the scheduler cannot be reached or what
    answers there is not a Dask scheduler."""
    distributed = require("distributed", "dask", "labelling on a Dask cluster (--scheduler)")
    try:
        return distributed.Client(address, timeout="20s")
    except (OSError, TimeoutError) as err:
        raise LabelError(
            f"cannot reach the Dask scheduler at {address!r} ({err}); start one with 'dask scheduler' "
            "and workers with 'dask worker ADDRESS', or drop --scheduler to label on this machine"
        ) from err
    except Exception as err:  # a server that speaks another protocol: msgpack errors, absurd frame sizes
        raise LabelError(
            f"{address!r} answered, but not as a Dask scheduler ({type(err).__name__}); give the address that "
            "'dask scheduler' prints (tcp://HOST:8786)"
        ) from err


def sees_dataset(path: str) -> bool:
    """Run on each worker: whether it sees the dataset at ``path``."""
    return os.path.exists(path)


def check_workers(client: Any, address: str, dataset_path: str) -> None:
    """At least one worker, and every worker sees ``dataset_path``; else a one-line error naming them."""
    try:
        client.wait_for_workers(1, timeout=WORKER_WAIT_S)
    except (TimeoutError, OSError) as err:
        raise LabelError(f"the Dask scheduler at {address!r} has no worker after {WORKER_WAIT_S:.0f} s; start "
                         f"them with 'dask worker {address}'") from err
    seen = client.run(sees_dataset, dataset_path)
    blind = sorted(worker for worker, ok in seen.items() if not ok)
    if blind:
        raise LabelError(
            f"{len(blind)} of {len(seen)} Dask workers do not see the dataset at {dataset_path} ({', '.join(blind)}); "
            "every worker must see it under the same absolute path (a shared or mounted folder)"
        )


def map_dask(
    jobs: list[ChunkJob], dataset_path: str, source: SourceConfig | None, config: LabelConfig
) -> Iterator[ChunkResult]:
    """Results in completion order, computed by the workers of ``config.scheduler``."""
    if not config.scheduler:
        raise LabelError("map_dask needs LabelConfig.scheduler (tcp://HOST:PORT)")
    distributed = require("distributed", "dask", "labelling on a Dask cluster (--scheduler)")
    dataset_path = os.path.abspath(dataset_path)  # the workers' working folders are not this one
    client = connect(config.scheduler)
    try:
        check_workers(client, config.scheduler, dataset_path)
        client.run(init_worker)
        futures = client.map(
            label_chunk, jobs, dataset_path=dataset_path, source=source, config=config, pure=False
        )
        log.info("%d chunks sent to %s", len(futures), config.scheduler)
        try:
            for fut in distributed.as_completed(futures):
                yield _result(fut, config.scheduler)
        finally:
            client.cancel(futures)
    except (OSError, distributed.CancelledError, TimeoutError) as err:
        raise LabelError(
            f"lost the Dask scheduler at {config.scheduler!r} ({type(err).__name__}: {_one_line(err)}); the chunks "
            "labelled so far are kept: rerun the same command to resume"
        ) from err
    finally:
        client.close(timeout=5)


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split())  # Dask's messages span lines; the CLI prints one


def _result(fut: Any, address: str) -> ChunkResult:
    try:
        result: ChunkResult = fut.result()
    except MucaslamError as err:  # raised by label_chunk on the worker: the dataset, a frame
        raise LabelError(f"a Dask worker of {address} failed on a chunk: {_one_line(err)}") from err
    fut.release()
    return result
