#!/usr/bin/env bash
# System packages the tests and the demo need (Debian/Ubuntu): headless EGL/Mesa for the synthetic
# renderer, the GL/X11 runtime libraries pyorbslam3 links against, and Debian's ROS 1 for the live node.
# Idempotent and quick when everything is there; uses sudo when not root.
set -euo pipefail
pkgs=(libegl1 libegl-mesa0 libgl1-mesa-dri libgl1 libglx0 libopengl0 libx11-6 libxext6 libsm6 libice6
      ros-core python3-rospy python3-sensor-msgs python3-std-msgs python3-rosbag python3-message-filters python3-diagnostic-msgs)
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
[ ${#missing[@]} -eq 0 ] && exit 0
if ! command -v apt-get >/dev/null; then
  echo "system-deps: no apt-get here; install these yourself: ${missing[*]}" >&2
  exit 0
fi
SUDO=""
[ "$(id -u)" -ne 0 ] && SUDO="sudo"
echo "system-deps: installing ${missing[*]}"
$SUDO apt-get update -qq
# ROS packages are optional: if the distribution lacks them the ROS tests skip with a reason.
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null \
  || DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends \
       libegl1 libegl-mesa0 libgl1-mesa-dri libgl1 libglx0 libopengl0 libx11-6 libxext6 libsm6 libice6 >/dev/null
