"""CPU helpers: the CPU model, how many cores this process may use, OpenCV's thread count for a block."""

from __future__ import annotations

import contextlib
import os
import platform
from collections.abc import Iterator
from pathlib import Path


def available_cores() -> int:
    """Cores this process may run on (the affinity mask, so taskset/cgroup limits are honoured)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


@contextlib.contextmanager
def opencv_threads(n: int) -> Iterator[None]:
    """Set OpenCV's thread count inside the block and restore the caller's afterwards.

    Worker pools set 1: the pool is the parallelism, and OpenCV's own threads would fight it.
    """
    import cv2

    previous = cv2.getNumThreads()
    cv2.setNumThreads(n)
    try:
        yield
    finally:
        cv2.setNumThreads(previous)


def cpu_model() -> str:
    """The CPU's model name (benchmarks record it beside their numbers)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"
