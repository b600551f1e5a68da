"""A private ROS 1 master on a free loopback port, and node processes around it (tests, benchmarks, demos).

``with private_master(home) as env:`` starts ``rosmaster --core`` on ``127.0.0.1:<free port>`` and yields the
environment (``ROS_MASTER_URI``, ``ROS_IP``, ``ROS_HOME``) that child processes need to find it; nothing
talks to a master the user may already run. rospy allows one node per process, so every node runs as a
child process (:func:`start_process`, stopped with SIGINT by :func:`stop_process` so rospy shuts down
cleanly).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator, Mapping
from pathlib import Path

from mucaslam.core.errors import RosError


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def ros_env(port: int, home: Path, extra_pythonpath: tuple[str, ...] = ()) -> dict[str, str]:
    env = dict(os.environ)
    # scripts/link-ros.sh's folder first: the ros2 extra's wheels have packages of the same names (sensor_msgs, ...)
    links = Path(sys.prefix) / "ros-dist"
    path = [*extra_pythonpath, *([str(links)] if links.is_dir() else []), env.get("PYTHONPATH", "")]
    env.update(
        ROS_MASTER_URI=f"http://127.0.0.1:{port}",
        ROS_IP="127.0.0.1",
        ROS_HOSTNAME="127.0.0.1",
        ROS_HOME=str(home),
        ROS_LOG_DIR=str(home / "log"),
        PYTHONPATH=os.pathsep.join(p for p in path if p),
        PYTHONUNBUFFERED="1",
    )
    return env


@contextlib.contextmanager
def private_master(
    home: Path, extra_pythonpath: tuple[str, ...] = (), timeout_s: float = 15.0
) -> Iterator[dict[str, str]]:
    """Run ``rosmaster --core`` on a free 127.0.0.1 port for the duration of the block."""
    if shutil.which("rosmaster") is None:
        raise RosError("rosmaster not found: apt-get install ros-core (see scripts/system-deps.sh)")
    home = Path(home)
    (home / "log").mkdir(parents=True, exist_ok=True)
    port = free_port()
    env = ros_env(port, home, extra_pythonpath)
    with (home / "rosmaster.log").open("w") as log:
        proc = subprocess.Popen(["rosmaster", "--core", "-p", str(port)], env=env, stdout=log, stderr=subprocess.STDOUT)
        try:
            deadline = time.monotonic() + timeout_s
            while True:
                with socket.socket() as s:
                    if s.connect_ex(("127.0.0.1", port)) == 0:
                        break
                if proc.poll() is not None or time.monotonic() > deadline:
                    raise RosError(f"rosmaster did not start on port {port}: {(home / 'rosmaster.log').read_text()}")
                time.sleep(0.05)
            yield env
        finally:
            stop_process(proc, 5)


def start_process(cmd: list[str], env: Mapping[str, str], log_path: Path) -> subprocess.Popen[bytes]:
    """Start a child with stdout and stderr in ``log_path``."""
    with Path(log_path).open("w") as log:
        return subprocess.Popen(cmd, env=dict(env), stdout=log, stderr=subprocess.STDOUT)


def stop_process(proc: subprocess.Popen[bytes], timeout_s: float = 10) -> int:
    """SIGINT (rospy shuts down cleanly, the node writes its stats), then SIGKILL after ``timeout_s``."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return int(proc.returncode)
