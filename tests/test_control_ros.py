"""The controller on the running ROS system: recorder, simulator (real time, the demo's default)
and controller as separate processes over DDS, brought up by `./capsule demo`, judged from the
recorded bag; and the state-stream stop on a live simulator + controller.

Model-time budget: from rest at x_c = 0 before a Table-2 fold (centre at 12.66 mm), the closed
loop must have passed the fold's far end (~32 mm, where contact ends) within 4 s of model time
(measured: 1.26-1.35 s for cases 2-5, one attempt each; each further attempt costs about 0.5 s
engaged, so 4 s leaves room for five more), be beyond it at the end, and the controller itself
must count the fold as crossed (it declares a crossing only 30 mm past the stall point: the
whole capsule past the fold). The train of three folds gets 5 s (measured: last at 3.10 s; room for three more attempts).
The controller itself would go on trying for 11 s engaged; the demos run in real time, so each
second of budget is a second of the suite.
"""
from __future__ import annotations

import json
import os
import threading
import time

import pytest

from rosproc import REPO_ROOT, ProcessTracker, call, ros_client, wait_until  # noqa: F401  (fixture)


BUDGET = 4.0        # [s] model time for one fold (see the module docstring)
TRAIN_BUDGET = 5.0  # [s] model time for the train of three folds


def demo(ros_procs, tmp_path, *args: str, timeout: float = 150) -> dict:
    return run_demo(ros_procs, tmp_path / "bag", *args, timeout=timeout)


def run_demo(ros_procs, bag, *args: str, timeout: float = 150) -> dict:
    p = ros_procs.start(["./capsule", "demo", "--json", "-o", str(bag), *args], name="demo")
    rc = p.wait(timeout=timeout)
    assert rc == 0, p.output(tail=60)
    res = json.loads(p.lines[-1])
    assert os.path.exists(res["bag"])
    print(p.output(tail=30))
    # every demo's bag replays through the controller's logic to the same commands, one by one
    rp = ros_procs.start(["./capsule", "replay-controller", res["bag"], "--json"], name="replay")
    assert rp.wait(timeout=120) == 0, rp.output(tail=5)
    rep = json.loads(rp.lines[-1])
    assert rep["divergence"] is None and rep["replayed_commands"] == rep["recorded_commands"] > 0, rep
    return res


@pytest.fixture(scope="module")
def case3_run(tmp_path_factory):
    """One real-time demo of case 3 over the one-fold budget, judged by three tests (the
    crossing, the crossing events by name, the closed-loop replay): (outcome, bag directory)."""
    procs = ProcessTracker()
    bag = tmp_path_factory.mktemp("case3") / "bag"
    try:
        yield run_demo(procs, bag, "--fold", "case3", "--duration", f"{BUDGET:g}"), bag
    finally:
        procs.close()


def assert_crossed_all(res: dict, n_folds: int) -> None:
    assert len(res["fold_far_ends"]) == n_folds
    assert res["crossed"], res
    assert all(t is not None and t < res["model_time"] for t in res["crossed_at"]), res
    assert res["x_c_max"] > res["fold_far_ends"][-1] and res["x_c_final"] > res["fold_far_ends"][-1], res
    # the controller counts the stalls it got past: a kick can carry the capsule over the next
    # fold too (one fewer), a stall just past a fold's far end can look like a fold (one more).
    # The bag's x_c is the evidence, the count a belief; it must have engaged and crossed
    assert 1 <= res["folds_crossed_by_controller"] <= n_folds + 1, res


@pytest.mark.timeout(120)
@pytest.mark.parametrize("case", ["case2", "case3", "case4", "case5"])
def test_closed_loop_crosses_each_table2_fold_and_continues(ros_procs, tmp_path, case, request):
    if case == "case3":
        res, _ = request.getfixturevalue("case3_run")
    else:
        res = demo(ros_procs, tmp_path, "--fold", case, "--duration", f"{BUDGET:g}")
    print(f"CROSS {case}: crossed_at {res['crossed_at']} s, boost {res['boost_time_used']:.3f} s")
    assert_crossed_all(res, 1)
    assert res["crossed_at"][-1] < BUDGET
    assert res["lossless"], res["sequence_gaps"]          # every batch and event recorded
    assert res["continued_forward"]
    assert "crossing" in res["phases"]
    # the simulator exits at the end of its budget: the state stream stops and the controller
    # says so (it stops commanding; judged on the wall clock, sim time having stopped)
    assert res["phase_sequence"][-1] == "stale", res["phase_sequence"]


@pytest.mark.timeout(120)
def test_fixed_cruise_without_the_logic_does_not_cross(ros_procs, tmp_path):
    res = demo(ros_procs, tmp_path, "--fold", "case2", "--duration", f"{BUDGET:g}",
               "--controller-param", "fixed_cruise:=true")
    assert not res["crossed"], res
    assert res["x_c_max"] >= res["fold_starts"][0], res      # it did reach the fold
    assert res["x_c_max"] < res["fold_far_ends"][0], res
    # cruise throughout (idle before the driver is active, stale after the simulator exits)
    assert [p for p in res["phase_sequence"] if p not in ("idle", "stale")] == ["cruise"], res["phase_sequence"]
    assert res["folds_crossed_by_controller"] == 0


@pytest.mark.timeout(150)
def test_closed_loop_crosses_a_train_of_three_mixed_folds_end_to_end(ros_procs, tmp_path):
    train = REPO_ROOT / "config" / "fold_train_mixed.yaml"   # case2, case5, case3, 32 mm apart
    res = demo(ros_procs, tmp_path, "--fold-train", str(train), "--duration", f"{TRAIN_BUDGET:g}")
    print(f"TRAIN: crossed_at {res['crossed_at']} s, boost {res['boost_time_used']:.3f} s")
    assert_crossed_all(res, 3)
    assert res["lossless"], res["sequence_gaps"]
    assert res["continued_forward"]


@pytest.mark.timeout(150)
def test_demo_analyze_and_controller_give_the_same_crossing_events_by_name(ros_procs, case3_run):
    """One demo bag, three readers, one set of names (capsule_model.analysis.CROSSING_EVENTS):
    the demo's outcome, `./capsule analyze --json` and the controller's own status text give the
    same engaged_at and cleared_at; demo and analyze the same crossed_at, time_to_cross and
    contact episodes; and those hold against the bag read by rosbags (an independent reader):
    crossed_at is the first sample past the fold's far end, engaged_at the stamp of the first
    status in phase 'engaged', cleared_at of the first in 'crossed'."""
    import re

    import numpy as np
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    res, bag = case3_run
    (fc,) = res["crossings"]
    p = ros_procs.start(["./capsule", "analyze", res["bag"], "--json"], name="analyze")
    assert p.wait(timeout=120) == 0, p.output(tail=20)
    an = json.loads(p.lines[-1])
    assert an["crossings"] == res["crossings"]          # the same events, the same names
    assert all(fc[k] is not None for k in ("engaged_at", "crossed_at", "time_to_cross", "cleared_at")), fc
    assert fc["time_to_cross"] == fc["crossed_at"] - fc["engaged_at"]
    assert fc["contact"][-1]["left"] == "forward"

    t, x, status = [], [], []
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        for c, _lt, raw in r.messages([c for c in r.connections
                                       if c.topic in ("/capsule/state_batch", "/controller/status")]):
            m = r.deserialize(raw, c.msgtype)
            if c.topic == "/capsule/state_batch":
                t.append(m.t)
                x.append(m.x_c)
            else:
                status.append((m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.phase_label, m.message))
    t, x = np.concatenate(t), np.concatenate(x)
    order = np.argsort(t, kind="stable")
    t, x = t[order], x[order]
    assert fc["crossed_at"] == t[np.nonzero(x > fc["far_end"])[0][0]]
    first = {label: (stamp, msg) for stamp, label, msg in reversed(sorted(status, key=lambda s: s[0]))}
    assert fc["engaged_at"] == pytest.approx(first["engaged"][0], abs=1e-9)
    assert fc["cleared_at"] == pytest.approx(first["crossed"][0], abs=1e-9)
    # the controller's text names the same events, with the same values
    assert f"engaged_at {fc['engaged_at']:.3f} s" in first["engaged"][1], first["engaged"]
    assert re.search(rf"cleared_at {fc['cleared_at']:.3f} s: .* after engaged_at {fc['engaged_at']:.3f} s",
                     first["crossed"][1]), first["crossed"]
    after = [msg for _s, label, msg in status if label == "cruise" and "cruising after fold 1" in msg]
    assert after and f"(engaged_at {fc['engaged_at']:.3f} s, cleared_at {fc['cleared_at']:.3f} s)" in after[0]


@pytest.mark.timeout(240)
def test_closed_loop_replay_reproduces_the_recorded_outcome_and_shows_a_changed_kick(ros_procs, case3_run):
    """`replay-controller BAG --closed-loop`: with nothing changed, every command and every
    chunk of samples is the recording's and the outcome row is identical; with kick_time 50 ms
    (80 ms recorded) the commands differ from the kick on and both outcomes are printed, the
    recorded one as the bag says (commands counted and the excitation energy integrated from
    /coil/applied by rosbags, an independent reader); two runs of the change give one report."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    res, bag = case3_run

    def closed_loop(*extra: str) -> dict:
        p = ros_procs.start(["./capsule", "replay-controller", res["bag"], "--closed-loop", "--json", *extra],
                            name="closed-loop")
        assert p.wait(timeout=180) == 0, p.output(tail=20)
        return json.loads(p.lines[-1])

    same = closed_loop()
    assert same["identical"] and same["diverged"] is None, same
    assert same["recorded"] == same["closed_loop"] and same["recorded"]["crossed"]
    assert same["identical_sample_chunks"] == round(BUDGET / 0.01)   # every 10 ms chunk, bit for bit
    # (shadow_driver_mismatch_at: where the shadow driver could not be given the recorded commands
    # so that its pieces are the recorded ones; reported, it matters only after a change. Seen once
    # in 3 runs, at the kick: a limit of the inference, see replay_closed_loop's docstring)

    n_cmd, energy = 0, 0.0
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        for c, _lt, raw in r.messages([c for c in r.connections if c.topic in ("/coil/command", "/coil/applied")]):
            m = r.deserialize(raw, c.msgtype)
            if c.topic == "/coil/command":
                n_cmd += 1
            else:
                for pc in m.pieces:
                    energy += (pc.t1 - pc.t0) * (pc.amplitude0 ** 2 + pc.amplitude0 * pc.amplitude1
                                                 + pc.amplitude1 ** 2) / 3.0
    assert same["recorded"]["commands"] == n_cmd
    assert same["recorded"]["excitation_energy"] == pytest.approx(energy, rel=1e-12)

    changed = closed_loop("-p", "kick_time:=0.05")
    assert changed["overrides"] == {"kick_time": 0.05}
    assert changed["recorded"] == same["recorded"]
    d = changed["diverged"]
    assert d is not None and d["recorded"]["burst_time"] == pytest.approx(0.08) \
        and d["replayed"]["burst_time"] == pytest.approx(0.05), d
    assert d["time"] >= same["recorded"]["engaged_at"]     # the kick comes after the engagement
    assert not changed["identical"] and changed["closed_loop"] != changed["recorded"]
    assert closed_loop("-p", "kick_time:=0.05") == changed            # deterministic
    p = ros_procs.start(["./capsule", "replay-controller", res["bag"], "--closed-loop", "-p", "kick_time:=0.05"],
                        name="closed-loop-text")
    assert p.wait(timeout=180) == 0, p.output(tail=20)
    out = p.output()
    assert "recorded" in out and "closed loop" in out and "outcomes differ" in out and "Traceback" not in out


# The +-20 % robustness trials (mu, tissue stiffness) are measured by
# bench/controller_trials.py (a crossing rate over repeats), see the README section
# "Controller and demo" for the last numbers.


@pytest.mark.timeout(60)
def test_invalid_controller_parameter_file_is_refused_before_anything_starts(ros_procs, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("capsule_controller:\n  ros__parameters:\n    stall_speed: -3.0\n")
    out = tmp_path / "never"
    p = ros_procs.start(["./capsule", "demo", "-o", str(out), "--controller-params", str(bad)], name="demo")
    assert p.wait(timeout=60) == 2
    assert "stall_speed" in p.output() and "allowed" in p.output()
    assert not out.exists()          # the recorder never started
    q = ros_procs.start(["./capsule", "control", "--params", str(bad)], name="control")
    assert q.wait(timeout=60) == 2
    assert "refused to start: invalid parameter stall_speed = -3.0: allowed [0, 1] m/s" in q.output()


@pytest.mark.timeout(60)
@pytest.mark.parametrize("fold", ["none", "case1"])
def test_demo_without_a_fold_is_refused(ros_procs, tmp_path, fold):
    out = tmp_path / "never"
    p = ros_procs.start(["./capsule", "demo", "--json", "-o", str(out), "--fold", fold], name="demo")
    assert p.wait(timeout=60) == 2, p.output()
    assert "has no fold" in p.output()
    assert not out.exists()


# --- state-stream stop on the live system ---------------------------------------------------


@pytest.mark.timeout(90)
def test_state_stream_stop_stops_commanding_and_the_watchdog_zeroes_the_coil(ros_procs, ros_client):
    from capsule_msgs.msg import CoilDriverStatus, ControllerStatus, ExcitationCommand
    from capsule_msgs.srv import StepSimulation
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from std_srvs.srv import SetBool

    qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=50)
    lock = threading.Lock()
    status: list[ControllerStatus] = []
    cmds: list[float] = []          # wall arrival times
    coil: list[CoilDriverStatus] = []

    def keep(lst, item):
        with lock:
            lst.append(item)
    ros_client.create_subscription(ControllerStatus, "controller/status", lambda m: keep(status, m), qos)
    ros_client.create_subscription(ExcitationCommand, "coil/command", lambda m: keep(cmds, time.monotonic()), qos)
    ros_client.create_subscription(CoilDriverStatus, "coil/status", lambda m: keep(coil, m), qos)

    sim = ros_procs.start(["./capsule", "sim", "--fold", "case3"], name="sim")
    ctl = ros_procs.start(["./capsule", "control"], name="control")
    ctl.wait_for_line("controller ready", timeout=60)
    sim.wait_for_line("running", timeout=60)
    wait_until(lambda: len(cmds) > 20 and any(s.phase_label == "cruise" for s in status) and len(coil) > 0,
               30, "cruise commands and coil status")
    with lock:
        assert coil and coil[-1].state == CoilDriverStatus.STATE_ACTIVE
    r = call(ros_client, SetBool, "sim/pause", SetBool.Request(data=True))
    assert r.success, r.message
    wait_until(lambda: status and status[-1].phase == ControllerStatus.PHASE_STALE, 5, "stale status")
    with lock:
        msg = status[-1].message
    assert "no /capsule/state" in msg and "stopped commanding" in msg, msg
    # the clock here is the controller's own: stale, it publishes its status every 0.5 s (wall).
    # A command sent before the first stale status may still be in flight (another topic,
    # another writer); by the next status it has arrived. Then two more statuses, none a command.
    def stale_statuses_after(k: int):
        return lambda: sum(1 for m in status[k:] if m.phase == ControllerStatus.PHASE_STALE) >= 1

    with lock:
        k = len(status)
    wait_until(stale_statuses_after(k), 5, "the next stale status")
    with lock:
        n, k = len(cmds), len(status)
    wait_until(lambda: len(status) >= k + 2, 5, "two more stale statuses")
    with lock:
        assert len(cmds) == n, f"{len(cmds) - n} commands while the state stream was stopped"
        assert all(m.phase == ControllerStatus.PHASE_STALE for m in status[k - 1:]), [m.phase_label for m in status]
    # model time advances (paused simulator stepped) with no command arriving: the driver's
    # watchdog (0.5 s) faults and the coil goes to zero. The controller is stopped first: a
    # live one takes the stepped states as the stream coming back and commands again (the
    # batches of an 0.8 s step reach it while the step runs)
    rc_ctl = ctl.stop()
    assert rc_ctl == 0, ctl.output(tail=30)
    r = call(ros_client, StepSimulation, "sim/step", StepSimulation.Request(duration=0.8))
    assert r.success, r.message
    # the fault ramps the amplitude to zero over fault_ramp_time (0.1 s of model time): a status
    # may come mid-ramp (seen: 0.075 N), so wait for the one at zero, still in fault
    wait_until(lambda: coil and coil[-1].state == CoilDriverStatus.STATE_FAULT and coil[-1].applied_amplitude == 0.0,
               10, "coil fault at zero amplitude")
    with lock:
        last = coil[-1]
        first_fault = next(i for i, c in enumerate(coil) if c.state == CoilDriverStatus.STATE_FAULT)
        assert all(c.state == CoilDriverStatus.STATE_FAULT for c in coil[first_fault:])
    assert "watchdog" in last.fault_reason.lower(), last.fault_reason
    rc_sim = sim.stop()
    assert rc_sim == 0, sim.output(tail=30)


@pytest.mark.timeout(60)
def test_time_the_controller_itself_did_not_run_is_no_silence_of_its_input():
    """The staleness check (no state for stale_timeout, 0.25 s of wall time) counts only time in
    which the node ran. A node that was itself not scheduled for 0.4 s (its 50 ms check that
    much late: a machine short of CPU, a stopped process) cannot tell that its input stopped,
    and the states sent meanwhile may still be on their way in: issue 19's case 5 demo beside a
    loaded worker, whose controller, idle 0.29 s, went STALE at once on waking, at 0.260 s of
    model time, while the simulator had sent to 0.55 s. Silence while it runs is still STALE.
    A real node in this process; its wall timer's callback called by hand, the sleeps being
    the time it does not run."""
    import rclpy
    from capsule_msgs.msg import CapsuleStateBatch

    from capsule_control.logic import Phase
    from capsule_control.node import WALL_TICK, ControllerNode
    from capsule_control.params import load_file, resolve, validate

    values = validate(load_file(resolve("config/controller.yaml")))
    ctx = rclpy.Context()
    rclpy.init(context=ctx, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = None
    try:
        node = ControllerNode(values, context=ctx)
        node.listen()
        m = CapsuleStateBatch()
        m.dt, m.first_seq = 1e-4, 0
        m.t = [k * 1e-4 for k in range(100)]          # 0 .. 9.9 ms: samples at 0, 1, ... 9 ms
        m.x_c = m.v_c = [0.0] * 100
        node._on_batch(m)
        node._on_wall_timer()
        time.sleep(0.4)                                # the node does not run
        node._on_wall_timer()
        assert node.ctrl.phase != Phase.STALE and node.stale_at == [], node.ctrl.phase
        for _ in range(200):                            # it runs, every 50 ms, and no state comes
            time.sleep(WALL_TICK)
            node._on_wall_timer()
            if node.ctrl.phase == Phase.STALE:
                break
        assert node.ctrl.phase == Phase.STALE and node.stale_at == [pytest.approx(0.009, abs=1e-12)], node.stale_at
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)
