"""`./capsule replay-controller BAG --over-ros`: a recorded run's inputs played over DDS into a
live controller node, its commands recorded and compared with the bag's, as the offline replay
(capsule_control.replay) compares the pure logic's; without --over-ros, the offline replay.

One bring-up on a ROS domain of its own (capsule_bringup.domains), as a supervisor:
1. a recorder of the controller's outputs (/coil/command, /controller/status, and its
   parameters), READY first;
2. the controller node (`./capsule control`) with the configuration the offline replay uses
   (the bag's recorded parameters, then -p overrides), waiting for that recorder; use_sim_time
   true, as when recording (the node's clock follows the bag's /clock);
3. the player (`./capsule play`) of what the controller followed: its state stream
   (state_input), /coil/status and, if recorded, /clock, waiting until the controller is
   subscribed and matched on every one of them (`--wait-for-node`), so that it gets the bag from
   the first message on, at `--rate` (1: the recorded timing, which its wall-clock staleness
   check sees as it did when recording), in the order the messages were sent
   (`--message-order sent`, as the offline replay reads them).
The end: the player has published everything and every subscriber acknowledged it; the
controller has taken its last input when it reports STALE stamped at the bag's last state
sample (no state for stale_timeout of wall time: where the recording ends for the controller),
seen by a subscriber of /controller/status in this process. Then the controller and the
recorder stop, and the live recording is read back: its /coil/command complete from seq 0 (a
command lost on the way to the recorder would read as a divergence that the controller never
made), then compared command by command with the bag's (capsule_control.replay.first_divergence).

Exit 0: as many commands, each equal (stamp and every field); 1: the first divergence, or the
run failed (a part died or hung, the live recording incomplete) with the reason; 2: bad input
(no bag, no controller input in it, a refused parameter), nothing started; 130/143 interrupted.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from capsule_control import replay as offline
from capsule_control.params import NODE_NAME
from capsule_graph import exits
from capsule_graph import topics as T
from capsule_graph.log import parse_summary
from capsule_params import repo_root

from .domains import run_domain
from .supervisor import Child, Supervisor

CLI = str(repo_root() / "tools" / "capsule_cli.py")
OUTPUTS = [T.COIL_COMMAND.name, T.CONTROLLER_STATUS.name]     # what the live controller publishes
END_TIMEOUT = 30.0       # [s wall] after the player's end, for the controller's last input


def main(argv: list[str]) -> int:
    a = offline.parser().parse_args(argv[1:])
    if not a.over_ros:
        return offline.run(a)
    return run(a)


def bag_inputs(bag: str | Path, state_topic: str, state_rate: float) -> dict[str, Any]:
    """What the controller takes from `bag`: message counts of its state topic, /coil/status and
    /clock, and the stamp [ns] of the last state sample it would step on (the node's own
    sampling of a batch, capsule_control.node.batch_samples). ReplayError if it holds no state."""
    from capsule_bag.reader import BagError, BagReader
    from capsule_msgs.msg import CapsuleState, CapsuleStateBatch
    from rclpy.serialization import deserialize_message

    from capsule_control.node import batch_samples, to_stamp

    counts = {state_topic: 0, T.COIL_STATUS.name: 0, T.CLOCK.name: 0}
    last = None
    try:
        for raw in BagReader(bag).messages_by_time(set(counts)):
            counts[raw.topic] += 1
            if raw.topic == state_topic:
                last = raw.data
    except BagError as exc:
        raise offline.ReplayError(str(exc)) from None
    if last is None:
        raise offline.ReplayError(f"{bag}: no {state_topic} recorded (the controller's input): nothing to play")
    if state_topic == T.STATE_BATCH.name:
        samples = batch_samples(deserialize_message(bytes(last), CapsuleStateBatch), state_rate)
        t_end = samples[-1][0] if samples else None
    else:
        m = deserialize_message(bytes(last), CapsuleState)
        t_end = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
    end_ns = None
    if t_end is not None:
        st = to_stamp(t_end)
        end_ns = st.sec * 1_000_000_000 + st.nanosec
    return {"counts": counts, "end_ns": end_ns, "end": t_end}


class StatusWatch:
    """A subscriber of the live controller's /controller/status in this process: the STALE
    statuses it reports (their stamps [ns]), and the event of one at or after `end_ns`."""

    def __init__(self, domain: int, end_ns: int) -> None:
        os.environ["ROS_DOMAIN_ID"] = str(domain)      # before rclpy.init: its participant's domain
        import rclpy
        from capsule_msgs.msg import ControllerStatus
        from rclpy.executors import SingleThreadedExecutor

        from capsule_graph import qos

        self.end_ns = end_ns
        self.stale_ns: list[int] = []
        self.done = threading.Event()
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self.node = rclpy.create_node("capsule_replay_watch", context=self.ctx)
        stale = ControllerStatus.PHASE_STALE

        def on_status(m: ControllerStatus) -> None:
            if m.phase == stale:
                ns = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
                self.stale_ns.append(ns)
                if ns >= self.end_ns:
                    self.done.set()
        self.node.create_subscription(ControllerStatus, T.CONTROLLER_STATUS.name, on_status, qos.LOSSLESS)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.thread = threading.Thread(target=self.ex.spin, daemon=True)
        self.thread.start()

    def close(self) -> None:
        import rclpy

        self.ex.shutdown(timeout_sec=2)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)
        self.thread.join(timeout=2)


def run(a: argparse.Namespace) -> int:
    """The over-ROS replay of the parsed command line (capsule_control.replay.parser); its exit code."""
    import yaml

    say = (lambda s: print(s, file=sys.stderr, flush=True)) if a.json else (lambda s: print(s, flush=True))
    try:
        overrides = offline.parse_overrides(a.param)
        values, source = offline.controller_values(a.bag, overrides)
        state_topic = T.STATE_BATCH.name if values["state_input"] == "state_batch" else T.STATE.name
        inputs = bag_inputs(a.bag, state_topic, values["state_rate"])
        recorded = offline.recorded_commands(a.bag)
    except offline.ReplayError as exc:
        print(f"replay-controller: {exc}", file=sys.stderr)
        return exits.BAD_INPUT
    if not a.rate > 0:
        print(f"replay-controller: --rate must be > 0, got {a.rate}", file=sys.stderr)
        return exits.BAD_INPUT
    if a.domain_id is not None and not 0 <= a.domain_id <= 232:
        print(f"replay-controller: --domain-id {a.domain_id}: allowed 0..232", file=sys.stderr)
        return exits.BAD_INPUT
    if a.output and Path(a.output).exists():
        print(f"replay-controller: -o {a.output}: exists (the live recording goes to a new directory)",
              file=sys.stderr)
        return exits.BAD_INPUT
    work = Path(tempfile.mkdtemp(prefix="capsule-replay-ros-"))
    live = Path(a.output).resolve() if a.output else work / "live"
    params = work / "controller.yaml"
    params.write_text(yaml.safe_dump({NODE_NAME: {"ros__parameters": values}}))
    domain, lock = run_domain(a.domain_id, "replay-controller")
    if domain is None:
        return exits.FAILED
    played = [state_topic, T.COIL_STATUS.name] + ([T.CLOCK.name] if inputs["counts"][T.CLOCK.name] else [])
    say(f"replay-controller: over ROS on ROS_DOMAIN_ID={domain}: {a.bag} ({', '.join(played)}) at rate "
        f"{a.rate:g} into a live {NODE_NAME}, its commands recorded to {live}")
    sup = Supervisor(env=dict(os.environ, ROS_DOMAIN_ID=str(domain)), cwd=str(repo_root()), echo=a.verbose)
    sup.install_signals()
    watch = None
    error = None
    try:
        watch = StatusWatch(domain, inputs["end_ns"])
        error = _run(sup, a, live, params, played, watch)
    finally:
        sup.stop_all()
        if watch is not None:
            watch.close()
        if lock is not None:
            lock.close()
    if sup.interrupted is not None:
        print(f"replay-controller: interrupted by {signal.Signals(sup.interrupted).name}", file=sys.stderr)
        shutil.rmtree(work, ignore_errors=True)
        return exits.interrupted_by(sup.interrupted)
    if error is None:
        late = [c for c in sup.children if c.returncode not in (0, None)]
        if late:
            error = "; ".join(f"{c.exit_text()} when stopped (last output:\n{c.tail()})" for c in late)
    rep: dict[str, Any] = {"bag": str(a.bag), "configuration": source, "overrides": overrides,
                           "inputs": {**{t.lstrip("/"): 0 for t in offline.INPUTS},
                                      **{t.lstrip("/"): n for t, n in inputs["counts"].items()}},
                           "inputs_end": inputs["end"], "over_ros": True, "domain_id": domain, "rate": a.rate,
                           "live_bag": str(live) if a.output else None,
                           "stale_at": [ns * 1e-9 for ns in (watch.stale_ns if watch else [])],
                           "recorded_commands": len(recorded)}
    # the player's timekeeping: a live controller goes STALE on stale_timeout of wall time
    # without state, so a player that fell that far behind explains a divergence there
    played_summary = next((f for c in sup.children if c.name == "play" for f in map(parse_summary, c.lines)
                           if f is not None), None)
    if played_summary is not None:
        rep["player_late_max"], rep["player_late_at"] = played_summary["late_max"], played_summary["late_at"]
        say(f"replay-controller: the player published each input at most {rep['player_late_max'] * 1e3:.1f} ms "
            "behind its recorded time" + (f" (at {rep['player_late_at']:.3f} s of the bag)"
                                           if rep["player_late_at"] is not None else ""))
    if error is None:
        error, live_cmds = _read_live(live)
        if error is None:
            rep["replayed_commands"] = len(live_cmds)
            rep["divergence"] = offline.first_divergence(recorded, [(offline._stamp_ns(m), m) for m in live_cmds])
            rep["identical"] = rep["divergence"] is None
    shutil.rmtree(work, ignore_errors=True)      # the live recording too, unless -o put it elsewhere
    if error is not None:
        rep.update(error=error, identical=False, divergence=None, replayed_commands=None)
        print(f"replay-controller: FAILED: {error}", file=sys.stderr, flush=True)
        if a.json:
            print(json.dumps(rep), flush=True)
        return exits.FAILED
    offline.print_report(rep, a.bag, a.json, how="a player into a live controller node over ROS")
    return exits.OK if rep["identical"] else exits.FAILED


def _run(sup: Supervisor, a: argparse.Namespace, live: Path, params: Path, played: list[str],
         watch: StatusWatch) -> str | None:
    """Start recorder, controller and player in order and wait until the controller has taken
    its last input. None on success, else what went wrong."""
    py = sys.executable

    def died(c: Child) -> str:
        return f"{c.exit_text()} (last output:\n{c.tail()})"

    rec = sup.start("record", [py, CLI, "record", "-o", str(live), *OUTPUTS, "--node-params", NODE_NAME],
                    role="recorder")
    if rec.wait_for("READY", 60) is None:
        return None if sup.interrupted is not None else \
            died(rec) if rec.t_exit is not None else "recorder did not print READY in 60 s"
    sup.start("control", [py, CLI, "control", "--params", str(params), "--wait-for-recorder"])
    # the player waits for the controller on the graph (it subscribes once the recorder is matched)
    play = sup.start("play", [py, CLI, "play", str(a.bag), "--topics", *played, "--rate", f"{a.rate:g}",
                              "--message-order", "sent",
                              "--wait-for-node", NODE_NAME, "--node-timeout", "90", "--wait-for-subscribers", "0"])
    sup.expect_exit("play")
    c = sup.wait_event(240 + 2 * _bag_seconds(a.bag) / a.rate)
    if sup.interrupted is not None:
        return None
    if c is None:
        return "the player still playing after its wall budget"
    if c is not play or play.returncode != exits.OK:
        return died(c)
    end = time.monotonic() + END_TIMEOUT
    while not watch.done.wait(0.1):
        if sup.interrupted is not None:
            return None
        other = sup.ended()
        if other is not None and other is not play:
            return died(other)
        if time.monotonic() > end:
            return (f"the controller did not report taking its last input (STALE at t >= "
                    f"{watch.end_ns * 1e-9:.6f} s) within {END_TIMEOUT:g} s of the player's end")
    return None


def _bag_seconds(bag: str | Path) -> float:
    """The bag's span of log time [s] (0 if unknown)."""
    from capsule_bag.player import bag_summary

    s = bag_summary(bag)
    if s is None or s[1] is None or s[2] is None:
        return 0.0
    return (s[2] - s[1]) * 1e-9


def _read_live(live: Path) -> tuple[str | None, list]:
    """(None, the live controller's commands) if its recording holds every /coil/command and
    /controller/status from seq 0 without a gap; else (why not, [])."""
    from capsule_bag.info import bag_info
    from capsule_bag.reader import BagError

    try:
        info = bag_info(live)
        ok, problems = info.lossless(OUTPUTS)
        cmds = offline.recorded_commands(live)
    except BagError as exc:
        return f"the live recording {live}: {exc}", []
    if not ok:
        return f"the live recording {live} is not complete: {'; '.join(problems)}", []
    return None, cmds
