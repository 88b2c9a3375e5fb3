"""Issue 10b: the coil driver as its own lifecycle node, the simulator integrating its
/coil/applied pieces (coil.driver external), and the phase owned by the driver alone."""
from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from rosproc import ros_client  # noqa: F401  (fixture)

REPO = Path(__file__).resolve().parents[1]


def read_topics(bag: Path, topics: list[str]) -> dict[str, list]:
    from mcap_ros2.reader import read_ros2_messages
    out: dict[str, list] = {t: [] for t in topics}
    for m in read_ros2_messages(str(bag), topics=topics):
        out[m.channel.topic].append(m.ros_msg)
    return out


@pytest.mark.timeout(240)
def test_external_coil_demo_crosses_and_bag_replays_bit_for_bit_through_advance(tmp_path):
    """recorder, driver node, simulator (coil.driver external) and controller as processes: the
    capsule crosses case 3, /coil/applied is sequence-complete, and the recorded pieces, fed to
    the model's advance() from the initial state with each piece's phase0, give the recorded
    state samples bit for bit (the phase is integrated in one place: the driver)."""
    r = subprocess.run([sys.executable, str(REPO / "tools" / "capsule_cli.py"), "demo", "--fold", "case3",
                        "--external-coil", "sim", "--fast", "--json", "-o", str(tmp_path / "bag")],
                       capture_output=True, text=True, cwd=REPO, timeout=220)
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert r.returncode == 0, r.stderr[-3000:]
    assert res["crossed"] and res["lossless"], res
    assert res["children"]["coil"]["returncode"] == 0
    # every chunk integrated from the driver's pieces, and the pieces on record to the run's end
    assert res["zero_force_chunks"] == 0 and res["applied_until"] == res["model_time"], res
    bag = Path(res["bag"])
    d = read_topics(bag, ["/coil/applied", "/capsule/state_batch"])
    applied, batches = d["/coil/applied"], d["/capsule/state_batch"]
    assert [m.seq for m in applied] == list(range(len(applied))) and len(applied) > 100
    assert {m.driver for m in applied} == {"sim"}
    pieces = [p for m in applied for p in m.pieces]
    # the pieces tile time from 0 with no gap
    assert pieces[0].t0 == 0.0 and all(a.t1 == b.t0 for a, b in zip(pieces, pieces[1:]))
    assert max(p.amplitude1 for p in pieces) > 0.1   # the controller really drove the coil

    from capsule_sim.sim_config import build_config
    from capsule_model import advance, initial_state
    cfg = build_config({"fold": "case3"})
    dt = cfg["sample_period"]
    st = initial_state(cfg.model, dt_out=dt)
    xs, ts = [], []
    for p in pieces:
        st, seg = advance(cfg.model, st, p.t1, p.amplitude0, p.frequency0, p.amplitude1, p.frequency1,
                          dt_out=dt, phase=p.phase0)
        xs.append(seg.x_c)
        ts.append(seg.t)
    rec_t = np.concatenate([np.asarray(b.t) for b in batches])
    rec_x = np.concatenate([np.asarray(b.x_c) for b in batches])
    rec_ph = np.concatenate([np.asarray(b.phase) for b in batches])
    t, x = np.concatenate(ts), np.concatenate(xs)
    n = len(rec_t)
    assert n == len(t) > 100_000
    assert np.array_equal(rec_t, t) and np.array_equal(rec_x, x)
    assert np.all(np.isfinite(rec_ph))


# --- issue 10c: the driver node's lifecycle, its fault mapping, stop, bad input; the simulator
# --- starved of pieces when the driver node dies

CLI = str(REPO / "tools" / "capsule_cli.py")


class CoilListener:
    """/coil/status and /coil/applied as the test client hears them."""

    def __init__(self, node) -> None:
        from capsule_coil.node import APPLIED_QOS
        from capsule_graph.qos import CONTROL as CONTROL_QOS
        from capsule_msgs.msg import CoilApplied, CoilDriverStatus, ExcitationCommand
        self.status: list = []
        self.applied: list = []
        node.create_subscription(CoilDriverStatus, "/coil/status", self.status.append, CONTROL_QOS)
        node.create_subscription(CoilApplied, "/coil/applied", self.applied.append, APPLIED_QOS)
        self.cmd_pub = node.create_publisher(ExcitationCommand, "/coil/command", CONTROL_QOS)
        self.node = node

    def last(self):
        return self.status[-1] if self.status else None

    def command(self, amplitude: float, frequency: float) -> None:
        from capsule_msgs.msg import ExcitationCommand
        self.cmd_pub.publish(ExcitationCommand(amplitude=amplitude, frequency=frequency))


def lifecycle(node, what: str, transition: int | None = None):
    from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState
    from rosproc import call
    if what == "get_state":
        return call(node, GetState, "/coil/driver/get_state", GetState.Request()).current_state.label
    if what == "transitions":
        r = call(node, GetAvailableTransitions, "/coil/driver/get_available_transitions",
                 GetAvailableTransitions.Request())
        return {t.transition.label for t in r.available_transitions}
    req = ChangeState.Request()
    req.transition.id = transition
    return call(node, ChangeState, "/coil/driver/change_state", req).success


@pytest.mark.timeout(90)
def test_driver_node_lifecycle_refusal_watchdog_fault_to_unconfigured_and_back(ros_procs, ros_client):
    """Over lifecycle_msgs: unconfigured -> configure -> inactive -> activate -> active, each
    state offering only its transitions; a command while inactive is refused and counted; one
    command then silence: the watchdog (0.3 s) faults the driver, the output ramps to exactly 0
    and the node ends in lifecycle unconfigured with /coil/status naming the watchdog; configure
    + activate give active again; SIGINT stops it with exit 0 (rosproc proves nothing is left)."""
    from lifecycle_msgs.msg import Transition as T
    from rosproc import wait_until
    from capsule_msgs.msg import CoilDriverStatus as S
    coil = ros_procs.start_python([CLI, "coil", "--driver", "sim", "-p", "coil.watchdog_timeout:=0.3"],
                                  name="coil")
    coil.wait_for_line(r"ready: driver sim", timeout=60)
    lis = CoilListener(ros_client)
    assert lifecycle(ros_client, "get_state") == "unconfigured"
    assert lifecycle(ros_client, "transitions") == {"configure", "shutdown"}
    assert lifecycle(ros_client, "change", T.TRANSITION_CONFIGURE)
    assert lifecycle(ros_client, "get_state") == "inactive"
    assert {"activate", "cleanup"} <= lifecycle(ros_client, "transitions") and \
        "deactivate" not in lifecycle(ros_client, "transitions")

    # inactive: a valid command is refused, counted, and never applied
    def refused() -> bool:
        lis.command(0.1, 40.0)
        time.sleep(0.05)
        s = lis.last()
        return s is not None and s.commands_refused >= 1
    wait_until(refused, 20, "a refusal counted in /coil/status")
    s = lis.last()
    assert s.state == S.STATE_INACTIVE and s.commands_accepted == 0
    assert "inactive" in s.last_refusal and s.applied_amplitude == 0.0

    assert lifecycle(ros_client, "change", T.TRANSITION_ACTIVATE)
    assert lifecycle(ros_client, "get_state") == "active"
    assert "deactivate" in lifecycle(ros_client, "transitions")
    n_refused = lis.last().commands_refused
    lis.command(0.1, 40.0)   # once, then silence
    wait_until(lambda: lis.last().state == S.STATE_FAULT, 20, "the watchdog fault")
    wait_until(lambda: lifecycle(ros_client, "get_state") == "unconfigured", 20, "lifecycle unconfigured")
    wait_until(lambda: lis.last().applied_amplitude == 0.0 and lis.last().state == S.STATE_FAULT, 10,
               "status at zero in fault")
    s = lis.last()
    assert s.commands_accepted == 1 and s.commands_refused == n_refused
    assert "watchdog" in s.fault_reason and "0.3" in s.fault_reason and s.state_label == "fault"
    pieces = [p for m in lis.applied for p in m.pieces]
    assert max(p.amplitude1 for p in pieces) == pytest.approx(0.1)   # the one command was applied
    assert pieces[-1].amplitude1 == 0.0 and pieces[-1].amplitude0 == 0.0
    assert [m.seq for m in lis.applied] == list(range(lis.applied[0].seq, lis.applied[0].seq + len(lis.applied)))
    assert lifecycle(ros_client, "transitions") == {"configure", "shutdown"}

    # out of the fault: configure (= reset_fault) and activate
    assert lifecycle(ros_client, "change", T.TRANSITION_CONFIGURE)
    assert lifecycle(ros_client, "get_state") == "inactive"
    assert lifecycle(ros_client, "change", T.TRANSITION_ACTIVATE)
    assert lifecycle(ros_client, "get_state") == "active"
    wait_until(lambda: lis.last().state == S.STATE_ACTIVE, 10, "status active")
    assert lis.last().fault_reason == ""
    coil.send_signal(signal.SIGINT)
    assert coil.wait(timeout=20) == 0, coil.output()
    assert any("stopped by SIGINT" in ln for ln in coil.lines)


@pytest.mark.timeout(60)
def test_driver_node_sigterm_exits_0_and_leaves_nothing(ros_procs):
    coil = ros_procs.start_python([CLI, "coil", "--driver", "sim", "--activate"], name="coil")
    coil.wait_for_line(r"ready: driver sim", timeout=60)
    coil.send_signal(signal.SIGTERM)
    assert coil.wait(timeout=20) == 0, coil.output()
    assert any("stopped by SIGTERM" in ln for ln in coil.lines)
    from capsule_graph.log import parse_summary
    (s,) = [f for ln in coil.lines if (f := parse_summary(ln))]     # exactly one closing account
    # nobody commanded it; its /coil/status ran at status_rate the whole time (at least the first one)
    assert (s["node"], s["exit_code"], s["drained"], s["commander"], s["commands_refused"], s["conflict"]) == \
        ("driver", 0, True, "", 0, ""), s
    assert s["status"] >= 1 and s["applied"] >= 0 and s["driver_state"], s
    assert not coil.survivors()


@pytest.mark.parametrize("argv, names", [
    (["-p", "coil.peak_amplitude:=-1"], "coil.peak_amplitude = -1"),
    (["-p", "coil.frequency_max:=5.0"], "coil.frequency_max = 5.0"),
    (["--driver", "no_such_driver"], "--driver no_such_driver: no such driver installed"),
    (["-p", "coil.peak_amplitude"], "coil.peak_amplitude: expected NAME:=VALUE"),
])
def test_driver_node_bad_input_exits_2_with_one_line(argv, names):
    r = subprocess.run([sys.executable, CLI, "coil", *argv], capture_output=True, text=True, cwd=REPO, timeout=60)
    out = (r.stdout + r.stderr).strip().splitlines()
    assert r.returncode == 2, r.stdout + r.stderr
    assert len(out) == 1 and names in out[0], out
    assert "Traceback" not in r.stdout + r.stderr


@pytest.mark.timeout(120)
def test_simulator_starved_by_a_killed_driver_node_runs_on_at_zero_force(ros_procs, ros_client):
    """coil.driver external, the driver node SIGKILLed at t = 0.5 s: the simulator waits for
    pieces at most its horizon (coil.watchdog_timeout = 0.05 s of wall time) per chunk, then
    integrates zero force, says so once, counts the chunks, and stops at its duration, exit 0.
    The simulator is held at 0.5 s (start paused, /sim/step) while the driver is killed: a fast
    run, free to run ahead of a reader that does not command, had passed 2 s before a kill
    decided on what the test had seen (loaded machine: 0 chunks at zero force)."""
    from capsule_msgs.srv import StepSimulation
    from rosproc import call
    from std_srvs.srv import SetBool
    coil = ros_procs.start_python([CLI, "coil", "--driver", "sim", "--use-sim-time", "--activate"], name="coil")
    coil.wait_for_line(r"ready: driver sim", timeout=60)
    sim = ros_procs.start_python([CLI, "sim", "--fold", "none", "--fast", "--duration", "2",
                                  "-p", "coil.driver:=external", "-p", "coil.watchdog_timeout:=0.05",
                                  "-p", "start_paused:=true"], name="sim")
    sim.wait_for_line("running", timeout=120)
    r = call(ros_client, StepSimulation, "sim/step", StepSimulation.Request(duration=0.5))
    assert r.success and r.model_time == pytest.approx(0.5, abs=1e-12), r.message
    coil.send_signal(signal.SIGKILL)
    assert coil.wait(timeout=10) == -signal.SIGKILL
    assert call(ros_client, SetBool, "sim/pause", SetBool.Request(data=False)).success
    assert sim.wait(timeout=60) == 0, sim.output()
    out = sim.output()
    m = re.search(r"no /coil/applied up to t = ([0-9.]+) s within 0.05 s", out)
    # fast_chunk 0.05 s: the first chunk after the kill, 0.5-0.55 s, is the first at zero force
    assert m and float(m.group(1)) == pytest.approx(0.55, abs=1e-9), out[-3000:]
    assert out.count("no /coil/applied up to") == 1   # said once
    assert "stopped at t = 2.000000 s" in out
    from capsule_graph.log import parse_summary
    (s,) = [f for line in out.splitlines() if (f := parse_summary(line))]
    # every chunk from 0.5 s to 2 s (30 of 0.05 s), and none before the kill, where the driver's pieces end
    assert s["zero_force_chunks"] == 30 and s["model_time"] == pytest.approx(2.0, abs=1e-12), s
    assert s["zero_force_from"] == pytest.approx(0.5, abs=1e-12) and s["applied_until"] == pytest.approx(0.5, abs=1e-12)
