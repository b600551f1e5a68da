#!/usr/bin/env bash
# System packages the tests and the demo need (Debian/Ubuntu): headless EGL/Mesa for the synthetic
# renderer, the GL/X11 runtime libraries pyorbslam3 links against, and Debian's ROS 1 for the live node.
# The list is the package column of scripts/system-deps.txt (groups `gl` and `ros`), which also says
# which command / library / module each package is for; tests/repo/test_system_deps.py checks it.
#
#   scripts/system-deps.sh          install what is missing (sudo when not root)
#   scripts/system-deps.sh --list   print the packages it installs, one per line: GROUP PACKAGE
#
# Idempotent and quick when everything is there (one dpkg-query). GL packages are mandatory; a ROS package
# the distribution does not have is left out with a WARNING (the ROS tests then skip with a reason).
# Installs with --no-install-recommends: whatever is needed must be in the list or in its Depends.
set -euo pipefail
LIST="${SYSTEM_DEPS_LIST:-$(dirname "${BASH_SOURCE[0]}")/system-deps.txt}"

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
done < "$LIST"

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
$SUDO apt-get update -qq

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
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${want[@]}" >/dev/null
mapfile -t still < <(missing_of "${want[@]}")
if [ ${#still[@]} -ne 0 ]; then
  echo "system-deps: ERROR: still not installed: ${still[*]}" >&2
  exit 1
fi
