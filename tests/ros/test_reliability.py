"""ROS node parameters that would make one topic two cameras are refused before anything subscribes."""

from __future__ import annotations

import pytest

from mucaslam.core.errors import RosError
from mucaslam.ros.config import resolve


@pytest.mark.parametrize(("params", "message"), [
    ({"image_topics": ["/cam0/image_raw", "/cam0/image_raw"]}, "image topic /cam0/image_raw is given 2 times"),
    ({"image_topics": "/cam0/image_raw,/cam1/image_raw,/cam0/image_raw"}, "image topic /cam0/image_raw is given 2"),
    ({"image_topics": ["/a/image", "/b/image"], "cameras": ["front", "front"]}, "camera name front is given 2 times"),
])
def test_a_repeated_topic_or_camera_name_is_refused(params: dict[str, object], message: str) -> None:
    with pytest.raises(RosError, match=message):
        resolve(params, {}).node.resolved_cameras()


def test_distinct_topics_still_resolve() -> None:
    assert resolve({"image_topics": ["/cam0/image_raw", "/cam1/image_raw"]}, {}).node.resolved_cameras() == (
        "cam0", "cam1")
