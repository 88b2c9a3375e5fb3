"""A node's own options beside the standard ROS arguments: `recorder -o bags/x --suite
--ros-args -r __node:=rec -p use_sim_time:=true --log-level debug`, as `ros2 run` passes them.

Pure (no rclpy): `split` separates the two, so argparse sees only the node's options and
rclpy.init gets every `--ros-args ... [--]` block unchanged (remaps, `__ns`, `-p`,
`--params-file`, `--log-level`).
"""
from __future__ import annotations


def split(argv: list[str]) -> tuple[list[str], list[str]]:
    """(the node's own arguments, the ROS arguments: each `--ros-args` block up to a `--`)."""
    own: list[str] = []
    ros: list[str] = []
    inside = False
    for arg in argv:
        if arg == "--ros-args":
            inside = True
            ros.append(arg)
        elif inside and arg == "--":
            inside = False
        elif inside:
            ros.append(arg)
        else:
            own.append(arg)
    return own, ros


def parameters(ros_args: list[str]) -> tuple[list[str], list[tuple[str, str]]]:
    """The parameter files (`--params-file FILE`) and the `-p NAME:=VALUE` items of ROS
    arguments, in order, for a node that checks its whole configuration before rclpy starts
    (the controller). VALUE is YAML text, as rcl reads it."""
    files: list[str] = []
    items: list[tuple[str, str]] = []
    it = iter(ros_args)
    for arg in it:
        if arg in ("-p", "--param"):
            name, _, value = next(it, "").partition(":=")
            items.append((name, value))
        elif arg == "--params-file":
            files.append(next(it, ""))
    return files, items
