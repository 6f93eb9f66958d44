# shellcheck shell=bash
# Decide which ROS 2 Jazzy this workspace uses; sourced by the other scripts.
#   system: a sourced apt install (/opt/ros/jazzy/setup.bash) -> use it, venv on top of it
#   wheels: nothing sourced -> the ros-jazzy-* wheels from PyPI inside .venv
if [ "${ROS_DISTRO:-}" = "jazzy" ] && [ -n "${AMENT_PREFIX_PATH:-}" ] \
   && python3 -c "import rclpy" >/dev/null 2>&1; then
  RHOMORPH_ROS_MODE=system
else
  RHOMORPH_ROS_MODE=wheels
fi
export RHOMORPH_ROS_MODE
