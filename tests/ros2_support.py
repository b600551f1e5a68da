"""Helpers of the live ROS 2 tests: why they cannot run, a private loopback-only DDS environment, commands.

Not collected by pytest (no ``test_`` prefix). Every test gets a random ``ROS_DOMAIN_ID`` and
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (``ROS_LOCALHOST_ONLY=1`` still sends discovery off loopback), and
the children use the node's loopback Fast DDS profile, so no test talks to another machine or test.
"""

from __future__ import annotations

import os
import random
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def ros2_missing_reason() -> str | None:
    """Why the live ROS 2 tests cannot run here, or None."""
    try:
        import diagnostic_msgs.msg  # noqa: F401
        import nav_msgs.msg  # noqa: F401
        import rclpy  # noqa: F401
        import sensor_msgs.msg  # noqa: F401
    except ImportError as err:
        return f"ROS 2 (rclpy) not importable ({err}): pip install -e '.[ros2]' or source a ROS 2 install"
    return None


def ros2_env(home: Path, extra_pythonpath: tuple[str, ...] = ()) -> dict[str, str]:
    """The environment of a private ROS 2 graph on loopback (random domain, the node's loopback profile)."""
    from mucaslam.ros.node_ros2 import PROFILE_ENV, fastdds_profile

    env = {k: v for k, v in os.environ.items() if not k.startswith(("ROS_", "FASTDDS_", "FASTRTPS_", "RMW_"))}
    env.update(ROS_DOMAIN_ID=str(random.SystemRandom().randint(1, 100)), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_HOME=str(home), ROS_LOG_DIR=str(home / "log"), PYTHONUNBUFFERED="1")
    profile = fastdds_profile(env)
    if profile is not None:
        env[PROFILE_ENV] = str(profile)  # the publisher too: large images need the 32 MB segment on both ends
    path = [*extra_pythonpath, str(REPO / "tests"), os.environ.get("PYTHONPATH", "")]
    env["PYTHONPATH"] = os.pathsep.join(p for p in path if p)
    (home / "log").mkdir(parents=True, exist_ok=True)
    return env


def node2_cmd(*options: str) -> list[str]:
    """``mucaslam ros2`` with options (and ``--ros-args ...`` last, if any)."""
    return [sys.executable, "-m", "mucaslam.cli", "ros2", *options]


def player2_cmd(dataset: Path, *options: str) -> list[str]:
    return [sys.executable, str(REPO / "tests" / "ros2_player.py"), str(dataset), *options]
