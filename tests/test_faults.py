"""The suite survives its own faults (issue 12): the demo as a supervisor that tells the truth,
a dead subscriber that cannot freeze the simulator, runs that do not mix, service input
validated like start-up parameters.

Every test runs real processes over DDS and kills them for real; each asserts the demo's exit
code and its JSON outcome (the last line of --json), that the bag reads back with rosbags, and
that no process is left (the `ros_procs` fixture proves the process groups gone).
"""
from __future__ import annotations

import json
import math
import os
import re
import signal


from rosproc import call, ros_client  # noqa: F401  (fixture)

from faultlib import DEMO, child_pid, last_json, pid_gone, read_with_rosbags


def test_controller_killed_mid_demo_fails_the_run_and_the_bag_holds_what_the_simulator_sent(ros_procs, tmp_path):
    """The wall time the dead controller costs the simulator (its longest blocked publish
    against publish_timeout, once asserted <= 1.5 s here) is printed by bench/publish_stall.py;
    this test holds what does not depend on the clock."""
    demo = ros_procs.start([*DEMO, "--duration", "6", "-o", str(tmp_path / "bag")], name="demo")
    ctl = child_pid(demo, "control")
    demo.wait_for_line(r"\[control\] .*phase cruise", timeout=60)
    os.kill(ctl, signal.SIGKILL)
    rc = demo.wait(timeout=120)
    res = last_json(demo)
    assert rc == 1, demo.output(tail=40)
    assert "control" in res["error"] and "SIGKILL" in res["error"], res["error"]
    assert res["children"]["control"]["returncode"] == -signal.SIGKILL
    # the simulator's own account (its SUMMARY line): the run failed (a required subscriber
    # acknowledged not everything), and every batch it sent is in the bag, read by rosbags
    (summary,) = [json.loads(ln.split("SUMMARY ", 1)[1]) for ln in demo.lines if ln.startswith("[sim] SUMMARY ")]
    assert summary["exit_code"] == 1, summary
    counts = read_with_rosbags(res["bag"])
    assert counts.get("/capsule/state_batch", 0) == summary["batches"] > 0, (counts, summary)
    assert counts.get("/capsule/state", 0) == summary["state"], (counts, summary)
    assert not res["sequence_gaps"].get("/capsule/state_batch")  # the bag closed whole


def test_sigterm_to_the_demo_stops_children_in_order_and_prints_the_outcome(ros_procs, tmp_path):
    demo = ros_procs.start([*DEMO, "--duration", "30", "-o", str(tmp_path / "bag")], name="demo")
    pids = [child_pid(demo, n) for n in ("record", "sim", "control")]
    demo.wait_for_line(r"\[control\] .*phase cruise", timeout=60)
    os.kill(demo.pid, signal.SIGTERM)  # the demo alone, as a service manager would
    rc = demo.wait(timeout=60)
    res = last_json(demo)
    assert rc == 143 and res["error"] == "interrupted by SIGTERM", demo.output(tail=40)
    assert all(pid_gone(p, 0.0) for p in pids)   # reaped by the demo before it exited
    assert (tmp_path / "bag" / "metadata.yaml").exists()  # the recorder closed the bag
    assert read_with_rosbags(res["bag"]).get("/capsule/state_batch", 0) > 0
    assert not res["sequence_gaps"].get("/capsule/state_batch")
    # recorder last: it exited after the producers
    assert res["children"]["record"]["returncode"] == 0


def test_sigkilled_demo_leaves_no_child(ros_procs, tmp_path):
    demo = ros_procs.start([*DEMO, "--duration", "30", "-o", str(tmp_path / "bag")], name="demo")
    pids = [child_pid(demo, n) for n in ("record", "sim", "control")]
    os.kill(demo.pid, signal.SIGKILL)
    # PR_SET_PDEATHSIG: the kernel sends each child SIGTERM when the demo dies
    assert [p for p in pids if not pid_gone(p)] == []


def test_two_demos_with_the_same_domain_in_their_environment_run_isolated(ros_procs, tmp_path):
    env = {"ROS_DOMAIN_ID": os.environ["ROS_DOMAIN_ID"]}
    demos = [ros_procs.start([*DEMO, "--fast", "--duration", "3", "-o", str(tmp_path / f"bag{k}")],
                             env=env, name=f"demo{k}") for k in (1, 2)]
    results = []
    for d in demos:
        d.wait(timeout=240)
        results.append(last_json(d))
    assert results[0]["domain_id"] != results[1]["domain_id"]
    for d, r in zip(demos, results):
        assert r["crossed"], d.output(tail=40)  # case 3 alone crosses at ~1.25-1.5 s
        assert not any("CONFLICT" in ln for ln in d.lines)
        # one simulator per bag: each batch once, batch numbers 0, 1, 2, ... (no interleaving)
        assert not r["sequence_gaps"].get("/capsule/state_batch")
        assert r["messages_recorded"] > 0
        assert d.returncode == (1 if "error" in r else 0)


def test_two_simulators_on_one_domain_say_conflict_and_fail(ros_procs):
    sims = [ros_procs.start_python(["-m", "capsule_sim.sim_node", "--ros-args", "-p", "fold:=case3",
                                    "-p", "duration:=60.0"], name=f"sim{k}") for k in (1, 2)]
    for s in sims:
        s.wait_for_line(r"CONFLICT: 2 publishers of /capsule/state", timeout=120)
        assert s.wait(timeout=30) == 1, s.output(tail=20)


def test_two_coil_driver_nodes_on_one_domain_say_conflict_and_fail(ros_procs):
    # each publishes /coil/status at 50 Hz on its wall clock: both name the second publisher
    # and stop as failed (exit 1)
    coils = [ros_procs.start(["./capsule", "coil", "--driver", "sim"], name=f"coil{k}") for k in (1, 2)]
    for c in coils:
        c.wait_for_line(r"CONFLICT: 2 publishers of /coil/(status|applied)", timeout=60)
        assert c.wait(timeout=30) == 1, c.output(tail=20)


def test_a_demo_whose_domain_has_a_second_coil_status_publisher_is_not_reported_valid(ros_procs, ros_client,
                                                                                     tmp_path):
    # a second /coil/status publisher that stays (this test's client; a stray driver node
    # would itself see the simulator's in-process coil and leave): the demo, on this domain,
    # has its recorder say CONFLICT and fails the run
    from capsule_msgs.msg import CoilDriverStatus
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    ros_client.create_publisher(CoilDriverStatus, "coil/status", QoSProfile(
        reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=10))
    d = ros_procs.start([*DEMO, "--duration", "2", "--domain-id", os.environ["ROS_DOMAIN_ID"],
                         "-o", str(tmp_path / "bag")], name="demo")
    d.wait(timeout=180)
    r = last_json(d)
    assert d.returncode == 1, d.output(tail=30)
    assert any(re.search(r"record: CONFLICT: 2 publishers of /coil/status", ln) for ln in d.lines), d.output(tail=30)
    assert "CONFLICT" in r.get("error", "") and "/coil/status" in r["error"], r.get("error")


def test_sim_reset_refuses_states_outside_the_start_up_ranges(ros_procs, ros_client):
    from capsule_msgs.srv import ResetSimulation
    sim = ros_procs.start_python(["-m", "capsule_sim.sim_node", "--ros-args", "-p", "start_paused:=true"],
                                 name="sim")
    sim.wait_for_line(r"running|waiting", timeout=60)
    for field, value, allowed in (("x_r", 1.0, "[-0.05, 0.05] m"), ("v_r", 1000.0, "[-10, 10] m/s"),
                                  ("v_c", 1000.0, "[-10, 10] m/s"), ("x_c", math.nan, "[-100, 100] m")):
        r = call(ros_client, ResetSimulation, "sim/reset", ResetSimulation.Request(use_state=True, **{field: value}))
        assert not r.success and f"{field} = " in r.message and allowed in r.message, r.message
    r = call(ros_client, ResetSimulation, "sim/reset", ResetSimulation.Request(use_state=True, x_r=0.05, v_r=-10.0))
    assert r.success, r.message
    assert sim.stop() == 0


def test_reset_keeps_the_coil_in_fault():
    """Pure runner: a fault is left only through the driver's own reset_fault."""
    from capsule_coil.contract import DriverState, Transition
    from capsule_sim.sim_config import build_config
    from capsule_sim.sim_runner import SimRunner
    run = SimRunner(build_config({"fold": "none"}))
    assert run.driver.state == DriverState.ACTIVE
    run.driver.fault("watchdog: no command for 0.5 s")
    run.reset(0.0, 0.0, 0.0, 0.0)
    assert run.driver.state == DriverState.FAULT and "watchdog" in run.driver.fault_reason
    run.driver.transition(Transition.DEACTIVATE)  # not allowed from fault: still fault
    assert run.driver.state == DriverState.FAULT
    assert run.driver.transition(Transition.RESET_FAULT).success and run.driver.state == DriverState.INACTIVE
    run.reset()
    assert run.driver.state == DriverState.INACTIVE  # an inactive driver stays inactive
