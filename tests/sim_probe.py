"""A controller-like client of the simulator for the tests and the benchmark (its own process).

Subscribes to what the simulator publishes (lossless topics and /coil/status with RELIABLE
KEEP_ALL, as the contract says: a KEEP_LAST status reader lost statuses while the probe lagged
a fast-mode simulator), commands the coil (KEEP_ALL, as the controller node does) on /coil/command from a schedule in model time like a
controller would, and writes everything it received to an .npz when it has seen model time
`--until` (or on SIGINT). It knows nothing of the driver behind /coil: the same probe runs
against every driver.

    python tests/sim_probe.py --out run.npz --until 1.0 \
        --schedule '[[0, 0.2, 45, 0], [0.5, 0.2, 55, 0], [0.8, null]]' \
        --once '[[0.3, NaN, 45, 0]]'

schedule: [t_from, A, f, ramp]: from model time t_from on, send that command every
--period of model time; [t_from, null] stops commanding (silence). once: [t, A, f, ramp] sent
a single time when model time passes t (values may be NaN/Infinity/negative).
--until-refused N: not done before a /coil/status counting N refused commands has arrived too
(a product signal to wait on: a fast-mode simulator leaves a silent client behind after
fast_lead_timeout, so commands sent after a silence may reach it only later in model time).
Prints READY once its subscriptions exist, REACHED when done, then DONE with counts.
"""
from __future__ import annotations

import argparse
import json
import signal
import sys
import time

import numpy as np
import rclpy
from capsule_msgs.msg import (CapsuleState, CapsuleStateBatch, CoilDriverStatus, ControllerStatus,
                              ExcitationCommand, HybridEventArray)
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock

LOSSLESS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_ALL)
CONTROL = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=10)
STATE_FIELDS = ("seq", "x_m", "v_m", "x_c", "v_c", "x_r", "v_r", "f_e", "f_i", "f_b", "f_f",
                "amplitude", "frequency", "phase", "mode", "fold_contact")
BATCH_FIELDS = ("t", "x_m", "v_m", "x_c", "v_c", "x_r", "v_r", "f_e", "f_i", "f_b", "f_f",
                "amplitude", "frequency", "phase")
STATUS_FIELDS = ("state", "applied_amplitude", "applied_frequency", "target_amplitude", "command_age",
                 "boost_budget", "commands_accepted", "commands_refused")


def ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class Probe(Node):
    def __init__(self, a: argparse.Namespace) -> None:
        super().__init__("sim_probe")
        self.a = a
        self.schedule = sorted(json.loads(a.schedule), key=lambda e: e[0])
        self.once = sorted(json.loads(a.once), key=lambda e: e[0])
        self.t_model = -1.0
        self.next_cmd = 0.0
        self.next_progress = 0.0
        self.received = 0  # lossless messages so far
        self.refused = 0   # the highest commands_refused of any /coil/status received
        self.done = False
        self.state: list[tuple] = []
        self.state_wall: list[float] = []
        self.batches: list[dict] = []
        self.events: list[tuple] = []
        self.event_batches: list[int] = []
        self.clock: list[int] = []
        self.status: list[tuple] = []
        self.status_text: list[tuple[str, str, str]] = []
        self.sent: list[tuple] = []
        topics = set(a.topics.split(","))
        self.reached = {k: -1.0 for k in ("state", "batch", "events") if k in topics}
        if "state" in topics:
            self.create_subscription(CapsuleState, "capsule/state", self.on_state, LOSSLESS)
        if "batch" in topics:
            self.create_subscription(CapsuleStateBatch, "capsule/state_batch", self.on_batch, LOSSLESS)
        if "events" in topics:
            self.create_subscription(HybridEventArray, "capsule/events", self.on_events, LOSSLESS)
        if "clock" in topics:
            self.create_subscription(Clock, "/clock", self.on_clock, CONTROL)
        if "status" in topics:
            self.create_subscription(CoilDriverStatus, "coil/status", self.on_status, LOSSLESS)
        self.cmd_pub = self.create_publisher(ExcitationCommand, "coil/command", LOSSLESS)
        # --report-status: a /controller/status stamped with each new model time seen, as the
        # controller node reports what it has taken in whether or not it commands
        self.status_pub = self.create_publisher(ControllerStatus, "controller/status", LOSSLESS) \
            if a.report_status else None

    # --- model time drives the schedule, like a controller on sim time
    def tick(self, t: float) -> None:
        if t <= self.t_model:
            return
        self.t_model = t
        while self.once and self.once[0][0] <= t:
            _, A, f, ramp = self.once.pop(0)
            self.send(A, f, ramp)
        if self.schedule and t >= self.next_cmd:
            current = [e for e in self.schedule if e[0] <= t]
            if current and current[-1][1] is not None:
                _, A, f, ramp = current[-1]
                self.send(A, f, ramp)
            self.next_cmd = t + self.a.period
        if self.status_pub is not None:
            m = ControllerStatus()
            t_ns = max(0, int(round(t * 1e9)))
            m.header.stamp.sec, m.header.stamp.nanosec = t_ns // 1_000_000_000, t_ns % 1_000_000_000
            self.status_pub.publish(m)
        if self.a.progress and t >= self.next_progress:
            print(f"AT {t:.3f}", flush=True)
            self.next_progress = t + self.a.progress
        self.check_done()

    def check_done(self) -> None:
        """Done when every lossless topic subscribed to has reached `until` (they are
        delivered independently, so one may run ahead of another)."""
        if not self.a.until:
            return
        u = self.a.until - 1e-9
        self.done = all(t >= u for t in self.reached.values()) and self.refused >= self.a.until_refused

    def send(self, A, f, ramp) -> None:
        m = ExcitationCommand()
        # stamped with the model time seen, like a controller running on sim time
        t_ns = max(0, int(round(self.t_model * 1e9)))
        m.header.stamp.sec, m.header.stamp.nanosec = t_ns // 1_000_000_000, t_ns % 1_000_000_000
        m.amplitude, m.frequency, m.ramp_time = float(A), float(f), float(ramp)
        self.cmd_pub.publish(m)
        self.sent.append((self.t_model, m.amplitude, m.frequency, m.ramp_time))

    def on_state(self, m: CapsuleState) -> None:
        self.received += 1
        self.state_wall.append(time.monotonic())
        self.state.append((ns(m.header.stamp), *(getattr(m, f) for f in STATE_FIELDS)))
        self.reached["state"] = ns(m.header.stamp) * 1e-9
        self.tick(ns(m.header.stamp) * 1e-9)
        self.check_done()

    def on_batch(self, m: CapsuleStateBatch) -> None:
        self.received += 1
        b = {f: np.frombuffer(getattr(m, f), dtype=np.float64).copy() for f in BATCH_FIELDS}
        b["mode"] = np.frombuffer(bytes(m.mode), dtype=np.uint8).copy()
        b["fold_contact"] = np.array(m.fold_contact, dtype=bool)
        b["batch_seq"], b["first_seq"], b["dt"], b["stamp"] = m.batch_seq, m.first_seq, m.dt, ns(m.header.stamp)
        b["wall"] = time.monotonic()
        self.batches.append(b)
        if len(m.t):
            self.reached["batch"] = m.t[-1]
            self.tick(m.t[-1])
            self.check_done()

    def on_events(self, m: HybridEventArray) -> None:
        self.received += 1
        self.event_batches.append(m.batch_seq)
        self.reached["events"] = ns(m.header.stamp) * 1e-9
        self.check_done()
        for e in m.events:
            self.events.append((e.seq, e.kind, e.t, ns(e.header.stamp), e.x_c, e.v_c, e.x_r, e.v_r,
                                e.mode_before, e.mode_after, m.batch_seq))

    def on_clock(self, m: Clock) -> None:
        self.clock.append(ns(m.clock))

    def on_status(self, m: CoilDriverStatus) -> None:
        self.status.append((ns(m.header.stamp), *(getattr(m, f) for f in STATUS_FIELDS)))
        self.status_text.append((m.driver, m.last_refusal, m.fault_reason))
        self.refused = max(self.refused, m.commands_refused)
        self.check_done()

    def save(self, path: str) -> None:
        out: dict[str, np.ndarray] = {}
        st = np.array(self.state, dtype=np.float64).reshape(-1, 1 + len(STATE_FIELDS))
        out["state_stamp"] = np.array([s[0] for s in self.state], dtype=np.int64)
        for j, f in enumerate(STATE_FIELDS):
            out[f"state_{f}"] = st[:, j + 1]
        out["state_seq"] = np.array([s[1] for s in self.state], dtype=np.int64)
        out["state_wall"] = np.array(self.state_wall)
        for f in (*BATCH_FIELDS, "mode", "fold_contact"):
            parts = [b[f] for b in self.batches]
            out[f"batch_{f}"] = np.concatenate(parts) if parts else np.empty(0)
        for f in ("batch_seq", "first_seq", "dt", "stamp", "wall"):
            out[f"batches_{f}"] = np.array([b[f] for b in self.batches])
        out["batches_len"] = np.array([len(b["t"]) for b in self.batches], dtype=np.int64)
        ev = np.array(self.events, dtype=np.float64).reshape(-1, 11)
        for j, f in enumerate(("seq", "kind", "t", "stamp", "x_c", "v_c", "x_r", "v_r", "mode_before",
                               "mode_after", "batch_seq")):
            out[f"event_{f}"] = ev[:, j]
        out["event_stamp_ns"] = np.array([e[3] for e in self.events], dtype=np.int64)
        out["events_batch_seq"] = np.array(self.event_batches, dtype=np.int64)
        out["clock"] = np.array(self.clock, dtype=np.int64)
        sa = np.array(self.status, dtype=np.float64).reshape(-1, 1 + len(STATUS_FIELDS))
        out["status_stamp"] = sa[:, 0]
        for j, f in enumerate(STATUS_FIELDS):
            out[f"status_{f}"] = sa[:, j + 1]
        out["status_driver"] = np.array([s[0] for s in self.status_text], dtype=str)
        out["status_last_refusal"] = np.array([s[1] for s in self.status_text], dtype=str)
        out["status_fault_reason"] = np.array([s[2] for s in self.status_text], dtype=str)
        out["sent"] = np.array(self.sent, dtype=np.float64).reshape(-1, 4)
        np.savez(path, **out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    ap.add_argument("--until", type=float, default=0.0, help="model time at which to save and exit")
    ap.add_argument("--schedule", default="[]")
    ap.add_argument("--once", default="[]")
    ap.add_argument("--period", type=float, default=0.02, help="command period [s model time]")
    ap.add_argument("--progress", type=float, default=0.0, help="print AT <t> every this much model time")
    ap.add_argument("--topics", default="state,batch,events,clock,status")
    ap.add_argument("--report-status", action="store_true",
                    help="publish /controller/status stamped with the model time seen (as a controller does)")
    ap.add_argument("--until-refused", type=int, default=0,
                    help="with --until: also wait for a /coil/status with commands_refused >= N")
    a = ap.parse_args(argv)
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = Probe(a)
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    print("READY", flush=True)
    # one executor for the whole run: rclpy.spin_once(node) adds and removes the node at every
    # call (a wait-set rebuild per message received), work a fast-mode run waits for
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while not node.done and not stop:
            executor.spin_once(timeout_sec=0.05)
        if node.done:
            print("REACHED", flush=True)
        # what has already reached this process belongs to the run: take it too, until the
        # topics have been quiet for a moment
        while True:
            before = node.received
            executor.spin_once(timeout_sec=0.3)
            if node.received == before:
                break
        node.save(a.out)
        print(f"DONE state={len(node.state)} batches={len(node.batches)} events={len(node.events)} "
              f"clock={len(node.clock)} status={len(node.status)} sent={len(node.sent)}", flush=True)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
