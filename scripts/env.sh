# shellcheck shell=bash
# Source this to get the workspace environment: the ROS 2 Jazzy in use, .venv, install/.
#   . scripts/env.sh
_ws="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
. "$_ws/scripts/ros_mode.sh"
export VIRTUAL_ENV="$_ws/.venv"
export PATH="$VIRTUAL_ENV/bin:$PATH"
if [ "$RHOMORPH_ROS_MODE" = wheels ]; then
  # The venv is the ament prefix of the wheels (share/<pkg>, lib/lib*.so).
  export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
  export CMAKE_PREFIX_PATH="$VIRTUAL_ENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
  export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
fi
# Fast DDS without intra-process delivery (see the file for why), unless a profile is set.
if [ -z "${FASTRTPS_DEFAULT_PROFILES_FILE:-}" ] && [ -z "${FASTDDS_DEFAULT_PROFILES_FILE:-}" ]; then
  export FASTRTPS_DEFAULT_PROFILES_FILE="$_ws/src/rhomorph_bringup/config/fastdds_no_intraprocess.xml"
fi
if [ "$RHOMORPH_ROS_MODE" = wheels ]; then
  # The upstream ros2 CLI and launch, built by scripts/ros2_tools.sh (if archives were found),
  # under the workspace: `ros2 run/launch/action/topic/param/interface` find our packages.
  . "$_ws/scripts/ros2_tools_paths.sh"
  if [ -f "$RHOMORPH_ROS2_TOOLS_PREFIX/local_setup.bash" ]; then
    case $- in *u*) _had_u=1; set +u ;; *) _had_u= ;; esac
    # shellcheck disable=SC1091
    . "$RHOMORPH_ROS2_TOOLS_PREFIX/local_setup.bash"
    [ -n "$_had_u" ] && set -u
    unset _had_u
  fi
fi
if [ -f "$_ws/install/setup.bash" ]; then
  # colcon's setup scripts read unset variables: never source them under `set -u`.
  case $- in *u*) _had_u=1; set +u ;; *) _had_u= ;; esac
  # shellcheck disable=SC1091
  . "$_ws/install/setup.bash" 2>/dev/null
  [ -n "$_had_u" ] && set -u
  unset _had_u
fi
unset _ws
