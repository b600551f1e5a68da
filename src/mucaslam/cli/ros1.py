"""``mucaslam ros1``: parses its options and calls :mod:`mucaslam.ros.node`."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from mucaslam.core.config import add_arguments
from mucaslam.core.errors import MucaslamError
from mucaslam.core.extras import require
from mucaslam.core.logs import configure_logging
from mucaslam.ros.config import CONFIG_CLASSES, parameter_names
from mucaslam.ros.node import run_node


def add_cli(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--name", default="mucaslam", help="ROS node name (default: mucaslam)")
    parser.add_argument(
        "ros_args", nargs="*", metavar="NAME:=VALUE", help="ROS remappings and private parameters (_k:=2)"
    )
    for cls in CONFIG_CLASSES:
        add_arguments(parser, cls)


def cli(args: argparse.Namespace) -> int:
    overrides = {k: v for k, v in vars(args).items() if k in parameter_names()}
    return run_node(overrides, argv=None, node_name=args.name)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry for ``rosrun``/``roslaunch``: strips ROS remapping args (``__name:=``, ``a:=b``), logs to stderr."""
    from mucaslam.ros.node import ros1_modules_first

    ros1_modules_first()
    rospy = require("rospy", "ros", "the ROS 1 node (apt-get install python3-rospy; scripts/link-ros.sh)")
    raw = list(sys.argv if argv is None else argv)
    mine = rospy.myargv(raw)[1:]
    parser = argparse.ArgumentParser(prog="mucaslam_node",
                                     description="live ROS 1 node: camera topics in, best camera out")
    parser.add_argument("--debug", action="store_true")
    add_cli(parser)
    args = parser.parse_args(mine)
    configure_logging(args.debug, False)
    try:
        overrides = {k: v for k, v in vars(args).items() if k in parameter_names()}
        return run_node(overrides, argv=raw, node_name=args.name)
    except MucaslamError as err:
        print(f"mucaslam_node: error: {err}", file=sys.stderr)
        return 1
