<!-- mucaslam in front of a monocular ORB-SLAM: six cameras in, the best one out.

  roslaunch mucaslam mucaslam.launch                      (ROS_PACKAGE_PATH must include src/mucaslam/ros)
  roslaunch src/mucaslam/ros/mucaslam.launch model:=/path/model.onnx policy:=hysteresis slam:=false

The ORB-SLAM node is an example: orb_slam3_ros (or ORB_SLAM2's ros_mono) subscribes to /camera/image_raw,
so mucaslam's output is remapped there. Its settings file needs ONE camera's intrinsics; with cameras of
different intrinsics use `mucaslam slam` (one map per camera) or run one SLAM per output stream (top-k). -->
<launch>
  <arg name="model" default="" doc="selector model (.onnx/.pt/.safetensors); empty: the shipped default"/>
  <arg name="policy" default="argmax" doc="argmax | top-k | hysteresis"/>
  <arg name="k" default="2"/>
  <arg name="margin" default="0.05"/>
  <arg name="tolerance_ms" default="24"/>
  <arg name="python" default="python3" doc="the interpreter that has mucaslam installed (e.g. /opt/venv/bin/python)"/>
  <arg name="slam" default="true" doc="also start the ORB-SLAM monocular node"/>
  <arg name="vocabulary" default="$(env HOME)/ORBvoc.txt"/>
  <arg name="settings" default="$(env HOME)/cam0_orbslam3.yaml" doc="mucaslam rig export of the camera intrinsics"/>

  <node pkg="mucaslam" type="mucaslam_node" name="mucaslam" output="screen" launch-prefix="$(arg python)">
    <rosparam param="image_topics">[/cam0/image_raw, /cam1/image_raw, /cam2/image_raw,
                                    /cam3/image_raw, /cam4/image_raw, /cam5/image_raw]</rosparam>
    <param name="model" value="$(arg model)" if="$(eval arg('model') != '')"/>
    <param name="policy" value="$(arg policy)"/>
    <param name="k" value="$(arg k)"/>
    <param name="margin" value="$(arg margin)"/>
    <param name="tolerance_ms" value="$(arg tolerance_ms)"/>
    <param name="camera_timeout_s" value="1.0"/>
    <param name="queue_size" value="2"/>
    <param name="buff_size_mb" value="16"/>
    <remap from="mucaslam/image_raw" to="/camera/image_raw"/>
    <remap from="mucaslam/camera_info" to="/camera/camera_info"/>
  </node>

  <node if="$(arg slam)" pkg="orb_slam3_ros" type="ros_mono" name="orb_slam" output="screen"
        args="$(arg vocabulary) $(arg settings)">
    <remap from="/camera/image_raw" to="/camera/image_raw"/>
  </node>
</launch>
