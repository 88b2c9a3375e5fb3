# shellcheck shell=bash
# The project's environment, for bash: `source tools/env.sh` (./capsule, make test and
# make demo do it for you). Idempotent; safe under `set -euo pipefail`.
#
# - the venv first on PATH (CAPSULE_VENV, default <repo>/.venv);
# - the colcon workspace as sourcing ros2_ws/install/setup.bash would set it (PYTHONPATH,
#   LD_LIBRARY_PATH, AMENT_PREFIX_PATH, CMAKE_PREFIX_PATH), read from
#   ros2_ws/install/capsule_env, which tools/setup.sh writes after each build;
# - ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and RMW_IMPLEMENTATION=rmw_fastrtps_cpp unless
#   already set; FASTRTPS_DEFAULT_PROFILES_FILE=config/fastdds/capsule.xml (Fast DDS timing,
#   see that file) unless set; NUMBA_CACHE_DIR=<repo>/.cache/numba (the model's numba cache=True).
# The venv's Python applies the same settings by itself (tools/venv_hook.py); this file is
# for the shell and for programs that are not the venv's Python.

CAPSULE_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
CAPSULE_VENV="${CAPSULE_VENV:-$CAPSULE_ROOT/.venv}"
export CAPSULE_ROOT CAPSULE_VENV

# _capsule_prepend VAR PATH: put PATH first in VAR unless it is already there.
_capsule_prepend() {
  local var="$1" val="$2" cur="${!1:-}"
  case ":$cur:" in
    *":$val:"*) ;;
    *) export "$var=$val${cur:+:$cur}" ;;
  esac
}

export VIRTUAL_ENV="$CAPSULE_VENV"
_capsule_prepend PATH "$CAPSULE_VENV/bin"
_capsule_prepend AMENT_PREFIX_PATH "$CAPSULE_VENV"
_capsule_prepend CMAKE_PREFIX_PATH "$CAPSULE_VENV"

if [ -f "$CAPSULE_ROOT/ros2_ws/install/capsule_env" ]; then
  while IFS='=' read -r _capsule_var _capsule_val; do
    [ -n "$_capsule_val" ] || continue
    IFS=: read -ra _capsule_parts <<< "$_capsule_val"
    # Prepend in reverse so that the file's order is kept.
    for ((_capsule_i = ${#_capsule_parts[@]} - 1; _capsule_i >= 0; _capsule_i--)); do
      _capsule_prepend "$_capsule_var" "${_capsule_parts[_capsule_i]}"
    done
  done < "$CAPSULE_ROOT/ros2_ws/install/capsule_env"
  unset _capsule_var _capsule_val _capsule_parts _capsule_i
fi

export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
if [ -z "${FASTRTPS_DEFAULT_PROFILES_FILE:-}" ] && [ -f "$CAPSULE_ROOT/config/fastdds/capsule.xml" ]; then
  export FASTRTPS_DEFAULT_PROFILES_FILE="$CAPSULE_ROOT/config/fastdds/capsule.xml"
fi
export NUMBA_CACHE_DIR="${NUMBA_CACHE_DIR:-$CAPSULE_ROOT/.cache/numba}"
# A user's ~/.local site-packages must not shadow the pinned set.
export PYTHONNOUSERSITE=1
