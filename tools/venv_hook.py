"""Makes the colcon workspace usable from the venv's Python without sourcing anything.

tools/setup.sh copies this file into the venv's site-packages as `capsule_ws_env.py` and
adds `capsule_ws.pth`, which calls `activate(<repo root>)` at every start of that Python.
`.pth` files run in name order, so this runs before `ros_wheels_bootstrapper.pth`, the ROS
wheels' hook that re-executes Python once with LD_LIBRARY_PATH set (the dynamic loader
reads LD_LIBRARY_PATH only at process start).

What it does, from ros2_ws/install/capsule_env (written by setup.sh after each build: the
variables that sourcing install/setup.bash would add):
- appends the workspace's Python paths to sys.path (capsule_msgs and the symlinked
  sources of the ament_python packages), so edits to .py files take effect at once;
- prepends the workspace's lib/ to LD_LIBRARY_PATH (rosidl type support is dlopen()ed by
  name) and, when that was missing, clears the bootstrapper's guard so that it re-executes
  this process with it; prepends the workspace and the venv to AMENT_PREFIX_PATH;
- sets defaults that every process of the project needs, unless already set:
  ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, RMW_IMPLEMENTATION=rmw_fastrtps_cpp,
  FASTRTPS_DEFAULT_PROFILES_FILE=<repo>/config/fastdds/capsule.xml (Fast DDS timing: the
  file says why), NUMBA_CACHE_DIR=<repo>/.cache/numba.

CAPSULE_NO_WS_HOOK=1 disables it (setup.sh does, while building). It never raises: a broken
hook must not break every Python start in the venv.
"""
from __future__ import annotations

import os
import sys

_BOOTSTRAP_GUARD = "_ROS_WHEELS_BOOTSTRAP_COMPLETE"


def _split(value: str) -> list[str]:
    return [p for p in value.split(os.pathsep) if p]


def _prepend(var: str, paths: list[str]) -> bool:
    """Prepend the paths not yet in os.environ[var]; True if anything was added."""
    current = _split(os.environ.get(var, ""))
    new = [p for p in paths if p not in current]
    if new:
        os.environ[var] = os.pathsep.join(new + current)
    return bool(new)


def read_env_file(path: str) -> dict[str, list[str]]:
    """Parse capsule_env: one `NAME=path:path` per line, existing paths kept, in order."""
    values: dict[str, list[str]] = {}
    with open(path, encoding="utf-8") as f:
        for line in f:
            name, sep, value = line.rstrip("\n").partition("=")
            if sep:
                values[name] = [p for p in _split(value) if os.path.exists(p)]
    return values


def activate(root: str) -> None:
    if os.environ.get("CAPSULE_NO_WS_HOOK"):
        return
    try:
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
        profiles = os.path.join(root, "config", "fastdds", "capsule.xml")
        if not os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE") and os.path.isfile(profiles):
            os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = profiles
        os.environ.setdefault("NUMBA_CACHE_DIR", os.path.join(root, ".cache", "numba"))
        env_file = os.path.join(root, "ros2_ws", "install", "capsule_env")
        if not os.path.isfile(env_file):
            return
        values = read_env_file(env_file)
        for p in values.get("PYTHONPATH", []):
            if p not in sys.path:
                sys.path.append(p)
        _prepend("AMENT_PREFIX_PATH", values.get("AMENT_PREFIX_PATH", []) + [sys.prefix])
        if _prepend("LD_LIBRARY_PATH", values.get("LD_LIBRARY_PATH", [])):
            os.environ.pop(_BOOTSTRAP_GUARD, None)
    except Exception as exc:  # noqa: BLE001 - see module docstring
        sys.stderr.write(f"capsule_ws_env: workspace hook skipped: {exc}\n")
