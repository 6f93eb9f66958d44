# shellcheck shell=bash
# Where the upstream ros2 tools come from and where they are built; sourced by env.sh and
# ros2_tools.sh (needs $_ws = the workspace). Sets, for the wheels path only:
#   RHOMORPH_ROS2_TOOLS_SRC     the folder of the archives (empty if none was found)
#   RHOMORPH_ROS2_TOOLS_PREFIX  their install space (a merged colcon install inside .venv)
# The archives are looked for in $RHOMORPH_ROS2_TOOLS_ARCHIVES if it is set (and only there:
# set it to an empty folder to act as a machine without them), else in ../shared/ros2-tools beside
# this checkout, then beside the main checkout of a git worktree.
_rt_found=
if [ -n "${RHOMORPH_ROS2_TOOLS_ARCHIVES+set}" ]; then
  _rt_dirs=("$RHOMORPH_ROS2_TOOLS_ARCHIVES")
else
  _rt_dirs=("$_ws/../shared/ros2-tools"
    "$(dirname "$(git -C "$_ws" rev-parse --path-format=absolute --git-common-dir 2>/dev/null || echo /nonexistent/.git)")/../shared/ros2-tools")
fi
for _rt_dir in "${_rt_dirs[@]}"; do
  if [ -n "$_rt_dir" ] && compgen -G "$_rt_dir/ros2cli-*.tar.gz" >/dev/null; then
    _rt_found="$(cd "$_rt_dir" && pwd)"
    break
  fi
done
export RHOMORPH_ROS2_TOOLS_SRC="$_rt_found"
# Inside the venv: cached like it, removed with it (make distclean), shared by the git
# worktrees that share one venv, and ignored by git. The real path, so that the scripts'
# shebangs and the setup files name a path that exists from every checkout.
if [ -e "$_ws/.venv" ]; then
  export RHOMORPH_ROS2_TOOLS_PREFIX="$(cd "$_ws/.venv" && pwd -P)/ros2-tools/install"
else
  export RHOMORPH_ROS2_TOOLS_PREFIX="$_ws/.venv/ros2-tools/install"
fi
unset _rt_found _rt_dir _rt_dirs
