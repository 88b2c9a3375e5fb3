#!/usr/bin/env bash
# The upstream ROS 2 Jazzy command-line and launch tools, for tests/test_ros2cli.py and for trying
# the suite as a ROS user would from the pip install: `tests/ros2_tools/install.sh [TARGET]`
# (default <repo>/.cache/ros2-python-tools; once, a few minutes; afterwards instant). Then
# `source TARGET/env.sh` (after tools/env.sh) and `ros2 ...`, `ros2 launch ...` are the real tools.
#
# - ros2cli, launch, launch_ros, rosidl_runtime_py: the source archives in
#   ../shared/peers/ros2-python-tools (looked for beside the repo and above it, or
#   $CAPSULE_ROS2_TOOLS_SRC), installed by their install.sh into TARGET, its PyPI dependencies
#   pinned by constraints.txt beside this file;
# - composition_interfaces (./composition_interfaces: ros2/rcl_interfaces jazzy 2.0.2,
#   Apache-2.0, unchanged): launch_ros imports it and the Jazzy wheels do not ship it, so it is
#   colcon-built into TARGET/ws as tools/setup.sh builds capsule_msgs.
# Exit 0 ok (prints TARGET), 1 a step failed, 3 the source archives are not there (the test skips).
set -eu
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
target=${1:-$root/.cache/ros2-python-tools}
venv=${CAPSULE_VENV:-$root/.venv}
[ -f "$target/.capsule-complete" ] && { echo "$target"; exit 0; }

src=${CAPSULE_ROS2_TOOLS_SRC:-}
if [ -z "$src" ]; then
  d=$root
  while [ "$d" != / ]; do
    d=$(dirname "$d")
    [ -x "$d/shared/peers/ros2-python-tools/install.sh" ] && { src=$d/shared/peers/ros2-python-tools; break; }
  done
fi
[ -n "$src" ] && [ -x "$src/install.sh" ] || {
  echo "ros2_tools: no ../shared/peers/ros2-python-tools/install.sh beside or above $root" >&2; exit 3; }

PYTHON="$venv/bin/python" PIP_CONSTRAINT="$here/constraints.txt" "$src/install.sh" "$target" >/dev/null

ws=$target/ws
(
  export PATH="$venv/bin:$PATH" AMENT_PREFIX_PATH="$venv" CMAKE_PREFIX_PATH="$venv"
  export CAPSULE_NO_WS_HOOK=1 VIRTUAL_ENV="$venv"
  unset PYTHONPATH COLCON_PREFIX_PATH
  "$venv/bin/colcon" --log-base "$ws/log" build --merge-install \
    --build-base "$ws/build" --install-base "$ws/install" --base-paths "$here/composition_interfaces" \
    --event-handlers desktop_notification- terminal_title- console_stderr- \
    --cmake-args -DBUILD_TESTING=OFF "-DPython3_EXECUTABLE=$venv/bin/python3" >/dev/null
) || { echo "ros2_tools: colcon build of composition_interfaces failed (logs: $ws/log/latest_build)" >&2; exit 1; }

cat > "$target/env.sh" <<SH
# shellcheck shell=bash
# The upstream ROS 2 tools of $target on top of the suite's environment (source tools/env.sh first).
export PATH="$target/bin:\$PATH"
export PYTHONPATH="$target:$ws/install/lib/python3.11/site-packages\${PYTHONPATH:+:\$PYTHONPATH}"
export LD_LIBRARY_PATH="$ws/install/lib\${LD_LIBRARY_PATH:+:\$LD_LIBRARY_PATH}"
export AMENT_PREFIX_PATH="\${AMENT_PREFIX_PATH:+\$AMENT_PREFIX_PATH:}$ws/install"
SH
touch "$target/.capsule-complete"
echo "$target"
