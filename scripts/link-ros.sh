#!/usr/bin/env bash
# Make Debian's ROS 1 Python modules importable from our venv, without exposing the rest of Debian's
# dist-packages (its numpy/opencv/cv_bridge would shadow or break ours).
#
#   scripts/link-ros.sh VENV_PYTHON
#
# Creates <venv>/ros-dist/ with one symlink per ROS module (plus the few pure-Python helpers rosbag and
# rospy import that the venv lacks) and <site-packages>/mucaslam-ros.pth pointing at that folder.
# Idempotent; does nothing (exit 0) when ROS 1 is not installed. Debian's cv_bridge is left out on
# purpose (built against numpy 1; mucaslam converts images itself).
set -euo pipefail
PY="${1:-.venv/bin/python}"
DIST="${ROS_DIST_PACKAGES:-/usr/lib/python3/dist-packages}"
if [ ! -d "$DIST/rospy" ]; then
  echo "link-ros: no ROS 1 in $DIST (apt-get install ros-core python3-rospy ...); nothing to do"
  exit 0
fi
if [ ! -x "$PY" ]; then
  echo "link-ros: $PY is not an executable Python" >&2
  exit 1
fi
PREFIX="$("$PY" -c 'import sys; print(sys.prefix)')"
SITE="$("$PY" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')"
LINKS="$PREFIX/ros-dist"
mkdir -p "$LINKS"

# ROS 1 core modules (whatever of them this Debian release ships) ...
ros=(rospy rosgraph roslib rosbag rosmsg rosnode rosparam rosservice rostopic roslaunch rosmaster rosclean
     roslz4 roscpp genpy genmsg message_filters catkin rospkg catkin_pkg rosgraph_msgs)
# ... every message package (std_msgs, sensor_msgs, diagnostic_msgs, geometry_msgs, ...) ...
for d in "$DIST"/*_msgs; do [ -d "$d" ] && ros+=("$(basename "$d")"); done
# ... and helpers ROS imports, linked only when the venv has no copy of its own.
helpers=(Cryptodome gnupg netifaces defusedxml docutils distro)

link() {  # link NAME: the package folder, the single-file module or the extension module
  local name="$1" src
  for src in "$DIST/$name" "$DIST/$name.py" "$DIST"/"$name".cpython-*.so; do
    if [ -e "$src" ]; then
      ln -sfn "$src" "$LINKS/$(basename "$src")"
      return 0
    fi
  done
  return 1
}

for m in "${ros[@]}"; do
  [ "$m" = cv_bridge ] && continue
  link "$m" || true
done
for m in "${helpers[@]}"; do
  # Look in the venv with our link folder left out: a helper the venv has itself stays its own.
  if "$PY" -c "import sys, importlib.util as u; sys.path[:] = [p for p in sys.path if p != '$LINKS']
sys.exit(0 if u.find_spec('$m') else 1)" 2>/dev/null; then
    rm -f "$LINKS/$m" "$LINKS/$m.py"
    continue
  fi
  link "$m" || true
done

# Appended after the venv's own site-packages, so the venv's numpy/yaml win.
echo "$LINKS" > "$SITE/mucaslam-ros.pth"
# The ros2 extra's wheels hold packages of the same names (sensor_msgs, rosgraph_msgs, ...), so a ROS 1 process
# puts this folder first (mucaslam.ros.node.ros1_modules_first); the check imports the same way.
check="import sys; sys.path.insert(0, '$LINKS'); import rospy, rosbag, sensor_msgs.msg, std_msgs.msg"
if "$PY" -c "$check" 2>/dev/null; then
  echo "link-ros: ROS 1 modules linked into $LINKS ($(ls "$LINKS" | wc -l) entries)"
else
  echo "link-ros: linked $LINKS but 'import rospy, rosbag' still fails in $PY:" >&2
  "$PY" -c "$check" >&2 || true
  exit 1
fi
