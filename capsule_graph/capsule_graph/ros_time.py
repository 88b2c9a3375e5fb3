"""Model time in seconds <-> ROS time stamps (builtin_interfaces/Time, the `clock` of
rosgraph_msgs/Clock): the one place the nanosecond split is written.

Stamps are duck-typed (anything with integer `sec` and `nanosec`), so this module imports no
rclpy; `to_time` imports builtin_interfaces only when called. Seconds go to the nearest
nanosecond. Every package of the suite takes its stamps from here.
"""
from __future__ import annotations

from typing import Any

NS_PER_S = 1_000_000_000


def to_ns(t: float) -> int:
    """Seconds -> integer nanoseconds (nearest)."""
    return int(round(t * 1e9))


def split(t: float) -> tuple[int, int]:
    """Seconds -> (sec, nanosec) with 0 <= nanosec < 1e9."""
    ns = to_ns(t)
    return ns // NS_PER_S, ns % NS_PER_S


def set_stamp(stamp: Any, t: float) -> None:
    """Write t [s] into an existing Time field (a header's stamp, a Clock's clock)."""
    stamp.sec, stamp.nanosec = split(t)


def to_time(t: float) -> Any:
    """A builtin_interfaces/Time of t [s]."""
    from builtin_interfaces.msg import Time

    sec, nanosec = split(t)
    return Time(sec=sec, nanosec=nanosec)


def to_seconds(stamp: Any) -> float:
    """A Time (or anything with sec, nanosec) -> seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def stamp_ns(stamp: Any) -> int:
    """A Time -> integer nanoseconds (exact)."""
    return stamp.sec * NS_PER_S + stamp.nanosec
