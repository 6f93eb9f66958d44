#!/usr/bin/env bash
# Build the upstream ROS 2 Jazzy tools (ros2cli, launch, launch_ros, rosidl_runtime_py,
# composition_interfaces, tf2_msgs) from the archives in ../shared/ros2-tools into their own
# install space, once: the build is keyed on the archives' content (and the interpreter and
# the rosidl pins it compiles against); nothing is rebuilt when nothing changed.
#   - a sourced apt Jazzy (RHOMORPH_ROS_MODE=system): its own tools are used, nothing built;
#   - no archives found: nothing built, and the tests say which tool tests did not run.
# The archives are read only; they are unpacked into the build space. See README "Setup".
set -euo pipefail
_ws="$(cd "$(dirname "$0")/.." && pwd)"
cd "$_ws"
. scripts/ros_mode.sh
if [ "$RHOMORPH_ROS_MODE" = system ]; then
  echo "ros2-tools: using the sourced Jazzy's ros2 CLI and launch (nothing to build)"
  exit 0
fi
. scripts/ros2_tools_paths.sh
if [ -z "$RHOMORPH_ROS2_TOOLS_SRC" ]; then
  echo "ros2-tools: no archives (../shared/ros2-tools) and no sourced Jazzy: the tests through" \
       "the ros2 CLI and launch will not run (everything else does)"
  exit 0
fi
PACKAGES=(composition_interfaces rosidl_runtime_py tf2_msgs launch launch_xml launch_yaml
  launch_ros ros2cli ros2pkg ros2run ros2node ros2topic ros2service ros2param ros2action
  ros2interface ros2launch ros2lifecycle)
# Test-only packages in the same source trees: colcon must not look for them. launch_testing
# and launch_testing_ros are only the tools' own test dependencies, and they register pytest
# plugins written for an older pytest ("pytest_pycollect_makemodule(path)"), which stop our
# pytest 9 at start-up.
IGNORED=(ros2cli_test_interfaces ros2lifecycle_test_fixtures test_launch_ros
  test_launch_testing launch_testing_ament_cmake launch_pytest launch_testing launch_testing_ros)
VENV="$(cd .venv && pwd -P)"
PY="$VENV/bin/python"
base="$(dirname "$RHOMORPH_ROS2_TOOLS_PREFIX")"
stamp="$base/.stamp"
key="$( { (cd "$RHOMORPH_ROS2_TOOLS_SRC" && sha256sum ./*.tar.gz);
          echo "${PACKAGES[*]} / ${IGNORED[*]}";
          "$PY" -c 'import sys; print(sys.version_info[:2])';
          grep -iE '^(ros-jazzy-)?(rosidl|rcl|rmw|rcutils)' requirements/constraints.txt || true; } \
        | sha256sum | cut -c1-16)"
up_to_date() {
  [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$key" ] && [ -x "$RHOMORPH_ROS2_TOOLS_PREFIX/bin/ros2" ]
}
if up_to_date; then
  echo "ros2-tools: up to date ($RHOMORPH_ROS2_TOOLS_PREFIX)"
  exit 0
fi
mkdir -p "$base"
# One build at a time: git worktrees share the venv and may run `make` together.
exec 9>"$base.lock"
flock 9
if up_to_date; then
  echo "ros2-tools: up to date ($RHOMORPH_ROS2_TOOLS_PREFIX, built by another run)"
  exit 0
fi
echo "ros2-tools: building ${#PACKAGES[@]} packages from $RHOMORPH_ROS2_TOOLS_SRC into $RHOMORPH_ROS2_TOOLS_PREFIX"
start=$(date +%s)
rm -rf "$base/src" "$base/build" "$RHOMORPH_ROS2_TOOLS_PREFIX" "$stamp" "$base/log"
mkdir -p "$base/src"
for a in "$RHOMORPH_ROS2_TOOLS_SRC"/*.tar.gz; do
  d="$base/src/$(basename "$a" .tar.gz)"
  mkdir -p "$d"
  tar -xzf "$a" -C "$d"
done
# Only the venv underneath (the ros-jazzy-* wheels are its ament prefix), never this
# workspace's install/: the tools must not depend on what they are used to test.
unset COLCON_PREFIX_PATH PYTHONPATH AMENT_CURRENT_PREFIX
export VIRTUAL_ENV="$VENV" PATH="$VENV/bin:$PATH" AMENT_PREFIX_PATH="$VENV" CMAKE_PREFIX_PATH="$VENV"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
cd "$base"
"$PY" -m colcon --log-base "$base/log" build --merge-install \
  --base-paths "$base/src" --build-base "$base/build" --install-base "$RHOMORPH_ROS2_TOOLS_PREFIX" \
  --packages-select "${PACKAGES[@]}" --packages-ignore "${IGNORED[@]}" \
  --event-handlers console_cohesion- summary+ \
  --cmake-args -DBUILD_TESTING=OFF
# The build space and the unpacked sources are not needed to use the install space.
rm -rf "$base/src" "$base/build"
echo "$key" > "$stamp"
echo "ros2-tools: built in $(( $(date +%s) - start )) s, $(du -sh "$RHOMORPH_ROS2_TOOLS_PREFIX" | cut -f1) installed"
