"""A required part is alive while its process runs and found frozen once it stops (issue 23):
its `~/alive` (capsule_graph.liveliness, AUTOMATIC liveliness asserted by Fast DDS's own thread)
as the demo's watcher hears it (capsule_bringup.liveness.LivenessWatch), over DDS between real
processes.

The race this closes: a live part was called frozen when its liveliness, asserted from Python,
waited longer than the lease (a controller at load 19). The starved extreme is a part whose
Python holds the GIL: one C call that never lets go of it, longer than the lease.
"""
from __future__ import annotations

import os
import signal
import subprocess
import threading

from capsule_graph import qos

PART = r"""
import sys, time
import rclpy
from capsule_graph.liveliness import announce
rclpy.init()
node = rclpy.create_node("capsule_test_part")
alive = announce(node)
print("READY", flush=True)
sys.stdin.readline()
t = time.monotonic(); sum(range(10 ** 6)); per = (time.monotonic() - t) / 10 ** 6
t = time.monotonic()
sum(range(int(LEASE * 3 / per)))   # one C call: the GIL held throughout, no Python thread runs
print(f"HELD {time.monotonic() - t:.3f}", flush=True)
sys.stdin.readline()
"""


def test_a_part_holding_the_gil_stays_alive_and_a_sigstopped_one_is_found_frozen(ros_procs):
    from capsule_bringup.liveness import LivenessWatch
    lost: list[tuple[str, str]] = []
    lapsed = threading.Event()

    def on_lost(name: str, why: str) -> None:
        lost.append((name, why))
        lapsed.set()

    part = ros_procs.start_python(["-c", PART.replace("LEASE", repr(qos.LIVELINESS_LEASE))], name="part",
                                  stdin=subprocess.PIPE)
    part.wait_for_line(r"READY", timeout=60)
    watch = LivenessWatch(int(os.environ["ROS_DOMAIN_ID"]), {"part": "/capsule_test_part"}, on_lost)
    try:
        assert watch.wait_alive("part", timeout=30), "the watcher never saw the part alive"
        part.popen.stdin.write("\n")
        part.popen.stdin.flush()
        held = float(part.wait_for_line(r"HELD ([0-9.]+)", timeout=120).group(1))
        # the precondition of what follows: the GIL was held for longer than a lease
        assert held > 2 * qos.LIVELINESS_LEASE, f"held the GIL only {held} s: proves nothing"
        assert not lost, lost
        os.kill(part.pid, signal.SIGSTOP)
        try:
            assert lapsed.wait(30), "a SIGSTOPped part was not found frozen"
        finally:
            os.kill(part.pid, signal.SIGCONT)
        assert lost[0][0] == "part" and lost[0][1].startswith("part froze: its liveliness on "
                                                              "/capsule_test_part/alive"), lost
    finally:
        watch.close()
    part.popen.stdin.write("\n")
    part.popen.stdin.flush()
    assert part.wait(timeout=30) == 0, part.output()
