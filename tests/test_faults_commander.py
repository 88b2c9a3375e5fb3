"""Faults of the coil's side (issue 23): a killed driver node's zero-force chunks counted, one
commander obeyed, a second one refused and named. Real processes over DDS, killed for real."""
from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest

from rosproc import call, ros_client  # noqa: F401  (fixture)

from faultlib import CHUNK, DEMO, child_pid, last_json


# --- issue 23: every zero-force chunk counted, one commander ---------------------------------



@pytest.mark.timeout(300)
def test_driver_node_killed_mid_demo_counts_the_zero_force_chunks_also_at_the_stop(ros_procs, tmp_path):
    """--external-coil sim, the driver node SIGKILLed while the capsule cruises: the run fails
    naming it, and the chunks integrated after the driver's last piece are counted. Before issue
    23 a stop that came while the simulator waited for /coil/applied left that chunk at zero
    force uncounted (zero_force_chunks 0 with applied_until 2.84 < model_time 2.85)."""
    import numpy as np
    from capsule_bag.loader import load
    demo = ros_procs.start([*DEMO, "--external-coil", "sim", "--duration", "6", "-o", str(tmp_path / "bag")],
                           name="demo")
    coil = child_pid(demo, "coil")
    demo.wait_for_line(r"\[control\] .*phase cruise", timeout=120)
    os.kill(coil, signal.SIGKILL)
    rc = demo.wait(timeout=120)
    res = last_json(demo)
    assert rc == 1 and "coil" in res["error"] and "SIGKILL" in res["error"], demo.output(tail=40)
    assert res["zero_force_chunks"] >= 1, res
    assert res["applied_until"] < res["model_time"], res
    # each counted chunk is one whole chunk past the last piece on record (the bag may lack the
    # dead driver's last pieces in flight, never have more): zero force in every sample there
    past = res["model_time"] - res["applied_until"]
    assert res["zero_force_chunks"] * CHUNK <= past + 1e-9, res
    st = load(res["bag"], topics=["/capsule/state_batch"])["/capsule/state_batch"]
    t, f_e = np.asarray(st["t"]), np.asarray(st["f_e"])
    tail = t > res["model_time"] - res["zero_force_chunks"] * CHUNK + 1e-9
    assert tail.any() and np.all(f_e[tail] == 0.0), f_e[tail]


@pytest.mark.timeout(300)
def test_a_second_commander_during_a_demo_is_refused_named_and_the_crossing_unaffected(ros_procs, ros_client,
                                                                                      tmp_path):
    """A second /coil/command publisher (this test's node: A = 0.2 N at f = 20 Hz, 50 Hz, from
    the controller's first cruise line to the end; issue 23 case 8): the simulator's coil obeys
    the controller alone. No piece on record, no status, ever at the intruder's 20 Hz (the
    controller cruises at 50 Hz, kicks at 12 Hz); the refusals counted with the intruder's name;
    the demo's outcome names it; the capsule crosses."""
    from capsule_graph.qos import CONTROL as CONTROL_QOS
    from capsule_msgs.msg import ExcitationCommand
    from mcap_ros2.reader import read_ros2_messages
    d = ros_procs.start([*DEMO, "--duration", "5", "--domain-id", os.environ["ROS_DOMAIN_ID"],
                         "-o", str(tmp_path / "bag")], name="demo")
    d.wait_for_line(r"\[control\] .*phase cruise", timeout=120)
    pub = ros_client.create_publisher(ExcitationCommand, "/coil/command", CONTROL_QOS)
    sent = [0]

    def intrude() -> None:
        pub.publish(ExcitationCommand(amplitude=0.2, frequency=20.0))
        sent[0] += 1
    timer = ros_client.create_timer(0.02, intrude)
    rc = d.wait(timeout=200)
    timer.cancel()
    res = last_json(d)
    print(f"intruder sent {sent[0]}; demo exit {rc}; error: {res.get('error')}; refused "
          f"{res.get('commands_refused_not_commander')}; crossed {res.get('crossed')} at {res.get('crossed_at')}")
    assert rc == 1, d.output(tail=40)
    assert res["intruders"] == ["/capsule_test_client"] and "/capsule_test_client" in res["error"], res
    assert res["crossed"], res
    assert 1 <= res["commands_refused_not_commander"] <= sent[0], (res, sent)
    msgs: dict[str, list] = {"/coil/applied": [], "/coil/status": []}
    for m in read_ros2_messages(res["bag"], topics=list(msgs)):
        msgs[m.channel.topic].append(m.ros_msg)
    pieces = [p for m in msgs["/coil/applied"] for p in m.pieces]
    assert pieces and not any(20.0 in (p.frequency0, p.frequency1) for p in pieces)
    st = msgs["/coil/status"]
    assert not any(20.0 in (s.target_frequency, s.applied_frequency) for s in st)
    assert st[-1].commands_refused >= 1
    assert any("/capsule_test_client" in s.last_refusal and "not the commander" in s.last_refusal for s in st)


@pytest.mark.timeout(180)
def test_topic_pub_to_a_commanded_coil_is_refused_unless_it_takes_over(ros_procs, ros_client):
    """A simulator whose coil this test's node commands (0.1 N at 50 Hz): `./capsule topic pub`
    to /coil/command is refused before it publishes (exit 1, one line naming the commander and
    --take-over); with --take-over the coil obeys it (its 0.15 N at 30 Hz becomes the target)
    and refuses the former commander, which it names."""
    import subprocess
    from capsule_graph.qos import CONTROL as CONTROL_QOS
    from capsule_msgs.msg import CoilDriverStatus, ExcitationCommand
    from rosproc import wait_until
    sim = ros_procs.start_python([str(Path(__file__).resolve().parents[1] / "tools" / "capsule_cli.py"), "sim",
                                  "--fold", "none"], name="sim")
    sim.wait_for_line("running", timeout=120)
    status: list = []
    ros_client.create_subscription(CoilDriverStatus, "/coil/status", status.append, CONTROL_QOS)
    pub = ros_client.create_publisher(ExcitationCommand, "/coil/command", CONTROL_QOS)
    timer = ros_client.create_timer(0.02, lambda: pub.publish(ExcitationCommand(amplitude=0.1, frequency=50.0)))
    wait_until(lambda: status and status[-1].target_frequency == 50.0, 60, "the coil following this test's node")
    cli = ["./capsule", "topic", "pub", "/coil/command", "capsule_msgs/msg/ExcitationCommand",
           "{amplitude: 0.15, frequency: 30.0}", "-r", "50", "-t", "100", "-p", "0"]
    repo = Path(__file__).resolve().parents[1]
    r = subprocess.run(cli, capture_output=True, text=True, timeout=120, cwd=repo)
    lines = (r.stdout + r.stderr).strip().splitlines()
    assert r.returncode == 1 and len(lines) == 1, r.stdout + r.stderr
    assert "/capsule_test_client" in lines[0] and "--take-over" in lines[0], lines
    assert all(s.target_frequency != 30.0 for s in status)
    r = subprocess.run([*cli, "--take-over"], capture_output=True, text=True, timeout=120, cwd=repo)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "take over: the commander /capsule_test_client is refused from now on" in r.stdout, r.stdout
    timer.cancel()
    # 30 Hz comes from the taker alone; its 0.15 N may not show as the target while the driver
    # first brings A to 0 to change f (under load the taker's 2 s ended before: then a fault)
    assert any(s.target_frequency == 30.0 for s in status)
    assert any("not the commander" in s.last_refusal and "/capsule_test_client" in s.last_refusal for s in status)
    assert sim.stop() == 0
