"""ROS integration: the live camera-selection node and bag writers.

* :mod:`mucaslam.ros.core` — ROS-free live synchronisation, drop-oldest queueing, camera timeouts,
  selection and statistics (shared by the ROS 1 node and the ROS 2 node, testable without ROS).
* :mod:`mucaslam.ros.node` — the ROS 1 node (``mucaslam ros1``, ``rosrun``/``roslaunch``), needs Debian's
  ``python3-rospy`` linked into the venv (``scripts/link-ros.sh``).
* :mod:`mucaslam.ros.bagwriter` — the selected stream to ROS 1 and ROS 2 bags with ``rosbags``.
* :mod:`mucaslam.ros.node_ros2` — an rclpy node behind an import guard (not tested live here).

Nothing here imports ROS at import time.
"""
