"""capsule_coil.ros_time: seconds <-> builtin_interfaces/Time, checked by hand values."""
from __future__ import annotations

import pytest

from capsule_graph.ros_time import set_stamp, split, stamp_ns, to_ns, to_seconds, to_time


@pytest.mark.parametrize("t, sec, nanosec", [
    (0.0, 0, 0),
    (1.5, 1, 500_000_000),
    (2.9999999996, 3, 0),                 # nearest nanosecond carries into the seconds
    (0.001, 0, 1_000_000),
    (12345.000000001, 12345, 1),
])
def test_seconds_split_to_the_nearest_nanosecond(t, sec, nanosec):
    assert split(t) == (sec, nanosec)
    assert to_ns(t) == sec * 1_000_000_000 + nanosec


def test_time_message_round_trip():
    from builtin_interfaces.msg import Time
    m = to_time(1.25)
    assert isinstance(m, Time) and (m.sec, m.nanosec) == (1, 250_000_000)
    assert to_seconds(m) == 1.25 and stamp_ns(m) == 1_250_000_000
    from rosgraph_msgs.msg import Clock
    c = Clock()
    set_stamp(c.clock, 7.000000002)
    assert (c.clock.sec, c.clock.nanosec) == (7, 2)
