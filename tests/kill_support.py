"""kill -9 of a CLI run part-way, for the resume tests: the child is slowed so the kill lands mid-run."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence


def kill_cli_part_way(patch: str, argv: Sequence[str], started: Callable[[], bool], timeout_s: float = 60) -> None:
    """Run ``mucaslam ARGV`` in a child whose code first runs ``patch`` (e.g. a slowed method), SIGKILL it as
    soon as ``started()`` is true, and check it died of the kill (not of an error or a finished run)."""
    code = f"import time\n{patch}\nfrom mucaslam.cli.main import main\nmain({list(argv)!r})\n"
    child = subprocess.Popen([sys.executable, "-c", code], env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    try:
        deadline = time.monotonic() + timeout_s
        while not started() and time.monotonic() < deadline:
            time.sleep(0.01)
        os.kill(child.pid, signal.SIGKILL)
    finally:
        child.wait()
    if child.returncode != -signal.SIGKILL:
        raise AssertionError(f"the child was not killed part-way (exit {child.returncode})")
