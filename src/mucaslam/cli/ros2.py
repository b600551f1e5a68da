"""``mucaslam ros2`` (also ``python -m mucaslam.cli.ros2``): parses its options and calls :mod:`mucaslam.ros.node_ros2`.

Options are those of ``mucaslam ros1``; ``--ros-args ...`` (parameters ``-p name:=value``, remappings
``-r a:=b``) goes to rclpy unchanged. Command-line options override ``-p`` parameters.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from mucaslam.core.config import add_arguments
from mucaslam.ros.config import CONFIG_CLASSES, parameter_names


def add_cli(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--name", default="mucaslam", help="ROS node name (default: mucaslam)")
    for cls in CONFIG_CLASSES:
        add_arguments(parser, cls)
    parser.add_argument("--ros-args", dest="ros_args", nargs=argparse.REMAINDER, default=[], metavar="ARG",
                        help="ROS 2 arguments for rclpy, last on the line (-p image_topics:=[...] -r a:=b)")


def cli(args: argparse.Namespace) -> int:
    from mucaslam.ros.node_ros2 import run_node

    overrides = {k: v for k, v in vars(args).items() if k in parameter_names()}
    return run_node(overrides, ros_args=args.ros_args, node_name=args.name)


def main(argv: Sequence[str] | None = None) -> int:
    from mucaslam.cli.main import main as cli_main

    return cli_main(["ros2", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    raise SystemExit(main())
