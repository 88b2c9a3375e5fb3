"""A required part is alive while its loop runs, also through a long pass of it, and found
frozen once it is stopped or its loop is stuck (issue 23): its `~/alive`
(capsule_graph.liveliness: MANUAL_BY_TOPIC, asserted by a thread of its own while the loop
beats) as the demo's watcher hears it (capsule_bringup.liveness.LivenessWatch), over DDS between
real processes.

The races this closes: a live part was called frozen when its liveliness, asserted from its
executor, waited longer than the lease behind its other callbacks (a controller at load 19); and
a live recorder was called frozen at the end of a demo when the controller's writer left the
graph as its lease ran out (Fast DDS, one participant watching both: capsule_bringup.liveness).
"""
from __future__ import annotations

import os
import signal
import subprocess
import threading

from capsule_graph import liveliness, qos

PART = r"""
import select, sys, time
import rclpy
from capsule_graph.liveliness import Heartbeat
rclpy.init()
node = rclpy.create_node(sys.argv[1])
hb = Heartbeat(node)
print("READY", flush=True)
while True:
    hb.beat()                      # the part's work loop
    if not select.select([sys.stdin], [], [], 0.05)[0]:
        continue
    cmd = sys.stdin.readline().strip()
    if cmd == "busy":              # one pass of the loop longer than a lease (pure Python: the GIL
        t = time.monotonic()       # changes hands every 5 ms, as in any long callback)
        while time.monotonic() - t < __BUSY__:
            pass
        print(f"BUSY {time.monotonic() - t:.3f}", flush=True)
    elif cmd == "stuck":           # the loop blocks: no more beats
        print("STUCK", flush=True)
        sys.stdin.readline()           # the test waits for RESUMED before its next line: select()
        print("RESUMED", flush=True)   # cannot see one that readline() read ahead into its buffer
    else:
        break
hb.close()
node.destroy_node()
rclpy.shutdown()
"""
# a part that leaves the graph OFFSET s after its lease would have run out (negative: before),
# as often as the test says; between rounds it asserts again for a second, as a new writer
LEAVING = r"""
import sys, time
import rclpy
from std_msgs.msg import Empty
from capsule_graph.qos import LIVELINESS, LIVELINESS_LEASE
rclpy.init()
node = rclpy.create_node(sys.argv[1])
print("READY", flush=True)
for line in sys.stdin:
    if not line.startswith("leave"):
        break
    pub = node.create_publisher(Empty, "~/alive", LIVELINESS)
    for _ in range(10):
        pub.assert_liveliness()
        time.sleep(0.1)
    pub.assert_liveliness()
    last = time.monotonic()
    time.sleep(max(0.0, last + LIVELINESS_LEASE + float(line.split()[1]) - time.monotonic()))
    node.destroy_publisher(pub)
    print("LEFT", flush=True)
node.destroy_node()
rclpy.shutdown()
"""
BUSY = 1.5 * qos.LIVELINESS_LEASE   # longer than a lease, shorter than liveliness.STUCK_AFTER


def _part(ros_procs, name: str):
    p = ros_procs.start_python(["-c", PART.replace("__BUSY__", repr(BUSY)), name], name=name, stdin=subprocess.PIPE)
    p.wait_for_line(r"READY", timeout=60)
    return p


def _say(p, line: str) -> None:
    p.popen.stdin.write(line + "\n")
    p.popen.stdin.flush()


def test_a_long_loop_pass_stays_alive_and_a_stopped_or_stuck_part_is_found_frozen(ros_procs):
    from capsule_bringup.liveness import LivenessWatch
    assert qos.LIVELINESS_LEASE < BUSY < liveliness.STUCK_AFTER
    lost: dict[str, str] = {}
    cond = threading.Condition()

    def on_lost(name: str, why: str) -> None:
        with cond:
            lost[name] = why
            cond.notify_all()

    busy, stopped = _part(ros_procs, "capsule_test_busy"), _part(ros_procs, "capsule_test_stopped")
    watch = LivenessWatch(int(os.environ["ROS_DOMAIN_ID"]),
                          {"busy": "/capsule_test_busy", "stopped": "/capsule_test_stopped"}, on_lost)
    try:
        assert watch.wait_alive("busy", 30) and watch.wait_alive("stopped", 30), "never heard alive"
        _say(busy, "busy")
        held = float(busy.wait_for_line(r"BUSY ([0-9.]+)", timeout=60).group(1))
        assert held >= BUSY, held     # the precondition: one pass longer than a lease
        assert not lost, lost         # ... and the part was not called frozen
        os.kill(stopped.pid, signal.SIGSTOP)
        try:
            with cond:
                assert cond.wait_for(lambda: "stopped" in lost, 30), "a SIGSTOPped part was not found"
        finally:
            os.kill(stopped.pid, signal.SIGCONT)
        _say(busy, "stuck")
        busy.wait_for_line(r"STUCK", timeout=30)
        with cond:
            assert cond.wait_for(lambda: "busy" in lost, 30), "a part whose loop is stuck was not found"
        for name, topic in (("stopped", "/capsule_test_stopped/alive"), ("busy", "/capsule_test_busy/alive")):
            assert lost[name].startswith(f"{name} froze: its liveliness on {topic}"), lost
    finally:
        watch.close()
    _say(busy, "resume")
    busy.wait_for_line(r"RESUMED", timeout=30)
    for p in (busy, stopped):
        _say(p, "quit")
        assert p.wait(timeout=30) == 0, p.output()


def test_a_part_that_leaves_the_graph_as_its_lease_runs_out_makes_no_other_part_look_frozen(ros_procs):
    """The end of a demo: the controller's writer left the graph within one assertion period of
    its lease's end (its assertions end liveliness.STUCK_AFTER after its loop, about when its drain
    ends), and Fast DDS's timer, armed at that deadline, then declared the recorder not alive:
    "record froze" in a run nobody froze (bench/liveliness_crosstalk.py counts it)."""
    from capsule_bringup.liveness import LivenessWatch
    lost: dict[str, str] = {}

    def on_lost(name: str, why: str) -> None:
        lost[name] = why

    staying = _part(ros_procs, "capsule_test_staying")
    leaving = ros_procs.start_python(["-c", LEAVING, "capsule_test_leaving"], name="leaving", stdin=subprocess.PIPE)
    leaving.wait_for_line(r"READY", timeout=60)
    watch = LivenessWatch(int(os.environ["ROS_DOMAIN_ID"]),
                          {"staying": "/capsule_test_staying", "leaving": "/capsule_test_leaving"}, on_lost)
    try:
        assert watch.wait_alive("staying", 30), "never heard alive"
        for offset in (-0.06, -0.04, -0.02, -0.01, -0.005, -0.03):
            n = len(leaving.lines)
            _say(leaving, f"leave {offset}")
            leaving.wait_for_line(r"LEFT", timeout=30, start=n)
            threading.Event().wait(0.5)   # past the deadline the leaving writer held
        assert watch.wait_alive("leaving", 0), "the leaving part was never heard alive"
        assert "staying" not in lost, lost
    finally:
        watch.close()
    for p in (staying, leaving):
        _say(p, "quit")
        assert p.wait(timeout=30) == 0, p.output()
