"""Node parameters (ROS-free): precedence, topic naming, selector injection, the ROS 2 import guard."""

from __future__ import annotations

import importlib.util

import pytest

from mucaslam.core.errors import MissingExtraError, RosError, SelectorError
from mucaslam.ros.config import camera_names, info_topic_for, parameter_names, resolve
from mucaslam.select.policy import PolicyKind
from mucaslam.sources.bagtopics import output_topic


def test_command_line_beats_parameter_server_beats_default():
    params = {"image_topics": ["/a/image_raw", "/b/image_raw"], "tolerance_ms": 10.0, "policy": "top-k", "k": 3}
    cfg = resolve(params, {"tolerance_ms": 5.0})
    assert cfg.sync.tolerance_ms == 5.0  # command line wins
    assert cfg.policy.policy is PolicyKind.TOP_K and cfg.policy.k == 3  # parameter server
    assert cfg.sync.queue_size == 2  # default
    assert cfg.node.resolved_cameras() == ("a", "b")
    assert cfg.n_outputs == 3
    assert cfg.to_jsonable()["policy"]["policy"] == "top-k"


def test_lists_from_comma_separated_strings_and_derived_topics():
    cfg = resolve({"image_topics": "/cam0/image_raw, /cam1/image_raw/compressed"}, {})
    assert cfg.node.image_topics == ("/cam0/image_raw", "/cam1/image_raw/compressed")
    assert cfg.node.resolved_info_topics() == ("/cam0/camera_info", "/cam1/camera_info")
    assert info_topic_for("image_raw") == "camera_info"
    assert camera_names(("/left/image", "/right/image")) == ("left", "right")
    assert camera_names(("/image", "/image2")) == ("cam0", "cam1")  # no namespaces to tell them apart
    assert output_topic("mucaslam/image_raw", 0) == "mucaslam/image_raw"
    assert output_topic("mucaslam/image_raw", 1) == "mucaslam/image_raw_2"


def test_bad_parameters_name_the_problem():
    with pytest.raises(RosError, match=r"unknown node parameter.*'tolerance'"):
        resolve({"tolerance": 3}, {})
    with pytest.raises(RosError, match="bad node parameter"):
        resolve({"policy": "best"}, {})
    with pytest.raises(SelectorError, match="k >= 1"):
        resolve({"k": 0}, {})
    with pytest.raises(RosError, match="no camera topics"):
        resolve({}, {}).node.resolved_cameras()
    with pytest.raises(RosError, match="2 camera names for 1 image topics"):
        resolve({"image_topics": ["/a/img"], "cameras": ["x", "y"]}, {}).node.resolved_cameras()
    assert {"image_topics", "tolerance_ms", "policy", "margin", "k"} <= set(parameter_names())


def test_selector_factory_injection_and_warm_up():
    from mucaslam.ros.base import make_selector, warm_up

    cfg = resolve(
        {
            "image_topics": ["/c0/image_raw", "/c1/image_raw"],
            "selector_factory": "ros_support:standin_selector",
            "policy": "hysteresis",
        },
        {},
    )
    sel = make_selector(cfg, ("c0", "c1"))
    assert type(sel).__name__ == "StandinSelector" and sel.policy.__class__.__name__.lower().startswith("hyster")
    warm_up(sel, ("c0", "c1"), size=(48, 64))  # scores blank sets, then resets the policy
    with pytest.raises(RosError, match="not MODULE:FUNCTION"):
        make_selector(resolve({"selector_factory": "nothing"}, {}), ())
    with pytest.raises(RosError, match="cannot import selector_factory"):
        make_selector(resolve({"selector_factory": "no_such_module:f"}, {}), ())


@pytest.mark.skipif(importlib.util.find_spec("rclpy") is not None, reason="rclpy is installed here")
def test_ros2_node_without_rclpy_names_the_extra():
    import mucaslam.ros.node_ros2 as node_ros2  # importing never needs ROS

    with pytest.raises(MissingExtraError, match="rclpy"):
        node_ros2.main([])


def test_node_without_rospy_names_the_extra(monkeypatch: pytest.MonkeyPatch):
    import sys

    from mucaslam.ros.node import run_node

    monkeypatch.setitem(sys.modules, "rospy", None)  # as if Debian's python3-rospy were not linked in
    with pytest.raises(MissingExtraError, match=r"rospy.*mucaslam\[ros\]"):
        run_node({"image_topics": ["/a/image_raw"]})


def test_link_ros_script_is_a_no_op_without_ros(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[2] / "scripts" / "link-ros.sh"
    env = {"PATH": "/usr/bin:/bin", "ROS_DIST_PACKAGES": str(tmp_path)}  # a dist-packages without rospy
    res = subprocess.run([str(script), sys.executable], env=env, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and "nothing to do" in res.stdout


def test_ros2_profile_is_the_shipped_one_unless_the_user_set_one():
    from mucaslam.ros.node_ros2 import fastdds_profile

    shipped = fastdds_profile({})
    assert shipped is not None and shipped.name == "fastdds.xml" and shipped.is_file()
    text = shipped.read_text()
    assert "<segment_size>33554432</segment_size>" in text and "<useBuiltinTransports>false" in text
    local = fastdds_profile({"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"})
    assert local is not None and "<address>127.0.0.1</address>" in local.read_text()
    assert fastdds_profile({"FASTDDS_DEFAULT_PROFILES_FILE": "/etc/mine.xml"}) is None


def test_ros2_cli_has_the_ros1_options_and_passes_ros_args_through():
    import argparse

    from mucaslam.cli import ros1, ros2

    p1, p2 = argparse.ArgumentParser(), argparse.ArgumentParser()
    ros1.add_cli(p1)
    ros2.add_cli(p2)
    flags = {a.dest for a in p1._actions} - {"ros_args", "help"}
    assert flags <= {a.dest for a in p2._actions}
    args = p2.parse_args(["--image-topics", "/a/image_raw", "--standby", "1", "--ros-args", "-p", "k:=3"])
    assert args.image_topics == ["/a/image_raw"] and args.standby == 1 and args.ros_args == ["-p", "k:=3"]
