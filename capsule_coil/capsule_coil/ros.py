"""The coil driver's face on the ROS graph (docs/ros-graph.md): `/coil/command` in,
`/coil/status` out, `/coil/transition` served. The same glue serves the simulated coil inside
the simulator and would serve a hardware driver in a node of its own; a controller sees only
these names, so swapping the driver never touches it.

Thread model: ROS callbacks only queue requests; the owner of the driver (the simulator's
loop, or a hardware node's control loop) calls `apply_pending(driver)` between updates, so a
driver is only ever touched by one thread.
"""
from __future__ import annotations

import math
import threading
import time
from collections import deque
from typing import Callable

from capsule_msgs.msg import CoilApplied, CoilDriverStatus, ExcitationCommand, ExcitationPiece
from capsule_msgs.srv import DriverTransition
from rclpy.node import Node

from capsule_graph import qos
from capsule_graph.request import Request
from capsule_graph.ros_time import to_seconds, to_time

from .commander import CommandAdmission, refuse
from .contract import CoilDriver, Command, DriverState, DriverStatus, Piece, Transition, send


def pieces_msg(pieces: list[Piece], seq: int, driver: str, state: DriverState) -> CoilApplied:
    m = CoilApplied()
    m.header.stamp = to_time(pieces[-1].t1)
    m.seq, m.driver, m.state = seq, driver, int(state)
    m.pieces = [ExcitationPiece(t0=p.t0, t1=p.t1, amplitude0=p.amplitude0, amplitude1=p.amplitude1,
                                frequency0=p.frequency0, frequency1=p.frequency1, phase0=p.phase0) for p in pieces]
    return m


def msg_pieces(m: CoilApplied) -> list[Piece]:
    return [Piece(p.t0, p.t1, p.amplitude0, p.frequency0, p.amplitude1, p.frequency1, p.phase0) for p in m.pieces]


def command_from_msg(msg: ExcitationCommand) -> Command:
    return Command(msg.amplitude, msg.frequency, msg.ramp_time, msg.start_phase, msg.burst_time)


def command_to_msg(cmd: Command, t: float, seq: int) -> ExcitationCommand:
    """The message of `cmd`, stamped with model time t [s] (>= 0), with its sequence number."""
    m = ExcitationCommand()
    m.header.stamp = to_time(t)
    m.amplitude, m.frequency, m.ramp_time = cmd.amplitude, cmd.frequency, cmd.ramp_time
    m.start_phase, m.burst_time = cmd.start_phase, cmd.burst_time
    m.seq = seq
    return m


def status_to_msg(s: DriverStatus, t: float) -> CoilDriverStatus:
    m = CoilDriverStatus()
    m.header.stamp = to_time(t)
    m.state = int(s.state)
    m.state_label = s.state.label
    m.driver = s.driver
    m.applied_amplitude, m.applied_frequency = s.applied_amplitude, s.applied_frequency
    m.target_amplitude, m.target_frequency = s.target_amplitude, s.target_frequency
    m.command_age = s.command_age
    m.continuous_amplitude_limit, m.peak_amplitude_limit = s.continuous_amplitude_limit, s.peak_amplitude_limit
    m.boost_budget = s.boost_budget
    m.frequency_min, m.frequency_max = s.frequency_min, s.frequency_max
    m.commands_accepted = min(s.commands_accepted, 2**32 - 1)
    m.commands_refused = min(s.commands_refused, 2**32 - 1)
    m.last_refusal, m.fault_reason = s.last_refusal, s.fault_reason
    return m


class CoilEndpoint:
    """Subscribes /coil/command, serves /coil/transition, publishes /coil/status for one driver."""

    def __init__(self, node: Node, namespace: str = "coil", service_timeout: float = 5.0) -> None:
        self.node = node
        self._commands: deque[Command | str] = deque()   # a str: a refusal (not the commander's)
        self._transitions: deque[Request] = deque()
        self._lock = threading.Lock()
        self.service_timeout = service_timeout
        self.on_request: Callable[[], None] = lambda: None  # wakes the owner's loop
        # newest command stamp [s] and the wall time it arrived: how far the slowest
        # commanding client has got, for a simulator that must not run away from it
        self.client_time = -math.inf
        self.client_wall = -math.inf
        self.status_pub = node.create_publisher(CoilDriverStatus, f"{namespace}/status", qos.LOSSLESS)
        self.status_seq = 0
        self.sub = node.create_subscription(ExcitationCommand, f"{namespace}/command", self._on_command, qos.COMMAND)
        self.srv = node.create_service(DriverTransition, f"{namespace}/transition", self._on_transition)
        # one commander (capsule_coil.commander): others' commands reach the driver as refusals
        self.admission = CommandAdmission(node, self.sub, node.get_logger().warning)
        self.admission.serve(namespace)

    def _on_command(self, msg: ExcitationCommand, info) -> None:
        refusal = self.admission.check(info, msg.seq, time.monotonic())
        with self._lock:
            self._commands.append(refusal if refusal is not None else command_from_msg(msg))
            if refusal is not None:
                return
        self.client_seen(to_seconds(msg.header.stamp))

    def client_seen(self, t: float) -> None:
        """A commanding client has seen model time `t` (its command's stamp; a simulator also
        feeds its controller's /controller/status stamps): newest kept, the owner's loop woken."""
        with self._lock:
            if t > self.client_time:
                self.client_time, self.client_wall = t, time.monotonic()
        self.on_request()

    def _on_transition(self, req: DriverTransition.Request, resp: DriverTransition.Response):
        r = Request("transition", transition=req.transition)
        with self._lock:
            self._transitions.append(r)
        self.on_request()
        if r.wait(self.service_timeout):
            resp.success, resp.message, state = r.result
            resp.state = int(state)
        else:
            resp.success, resp.message = False, "driver owner busy: transition not applied in time"
        return resp

    def pending(self) -> bool:
        with self._lock:
            return bool(self._commands or self._transitions)

    def apply_pending(self, driver: CoilDriver) -> bool:
        """Hand queued commands and transitions to the driver, in arrival order per kind
        (transitions first). Returns True if a transition was applied."""
        with self._lock:
            commands, self._commands = list(self._commands), deque()
            transitions, self._transitions = list(self._transitions), deque()
        for r in transitions:
            try:
                tr = Transition(r.args["transition"])
            except ValueError:
                r.finish((False, f"unknown transition {r.args['transition']}", driver.state))
            else:
                res = driver.transition(tr)
                r.finish((res.success, res.message, res.state))
        for cmd in commands:
            if isinstance(cmd, str):
                refuse(driver, cmd)
            else:
                send(driver, cmd)
        return bool(transitions)

    def cancel_pending(self, why: str, driver: CoilDriver) -> None:
        with self._lock:
            transitions, self._transitions = list(self._transitions), deque()
        for r in transitions:
            r.finish((False, why, driver.state))

    def publish_status(self, driver: CoilDriver, t: float) -> None:
        m = status_to_msg(driver.status(), t)
        m.seq = self.status_seq     # 0, 1, 2, ...: a recording's loss check covers /coil/status
        self.status_pub.publish(m)
        self.status_seq += 1

    def account(self) -> dict:
        """The endpoint's fields of its node's SUMMARY line (capsule_graph.log.FIELDS)."""
        return {"status": self.status_seq, **self.admission.account()}


class NoEndpoint:
    """The endpoint of a simulator whose driver runs as its own node (coil.driver external): the
    driver node serves /coil/*, the simulator nothing of it; it only keeps how far a commanding
    client has got."""
    client_time = client_wall = -math.inf
    on_request: Callable[[], None] = staticmethod(lambda: None)

    def client_seen(self, t: float) -> None:
        """As CoilEndpoint.client_seen (the simulator's own /coil/command reader feeds it)."""
        if t > self.client_time:
            self.client_time, self.client_wall = t, time.monotonic()
        self.on_request()

    def apply_pending(self, driver) -> bool:
        return False

    def pending(self) -> bool:
        return False

    def cancel_pending(self, why: str, driver) -> None:
        pass

    def publish_status(self, driver, t: float) -> None:
        pass

    def account(self) -> dict:
        return {}
