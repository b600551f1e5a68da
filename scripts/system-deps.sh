#!/usr/bin/env bash
# System packages the tests and the demo need (Debian/Ubuntu): headless EGL/Mesa for the synthetic
# renderer, the GL/X11 runtime libraries pyorbslam3 links against, and Debian's ROS 1 for the live node.
# The list is the package column of the map at the end of this script (groups `gl`, `ros` and `opt`), which
# also says which command / library / module each package is for; tests/repo/test_system_deps.py checks it.
#
#   scripts/system-deps.sh          install what is missing (sudo when not root)
#   scripts/system-deps.sh --list   print the packages it installs, one per line: GROUP PACKAGE
#   scripts/system-deps.sh --map    print the map (SYSTEM_DEPS_LIST=FILE reads another map instead)
#
# Idempotent and quick when everything is there (one dpkg-query). GL packages are mandatory; a ROS package
# the distribution does not have is left out with a WARNING (the ROS tests then skip with a reason).
# Installs with --no-install-recommends: whatever is needed must be in the list or in its Depends.
set -euo pipefail
LIST="${SYSTEM_DEPS_LIST:-the map in $0}"

the_map() {  # the map: from SYSTEM_DEPS_LIST when set (the tests' edited copies), else the one below
  if [ -n "${SYSTEM_DEPS_LIST:-}" ]; then cat "$SYSTEM_DEPS_LIST"; else sed -n '/^: <<.MAP.$/,/^MAP$/{//!p}' "$0"; fi
}
if [ "${1:-}" = "--map" ]; then the_map; exit 0; fi

gl=() ros=()
while read -r kind name pkg group _; do
  case "$kind" in ''|'#'*) continue ;; esac
  [ -n "$group" ] || { echo "system-deps: $LIST: bad line: $kind $name $pkg" >&2; exit 2; }
  case "$group" in
    gl)  [[ " ${gl[*]} " == *" $pkg "* ]] || gl+=("$pkg") ;;
    ros|opt) [[ " ${ros[*]} " == *" $pkg "* ]] || ros+=("$pkg") ;;  # opt: optional like ROS, not ROS
    dep|venv) ;;
    *) echo "system-deps: $LIST: unknown group '$group' for $name" >&2; exit 2 ;;
  esac
done < <(the_map)

if [ "${1:-}" = "--list" ]; then
  for p in "${gl[@]}"; do echo "gl $p"; done
  for p in "${ros[@]}"; do echo "ros $p"; done
  exit 0
fi

installed() {  # installed PKG...: print those of PKG that are installed
  # dpkg-query exits 1 when one of them is unknown to dpkg (never installed): not an error here
  { dpkg-query -W -f='${Package} ${Status}\n' "$@" 2>/dev/null || true; } | awk '$NF == "installed" {print $1}'
}
missing_of() {  # missing_of PKG...: print those of PKG that are not installed
  local have p
  [ $# -gt 0 ] || return 0
  have=" $(installed "$@" | tr '\n' ' ') "
  for p in "$@"; do [[ "$have" == *" $p "* ]] || echo "$p"; done
}

mapfile -t miss_gl < <(missing_of "${gl[@]}")
mapfile -t miss_ros < <(missing_of "${ros[@]}")
[ ${#miss_gl[@]} -eq 0 ] && [ ${#miss_ros[@]} -eq 0 ] && exit 0

if ! command -v apt-get >/dev/null; then
  echo "system-deps: WARNING: no apt-get here; install these yourself: ${miss_gl[*]} ${miss_ros[*]}" >&2
  exit 0
fi
SUDO=""
[ "$(id -u)" -ne 0 ] && SUDO="sudo"
# wait for another apt (a new machine's own updates, a second install beside this one) instead of failing at once
APT_WAIT=(-o DPkg::Lock::Timeout=600)
# the timeout covers dpkg's lock, not always the package lists' lock that `update` takes: retry that
for try in $(seq 1 30); do
  $SUDO apt-get "${APT_WAIT[@]}" update -qq && break
  [ "$try" -eq 30 ] && { echo "system-deps: ERROR: apt-get update failed 30 times; is another apt still running?" >&2; exit 1; }
  echo "system-deps: apt-get update failed (another apt holds its lock?); retrying in 20 s" >&2
  sleep 20
done

# ROS packages are optional only where the distribution lacks them: say so loudly, install the rest.
want=("${miss_gl[@]}")
for p in "${miss_ros[@]}"; do
  # (no `| grep -q`: under pipefail its early exit would fail the pipeline with SIGPIPE)
  cand="$(LC_ALL=C apt-cache policy "$p" 2>/dev/null | sed -n 's/^ *Candidate: *//p')"
  if [ -n "$cand" ] && [ "$cand" != "(none)" ]; then
    want+=("$p")
  else
    echo "system-deps: WARNING: this distribution has no package '$p' (optional: ROS 1 or the viewer's browser); the tests that need it will skip" >&2
  fi
done
[ ${#want[@]} -eq 0 ] && exit 0
echo "system-deps: installing ${want[*]}"
$SUDO env DEBIAN_FRONTEND=noninteractive apt-get "${APT_WAIT[@]}" install -y -qq --no-install-recommends "${want[@]}" >/dev/null
mapfile -t still < <(missing_of "${want[@]}")
if [ ${#still[@]} -ne 0 ]; then
  echo "system-deps: ERROR: still not installed: ${still[*]}" >&2
  exit 1
fi
exit 0

# The map, read by the_map above (never executed: the script exits before it).
: <<'MAP'
# What the tests, the demo and the package run or load from Debian, and the package that provides it.
# The one list: this script installs the package column of the `gl`, `ros` and `opt` lines, and
# tests/repo/test_system_deps.py checks this map against what the code calls and what dpkg says.
#
#   kind  name  debian-package  group
#
# kind   cmd: an executable (name on PATH, or an absolute path); lib: a shared library (a soname ldconfig
#        knows, or a path glob); py: a Python module from Debian's dist-packages (scripts/link-ros.sh);
#        meta: a package installed for its own sake (name is "-").
# group  gl:  mandatory (the synthetic renderer, pyorbslam3): system-deps.sh fails if it cannot install it.
#        ros: installed when the distribution has it; missing from it -> a WARNING line, the ROS tests skip.
#        opt: the same for a package outside ROS (the viewer screenshot's browser); its test skips without it.
#        venv: not Debian at all: a command of a Python package the venv installs (package = its PyPI name).
#        dep: not installed by name: it must come in through the Depends of the gl/ros packages (the check
#             verifies that it is in their `apt-cache depends --recurse` closure).
# Installed with --no-install-recommends, so every package needed has to be here or in that closure.

# --- headless EGL/Mesa for moderngl (glcontext dlopens libEGL/libGL; Mesa's EGL vendor + llvmpipe) ---
lib   libEGL.so.1               libegl1                  gl
lib   libEGL_mesa.so.0          libegl-mesa0             gl
lib   /usr/lib/*/dri/swrast_dri.so  libgl1-mesa-dri      gl
lib   libGL.so.1                libgl1                   gl
# --- what pyorbslam3's _core links against outside its own wheel ---
lib   libGLX.so.0               libglx0                  gl
lib   libOpenGL.so.0            libopengl0               gl
lib   libX11.so.6               libx11-6                 gl
lib   libXext.so.6              libxext6                 gl
lib   libSM.so.6                libsm6                   gl
lib   libICE.so.6               libice6                  gl
lib   libGLdispatch.so.0        libglvnd0                dep
lib   libxcb.so.1               libxcb1                  dep
lib   libuuid.so.1              libuuid1                 dep

# --- Debian ROS 1: commands the tests and mucaslam.ros run ---
meta  -                         ros-core                 ros
cmd   rosmaster                 python3-rosmaster        ros
cmd   roscore                   python3-roslaunch        ros
cmd   roslaunch                 python3-roslaunch        ros
cmd   rosbag                    python3-rosbag           ros
cmd   rosrun                    rosbash                  ros
# rosrun is a bash script that calls these two
cmd   rospack                   rospack-tools            dep
cmd   catkin_find               catkin                   dep
# test_ros_integration reads a bag with Debian's own interpreter
cmd   /usr/bin/python3          python3                  dep
# --- Debian ROS 1 Python modules the code imports (through scripts/link-ros.sh) ---
py    rospy                     python3-rospy            ros
py    rosgraph                  python3-rosgraph         ros
py    rosbag                    python3-rosbag           ros
py    sensor_msgs               python3-sensor-msgs      ros
py    std_msgs                  python3-std-msgs         ros
py    diagnostic_msgs           python3-diagnostic-msgs  ros
py    nav_msgs                  python3-nav-msgs         ros
py    geometry_msgs             python3-geometry-msgs    ros
py    tf2_msgs                  python3-tf2-msgs         ros
py    message_filters           python3-message-filters  ros
# helpers rospy/rosbag import that link-ros.sh links when the venv lacks them
py    Cryptodome                python3-pycryptodome     dep
py    gnupg                     python3-gnupg            dep
py    netifaces                 python3-netifaces        dep
py    defusedxml                python3-defusedxml       dep
py    docutils                  python3-docutils         dep
py    distro                    python3-distro           dep

# --- not from Debian: commands of the venv's own Python packages (installed by pip, listed so the scan knows) ---
cmd   torchrun                  torch                    venv
# --- a private network namespace for tests/ros/test_ros2_loopback.py (it skips without them) ---
cmd   unshare                   util-linux               opt
cmd   ip                        iproute2                 opt
# --- headless Chromium for the Rerun web-viewer screenshot (experiments/rerun_screenshot.py) ---
cmd   chromium                  chromium                 opt
MAP
