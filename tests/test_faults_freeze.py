"""A frozen or dead part (issue 23): an observer's death is told, not fatal; replay compares what the
controller saw; a SIGSTOPped required part fails the run, named by its liveliness. Real signals
over DDS."""
from __future__ import annotations

import os
import re
import signal
import time
from pathlib import Path

import pytest

from rosproc import call, ros_client  # noqa: F401  (fixture)

from faultlib import CHUNK, DEMO, free_port, replay_controller, child_pid, last_json, read_with_rosbags


# --- issue 23: an observer's death is told, not fatal; replay compares what the controller saw

@pytest.mark.timeout(300)
def test_view_killed_mid_demo_is_noted_and_the_run_goes_to_its_duration_and_crosses(ros_procs, tmp_path):
    """Issue 23 case 4: the view SIGKILLed 0.5 s into the cruise stopped the run at 3.51 s of 8
    with exit 1. It is an observer: the run goes on to its duration (5 s of model time), crosses,
    is lossless, exits 0, and its outcome names the observer's death; the controller's replay of
    the bag has no divergence."""
    demo = ros_procs.start([*DEMO, "--duration", "5", "--view", "--view-port", str(free_port()),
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
    r = replay_controller(res["bag"])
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
    r = replay_controller(res["bag"])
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
