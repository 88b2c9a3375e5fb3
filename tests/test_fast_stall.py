"""A fast-mode demo whose simulator is stopped for a while (SIGSTOP, then SIGCONT: what a busy
CPU does to it, only longer) must go on commanding to its end, or fail naming why.

Seen under load (load average 8-10): a fast fold-train demo bag held 38 /coil/command, the last
at model time 0.761 s of 3.5 s, and the demo said ok. Reproduced here with this stop: the bag
ended at 56 commands (model time 1.1 s) while the coil's status showed kicks at 1.65 s: the
controller commanded on, but its tail was still in flight (its recorder behind) when the demo
stopped it, and a process that exits loses what is unacknowledged; no sequence gap shows a
lost tail (main's controller now drains at stop, and the judge holds the bag to the SUMMARY's
counts). Also fixed: the simulator, stopped for longer than fast_lead_timeout (1 s wall),
counted its own absence as its controller's silence and no longer waited for it.

Real processes, real signals, real DDS; the bag is read back by rosbags (independent reader).
"""
from __future__ import annotations

import json
import os
import re
import signal
import time

import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

DURATION = 3.5
COMMAND_PERIOD = 0.02     # config/controller.yaml command_period: the steady re-send period (model time)
FAULT = 3                 # capsule_msgs/CoilDriverStatus.STATE_FAULT
STOP_WALL = 1.5           # [s] > fast_lead_timeout (1.0 s, config/sim/default.yaml): the case that faulted


def read(bag, topics: set[str]) -> dict[str, list]:
    out: dict[str, list] = {t: [] for t in topics}
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        conns = [c for c in r.connections if c.topic in topics]
        for conn, _t, raw in r.messages(connections=conns):
            out[conn.topic].append(r.deserialize(raw, conn.msgtype))
    return out


def stamp(m) -> float:
    return m.header.stamp.sec + m.header.stamp.nanosec * 1e-9


@pytest.mark.timeout(300)
def test_a_fast_demo_whose_simulator_is_stopped_past_the_lead_timeout_commands_to_its_end(ros_procs, tmp_path):
    out = tmp_path / "bag"
    demo = ros_procs.start(["./capsule", "demo", "--json", "--verbose", "-o", str(out), "--fold-train",
                            "config/fold_train_mixed.yaml", "--fast", "--duration", str(DURATION)], name="demo")
    m = demo.wait_for_line(r"children: .*", timeout=120)
    sim_pid = int(re.search(r"sim pid (\d+)", m.group(0)).group(1))
    # the controller is commanding: its cruise has begun (a product signal, not a sleep)
    demo.wait_for_line(r"phase cruise", timeout=120)
    os.kill(sim_pid, signal.SIGSTOP)
    try:
        time.sleep(STOP_WALL)   # the fault being injected is a stop of this length, not a wait
    finally:
        os.kill(sim_pid, signal.SIGCONT)
    rc = demo.wait(timeout=240)
    res = json.loads(next(line for line in reversed(demo.lines) if line.startswith("{")))
    got = read(out, {"/coil/command", "/coil/status", "/controller/status"})
    cmds, coil = got["/coil/command"], got["/coil/status"]
    faults = [(stamp(s), s.fault_reason) for s in coil if s.state == FAULT]
    print(f"demo exit {rc}; {len(cmds)} commands, last at {stamp(cmds[-1]) if cmds else None}; "
          f"driver faults {faults[:1]}; error {res.get('error')}")
    if rc != 0:
        # allowed only when the outcome names why (never "ok" with a silent controller)
        assert rc == 1 and res.get("error"), demo.output(tail=40)
        return
    assert res["lossless"], res
    assert not faults, faults
    # commands on every re-send period to the end: none missing from seq 0, the last within one
    # period (plus the lead the simulator may have over the controller's stamps) of the end
    assert [c.seq for c in cmds] == list(range(len(cmds)))
    gaps = [b - a for a, b in zip(map(stamp, cmds), map(stamp, cmds[1:]))]
    assert max(gaps) <= COMMAND_PERIOD + 1e-3 + 1e-9, max(gaps)
    assert stamp(cmds[-1]) >= DURATION - 0.1, stamp(cmds[-1])
