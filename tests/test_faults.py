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
import time
from pathlib import Path

import pytest

from rosproc import call, ros_client  # noqa: F401  (fixture)

DEMO = ["./capsule", "demo", "--json", "--verbose"]


def last_json(proc) -> dict:
    for line in reversed(proc.lines):
        if line.startswith("{"):
            return json.loads(line)
    raise AssertionError("no JSON outcome line:\n" + proc.output(tail=40))


def child_pid(proc, name: str) -> int:
    m = proc.wait_for_line(r"children: .*", timeout=120)
    return int(re.search(rf"{name} pid (\d+)", m.group(0)).group(1))


def pid_gone(pid: int, timeout: float = 20.0) -> bool:
    """pid has exited (or is a zombie), looked at once and then until timeout."""
    end = time.monotonic() + timeout
    while True:
        try:
            st = Path(f"/proc/{pid}/stat").read_text()
        except FileNotFoundError:
            return True
        if st.rsplit(")", 1)[1].split()[0] == "Z":
            return True
        if time.monotonic() >= end:
            return False
        time.sleep(0.05)


def read_with_rosbags(bag: str) -> dict[str, int]:
    """Messages per topic, read by rosbags (an independent reader of rosbag2 MCAP)."""
    from rosbags.highlevel import AnyReader
    p = Path(bag)
    with AnyReader([p.parent if p.suffix == ".mcap" else p]) as r:
        counts: dict[str, int] = {}
        for conn, _t, _raw in r.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
    return counts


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


# --- one exit-code convention (README "Exit codes"): bad input or usage -> 2, one line, no traceback

BAD_INPUT = [
    ("unknown subcommand", ["nosuch"]),
    ("sim: YAML syntax error", ["sim", "--params", "{bad_yaml}"]),
    ("sim: file keyed to another node", ["sim", "--params", "{controller_file}"]),
    ("sim: out-of-range parameter", ["sim", "-p", "capsule.k:=-5.0"]),
    ("control: YAML syntax error", ["control", "--params", "{bad_yaml}", "--check"]),
    ("control: file keyed to another node", ["control", "--params", "{sim_file}", "--check"]),
    ("demo: unknown fold", ["demo", "--fold", "case9"]),
    ("demo: domain id out of range", ["demo", "--domain-id", "999"]),
    ("record: no topics", ["record"]),
    ("play: missing bag", ["play", "/nonexistent/bag"]),
    ("info: missing bag", ["info", "/nonexistent/bag"]),
    ("analyze: missing bag", ["analyze", "/nonexistent/bag"]),
    ("bag recover: missing file", ["bag", "recover", "/nonexistent/x.mcap"]),
    ("classify: missing option", ["classify", "--amplitude", "0.2"]),
    ("sweep: unknown kind", ["sweep", "bogus"]),
    ("continue: bad number", ["continue", "--frequency", "abc"]),
]


@pytest.mark.parametrize("what,argv", BAD_INPUT, ids=[w for w, _ in BAD_INPUT])
def test_bad_input_exits_2_with_one_clear_line(what, argv, tmp_path):
    import subprocess
    import sys
    (tmp_path / "bad.yaml").write_text("capsule_sim:\n  ros__parameters: [\n")
    (tmp_path / "ctl.yaml").write_text("capsule_controller:\n  ros__parameters:\n    settle_time: 0.3\n")
    (tmp_path / "sim.yaml").write_text("capsule_sim:\n  ros__parameters:\n    fold: case3\n")
    files = {"bad_yaml": tmp_path / "bad.yaml", "controller_file": tmp_path / "ctl.yaml", "sim_file": tmp_path / "sim.yaml"}
    argv = [a.format(**files) for a in argv]
    p = subprocess.run([sys.executable, str(Path(__file__).resolve().parent.parent / "tools" / "capsule_cli.py"), *argv],
                       capture_output=True, text=True, timeout=120)
    err = p.stderr + p.stdout
    assert p.returncode == 2, f"{what}: rc {p.returncode}\n{err}"
    assert "Traceback" not in err, err
    assert err.strip(), "refused without saying why"


# --- issue 23: every zero-force chunk counted, one commander ---------------------------------

CHUNK = 0.01   # the simulator's real-time chunk (sim_config `chunk`, default): one batch each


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


# --- issue 23: an observer's death is told, not fatal; replay compares what the controller saw

def _free_port() -> int:
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _replay(bag: str):
    import subprocess
    return subprocess.run(["./capsule", "replay-controller", bag], capture_output=True, text=True, timeout=300,
                          cwd=Path(__file__).resolve().parents[1])


@pytest.mark.timeout(300)
def test_view_killed_mid_demo_is_noted_and_the_run_goes_to_its_duration_and_crosses(ros_procs, tmp_path):
    """Issue 23 case 4: the view SIGKILLed 0.5 s into the cruise stopped the run at 3.51 s of 8
    with exit 1. It is an observer: the run goes on to its duration (5 s of model time), crosses,
    is lossless, exits 0, and its outcome names the observer's death; the controller's replay of
    the bag has no divergence."""
    demo = ros_procs.start([*DEMO, "--duration", "5", "--view", "--view-port", str(_free_port()),
                            "-o", str(tmp_path / "bag")], name="demo")
    view = child_pid(demo, "view")
    demo.wait_for_line(r"\[control\] .*phase cruise", timeout=120)
    os.kill(view, signal.SIGKILL)
    rc = demo.wait(timeout=200)
    res = last_json(demo)
    assert rc == 0 and "error" not in res, demo.output(tail=40)
    assert res["model_time"] == pytest.approx(5.0, abs=1e-9) and res["crossed"] and res["lossless"], res
    assert len(res["observers_ended"]) == 1 and "view" in res["observers_ended"][0] \
        and "SIGKILL" in res["observers_ended"][0], res
    assert res["children"]["view"]["returncode"] == -signal.SIGKILL
    r = _replay(res["bag"])
    assert r.returncode == 0 and "no divergence" in r.stdout, r.stdout + r.stderr


@pytest.mark.timeout(600)   # a demo, then nine reads of its bag (analyze draws figures): 300 s ran out at load 12+
def test_replay_of_a_run_cut_short_compares_up_to_the_controllers_last_message(ros_procs, tmp_path):
    """A demo stopped by SIGTERM mid-run: the supervisor stops the controller before the
    simulator, so the bag ends with states no controller saw. replay-controller compares the
    commands up to the controller's last command or status, says where that is (before the
    bag's last state), and finds no divergence."""
    from capsule_bag.loader import load
    demo = ros_procs.start([*DEMO, "--duration", "30", "-o", str(tmp_path / "bag")], name="demo")
    demo.wait_for_line(r"\[control\] .*phase (crossing|crossed)", timeout=120)
    os.kill(demo.pid, signal.SIGTERM)
    assert demo.wait(timeout=120) == 143, demo.output(tail=40)
    res = last_json(demo)
    r = _replay(res["bag"])
    print(r.stdout)
    assert r.returncode == 0 and "no divergence" in r.stdout, r.stdout + r.stderr
    m = re.search(r"the recording ends for the controller at t = ([0-9.]+) s", r.stdout)
    assert m, r.stdout
    t_state = float(load(res["bag"], topics=["/capsule/state_batch"])["/capsule/state_batch"]["t"][-1])
    assert float(m.group(1)) <= t_state, (m.group(1), t_state)
    # one exit code for one condition (issue 23 case 7): a partly readable bag is exit 1 for
    # replay-controller as for info and analyze (replay said 2); a bag whose header is all there
    # is: 2 for each (info said 1 where analyze said unreadable, 2)
    import subprocess
    raw = Path(res["bag"]).read_bytes()
    part, head = tmp_path / "part.mcap", tmp_path / "head.mcap"
    part.write_bytes(raw[: len(raw) * 7 // 10])
    assert raw[8] == 0x01   # MCAP: magic, then the Header record (opcode, u64 length, body)
    head.write_bytes(raw[: 17 + int.from_bytes(raw[9:17], "little")])
    repo = Path(__file__).resolve().parents[1]
    for bag, code in ((part, 1), (head, 2)):
        for cmd in (["replay-controller"], ["info"], ["analyze", "--out", str(tmp_path / "figs")]):
            r = subprocess.run(["./capsule", cmd[0], str(bag), *cmd[1:]], capture_output=True, text=True, timeout=300,
                               cwd=repo)
            assert r.returncode == code, (cmd, bag.name, r.returncode, r.stdout[-500:], r.stderr[-500:])
            assert "Traceback" not in r.stderr and str(bag) in r.stderr, (cmd, r.stderr)


# --- issue 23: a frozen required part is a failed part, found by its liveliness ------------------

FROZEN = [("control", []), ("record", []), ("coil", ["--external-coil", "sim"])]


@pytest.mark.timeout(300)
@pytest.mark.parametrize("part,extra", FROZEN, ids=[p for p, _ in FROZEN])
def test_a_required_part_sigstopped_mid_demo_fails_the_run_named_by_its_liveliness(part, extra, ros_procs,
                                                                                   tmp_path):
    """Controller, recorder or driver node SIGSTOPped while the capsule cruises (issue 23 cases
    1-2: a frozen controller was a failed run only 36 s later, named only because its stop
    escalated to SIGKILL; a frozen recorder was named by the simulator once a queue filled).
    The demo ends the run as failed with an error that starts with the frozen part and says its
    liveliness lapsed; the coil is at zero 0.6 s after the last command (watchdog 0.5 s + fault
    ramp 0.1 s); the bag reads whole (after `bag recover` where the recorder was frozen) and,
    where the recorder lives, holds every state and batch the simulator says it published (its
    SUMMARY line: the stop lost no tail, which no sequence gap would show); no process is left
    (the fixture proves it). Wall and model times are printed for the note; the 5 s bound is
    bench/freeze_exit.py's (no wall-clock assertion in a test)."""
    import subprocess
    from mcap_ros2.reader import read_ros2_messages
    bag = tmp_path / "bag"
    demo = ros_procs.start([*DEMO, *extra, "--duration", "10", "-o", str(bag)], name="demo")
    pid = child_pid(demo, part)
    # after the crossing (~1.3 s of model time): the recorder has flushed a chunk of the run by then
    demo.wait_for_line(r"\[control\] .*phase crossed", timeout=120)
    t_stop = time.monotonic()
    os.kill(pid, signal.SIGSTOP)
    try:
        rc = demo.wait(timeout=120)
        t_exit = time.monotonic()
    finally:
        try:
            os.kill(pid, signal.SIGCONT)
        except ProcessLookupError:
            pass
    res = last_json(demo)
    print(f"{part} SIGSTOPped: demo exit {rc} {t_exit - t_stop:.2f} s (wall) after the stop; "
          f"bag model time {res.get('model_time')}; error: {res.get('error')}")
    assert rc == 1, demo.output(tail=40)
    assert res["error"].startswith(f"{part} froze: its liveliness"), res["error"]
    assert res["children"][part]["returncode"] == -signal.SIGKILL
    mcap = res["bag"]
    if part == "record":
        r = subprocess.run(["./capsule", "bag", "recover", str(bag)], capture_output=True, text=True, timeout=120,
                           cwd=Path(__file__).resolve().parents[1])
        assert r.returncode in (0, 1), r.stdout + r.stderr
        mcap = str(sorted(Path(f"{bag}.recovered").glob("*.mcap"))[0])
    info = subprocess.run(["./capsule", "info", mcap], capture_output=True, text=True, timeout=120,
                          cwd=Path(__file__).resolve().parents[1])
    assert info.returncode == 0, info.stdout + info.stderr   # info exits 1 on any gap or late start
    counts = read_with_rosbags(mcap)
    assert counts.get("/capsule/state_batch", 0) > 0
    if part != "record":
        from capsule_graph.log import parse_summary
        sim = [f for ln in demo.lines if ln.startswith("[sim] ") and (f := parse_summary(ln)) is not None]
        assert len(sim) == 1, demo.output(tail=40)
        assert (counts.get("/capsule/state", 0), counts["/capsule/state_batch"]) == \
            (sim[0]["state"], sim[0]["batches"]), (counts, sim[0])
    msgs: dict[str, list] = {"/coil/applied": [], "/coil/command": []}
    for m in read_ros2_messages(mcap, topics=list(msgs)):
        msgs[m.channel.topic].append(m.ros_msg)
    t_cmd = max(c.header.stamp.sec + c.header.stamp.nanosec * 1e-9 for c in msgs["/coil/command"])
    # a piece starts at a chunk boundary: one chunk (10 ms) beyond the 0.6 s
    late = [p for m in msgs["/coil/applied"] for p in m.pieces if p.t0 >= t_cmd + 0.6 + CHUNK - 1e-9]
    assert all(p.amplitude0 == p.amplitude1 == 0.0 for p in late), late[:3]
    if part == "coil":
        assert res["zero_force_chunks"] >= 1, res


# --- issue 23: one input check before anything starts: every listed bad value is exit 2 with
# --- one line naming it, no traceback, no directory left behind

BAD_VALUES = [
    # (what, argv, a word the line must hold); {out} is a directory that must not appear
    ("play --rate nan (hung for ever)", ["play", "{bag}", "--rate", "nan"], "--rate"),
    ("play --start-offset inf (OverflowError)", ["play", "{bag}", "--start-offset", "inf"], "--start-offset"),
    ("play --start-offset -5", ["play", "{bag}", "--start-offset", "-5"], "--start-offset"),
    ("play --rate inf", ["play", "{bag}", "--rate", "inf"], "--rate"),
    ("play --playback-duration nan", ["play", "{bag}", "--playback-duration", "nan"], "--playback-duration"),
    ("demo --duration -5", ["demo", "--duration", "-5", "-o", "{out}"], "--duration"),
    ("demo --duration nan", ["demo", "--duration", "nan", "-o", "{out}"], "--duration"),
    ("demo --duration inf", ["demo", "--duration", "inf", "-o", "{out}"], "--duration"),
    ("demo --duration 1e9", ["demo", "--duration", "1e9", "-o", "{out}"], "1e+07"),
    ("demo --external-coil nosuchdriver", ["demo", "--external-coil", "nosuchdriver", "-o", "{out}"], "nosuchdriver"),
    ("demo --view --view-port 70000", ["demo", "--view", "--view-port", "70000", "-o", "{out}"], "--view-port"),
    ("record --max-duration -1", ["record", "--suite", "--max-duration", "-1", "-o", "{out}"], "--max-duration"),
    ("record --flush-interval nan", ["record", "--suite", "--flush-interval", "nan", "-o", "{out}"], "--flush-interval"),
    ("record --stop-after -5 (exited 0 at once)", ["record", "--suite", "--stop-after", "-5", "-o", "{out}"],
     "--stop-after"),
    ("sim --params /nonexistent.yaml (exit 1)", ["sim", "--params", "/nonexistent.yaml"], "no such file"),
    ("sim --params DIR (exit 1, 'not found')", ["sim", "--params", "{dir}"], "a directory"),
    ("sim --duration nan", ["sim", "--duration", "nan"], "--duration"),
    ("coil --params DIR (rcl's parse location)", ["coil", "--params", "{dir}"], "a directory"),
    ("sweep --amplitude nan ('na' is not a number)",
     ["sweep", "crossing-probability", "--fold", "case3", "--amplitude", "nan", "--frequency", "45", "--samples", "3"],
     "'nan'"),
    ("sweep --amplitude 1e9 (np.float64 in the line)",
     ["sweep", "crossing-probability", "--fold", "case3", "--amplitude", "1e9", "--frequency", "45", "--samples", "3"],
     "= 1000000000.0: allowed [0, 10] N"),
    # a negative number after an option is its value (capsule_params.cli.NegativeValues): argparse
    # took '-3' for an option where the parser has one like it (topic pub -1), and '-1e9', '-inf'
    # everywhere, and said "expected one argument", naming neither
    ("topic pub -t -3 ('expected one argument')", ["topic", "pub", "/x", "std_msgs/msg/Empty", "-t", "-3"],
     "-t/--times: must be > 0: '-3'"),
    ("topic pub --rate -inf", ["topic", "pub", "/x", "std_msgs/msg/Empty", "--rate", "-inf"], "--rate: must be > 0: '-inf'"),
    ("demo --duration -1e9", ["demo", "--duration", "-1e9", "-o", "{out}"], "--duration: '-1e9': allowed (0, 1e+07] s"),
    ("sim --duration -inf", ["sim", "--duration", "-inf"], "--duration: '-inf': allowed [0, 1e+07] s"),
    ("play --rate -1e9", ["play", "{bag}", "--rate", "-1e9"], "--rate: '-1e9': allowed (0, 1000]"),
    ("record --max-duration -inf", ["record", "--suite", "--max-duration", "-inf", "-o", "{out}"],
     "--max-duration: '-inf': allowed [0, inf) s"),
    ("classify --amplitude -1e9", ["classify", "--amplitude", "-1e9", "--frequency", "30"],
     "amplitude = -1000000000.0: allowed [0, 10] N"),
    ("sweep --amplitude -inf",
     ["sweep", "crossing-probability", "--fold", "case3", "--amplitude", "-inf", "--frequency", "45", "--samples", "3"],
     "--amplitude: '-inf'"),
]


@pytest.mark.parametrize("what,argv,needle", BAD_VALUES, ids=[w for w, _, _ in BAD_VALUES])
def test_a_bad_value_is_refused_before_anything_starts_in_one_line(what, argv, needle, tmp_path):
    import subprocess
    import sys
    bag = tmp_path / "run.mcap"
    bag.write_bytes(b"")   # never opened: the options are refused first
    (tmp_path / "adir").mkdir()
    out = tmp_path / "out"
    argv = [a.format(bag=bag, out=out, dir=tmp_path / "adir") for a in argv]
    p = subprocess.run([sys.executable, str(Path(__file__).resolve().parent.parent / "tools" / "capsule_cli.py"), *argv],
                       capture_output=True, text=True, timeout=120)
    lines = p.stderr.strip().splitlines()
    print(f"{what}: exit {p.returncode}: {p.stderr.strip()}")
    assert p.returncode == 2, f"{what}: rc {p.returncode}\n{p.stdout}{p.stderr}"
    assert len(lines) == 1 and needle in lines[0], (what, lines)
    assert "Traceback" not in p.stdout + p.stderr
    assert not out.exists(), f"{what}: left {out} behind"


def test_yaml_1_2_numbers_are_numbers_wherever_the_suite_reads_a_users_yaml():
    """PyYAML (YAML 1.1) reads 1e9 and 1.0e9 as strings: `service call /sim/step '{duration: 1e9}'`
    said "expected a number" and `param set ... real_time_factor 1.0e9` sent a string."""
    from capsule_inspect.convert import parse_yaml
    from capsule_params.cli import load_yaml, number
    assert load_yaml("{duration: 1e9, a: 1.0e9, b: -2E+3, c: 1e-3, d: 1.5, e: 12, f: .inf, g: abc}") == \
        {"duration": 1e9, "a": 1e9, "b": -2000.0, "c": 0.001, "d": 1.5, "e": 12, "f": math.inf, "g": "abc"}
    assert parse_yaml("{duration: 1e9}", "request") == {"duration": 1e9}
    assert [number(t) for t in ("1e9", "1.0e9", "-5", "abc")] == [1e9, 1e9, -5.0, None]
    assert math.isnan(number("nan")) and number("inf") == math.inf
