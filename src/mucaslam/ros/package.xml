<?xml version="1.0"?>
<!-- Lets rosrun/roslaunch find the node: export ROS_PACKAGE_PATH=<path to src/mucaslam/ros>:$ROS_PACKAGE_PATH
     (python -c "import mucaslam.ros, os; print(os.path.dirname(mucaslam.ros.__file__))"). -->
<package format="2">
  <name>mucaslam</name>
  <version>0.1.0</version>
  <description>Multi-camera frame-quality selection in front of a monocular visual SLAM.</description>
  <maintainer email="maintainers@example.com">mucaslam maintainers</maintainer>
  <license>MIT</license>
  <buildtool_depend>catkin</buildtool_depend>
  <exec_depend>rospy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
</package>
