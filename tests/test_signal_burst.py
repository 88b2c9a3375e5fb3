"""A node stops on SIGTERM even when a second SIGTERM lands while the first one's stop is under
way (tests/test_faults.py::test_sigkilled_demo_leaves_no_child failed once in about ten suite
runs: its demo's children get a burst of SIGTERMs from PR_SET_PDEATHSIG, and a controller was
found alive 60 s on, its main thread in six nested signal handlers, the innermost waiting for
the lock of the Event its caller was setting; capsule_graph.signals).

tests/signal_burst.py runs the node's own executable with the second SIGTERM injected where it
did the harm: inside threading.Event.set, while the Event's lock is held."""
from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest

from rosproc import REPO_ROOT

INSTALL = REPO_ROOT / "ros2_ws" / "install" / "lib"
BURST = str(Path(__file__).with_name("signal_burst.py"))
NODES = {   # waiting for a recorder that never comes: their bring-up wait, where the demo's SIGKILL found them
    "control": (INSTALL / "capsule_control" / "controller_node",
                ["--wait-for-recorder", "nobody", "--recorder-timeout", "120"], "controller ready"),
    "sim": (INSTALL / "capsule_sim" / "sim_node",
            ["--ros-args", "-p", "fold:=case3", "-p", "duration:=30", "-p", "wait_for_recorder:=nobody"],
            "waiting for the recorder"),
}


@pytest.mark.parametrize("name", sorted(NODES))
def test_a_node_stops_when_a_second_sigterm_lands_inside_the_first_ones_stop(ros_procs, name):
    exe, args, ready = NODES[name]
    node = ros_procs.start([sys.executable, BURST, str(exe), *args], name=name)
    node.wait_for_line(ready, timeout=120)
    node.send_signal(signal.SIGUSR2)
    node.wait_for_line(r"^signal_burst: armed", timeout=30)
    node.send_signal(signal.SIGTERM)
    node.wait_for_line(r"^signal_burst: a second SIGTERM", timeout=30)
    try:
        node.wait(timeout=30)
    except subprocess.TimeoutExpired:
        raise AssertionError(f"{name} still running 30 s after its SIGTERMs:\n{node.output(tail=20)}") from None
