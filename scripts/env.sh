# Source this file: puts the ufo venv (the ROS 2 Jazzy prefix) and the built workspace on the paths.
# Usage: . scripts/env.sh
UFO_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export UFO_ROOT
export VIRTUAL_ENV="$UFO_ROOT/.venv"
export PATH="$VIRTUAL_ENV/bin:$PATH"
export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export CMAKE_PREFIX_PATH="$VIRTUAL_ENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
# Loopback-only DDS keeps runs on one machine private and fast.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export MPLBACKEND=Agg
if [ -f "$UFO_ROOT/ufo_ws/install/setup.bash" ]; then
  # colcon's setup scripts read unset variables: source them without nounset.
  case $- in *u*) _ufo_nounset=1; set +u ;; *) _ufo_nounset= ;; esac
  # shellcheck disable=SC1091
  . "$UFO_ROOT/ufo_ws/install/setup.bash"
  [ -n "$_ufo_nounset" ] && set -u
  unset _ufo_nounset
fi
