"""kill -9 of a CLI run part-way, for the resume tests, and a CLI run beside another, for the one-writer tests:
the child is slowed so the kill, or the second run, lands mid-run."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence


def _slowed_child(patch: str, argv: Sequence[str]) -> subprocess.Popen[bytes]:
    code = f"import time\n{patch}\nfrom mucaslam.cli.main import main\nraise SystemExit(main({list(argv)!r}))\n"
    return subprocess.Popen([sys.executable, "-c", code], env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})


def _wait_until(started: Callable[[], bool], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not started() and time.monotonic() < deadline:
        time.sleep(0.01)


@contextlib.contextmanager
def cli_running(patch: str, argv: Sequence[str], started: Callable[[], bool],
                timeout_s: float = 60) -> Iterator[subprocess.Popen[bytes]]:
    """Run ``mucaslam ARGV`` in a child slowed by ``patch``; the block runs once ``started()`` is true, and on
    leaving it the child must finish with exit 0."""
    child = _slowed_child(patch, argv)
    try:
        _wait_until(started, timeout_s)
        yield child
    finally:
        code = child.wait(120)
    if code != 0:
        raise AssertionError(f"the first run failed (exit {code})")


def kill_cli_part_way(patch: str, argv: Sequence[str], started: Callable[[], bool], timeout_s: float = 60) -> None:
    """Run ``mucaslam ARGV`` in a child whose code first runs ``patch`` (e.g. a slowed method), SIGKILL it as
    soon as ``started()`` is true, and check it died of the kill (not of an error or a finished run)."""
    child = _slowed_child(patch, argv)
    try:
        _wait_until(started, timeout_s)
        os.kill(child.pid, signal.SIGKILL)
    finally:
        child.wait()
    if child.returncode != -signal.SIGKILL:
        raise AssertionError(f"the child was not killed part-way (exit {child.returncode})")
