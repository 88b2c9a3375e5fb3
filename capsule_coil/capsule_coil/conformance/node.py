"""`./capsule coil-check --node [NAMESPACE]`: the conformance checks (checks.py) against a
running driver node (capsule_coil.node, `./capsule coil --driver NAME`) over ROS.

The same check functions run unchanged; only the harness differs. A proxy stands for the
driver: `command()` publishes an ExcitationCommand on `<ns>/command` and learns from the
node's `<ns>/status` counters whether it was accepted; transitions go through the contract's
`<ns>/transition` service (DriverTransition, incl. RESET_FAULT); what was applied is read from
`<ns>/applied` (CoilApplied pieces, RELIABLE KEEP_ALL); the limits are the node's own
parameters (`<ns>/driver/get_parameters`: coil.<limit>, driver, the driver's settings).

Time is the node's clock (the pieces' t0/t1, the status stamps), never ours: a check that
waits 0.5 s of driver time waits until the node's pieces have reached it. The peak-budget check
needs boost_window + boost_time (12 s) of it, so a run on the monotonic clock takes about
20-25 s of wall time; start the node with shorter windows (`-p coil.boost_window:=4.0
-p coil.boost_time:=0.8`) and the suite judges against those. Assumes no other client
commands the node meanwhile (it counts the node's accepted/refused counters). In node mode the
`status` check is the node's status rate: the median period between status stamps within
10 % of `status_rate` (50 Hz), no sequence gap.
"""
from __future__ import annotations

import math
import statistics
import threading
import time
from typing import Any

import rclpy
from capsule_msgs.msg import CoilApplied, CoilDriverStatus, ExcitationCommand
from capsule_msgs.srv import DriverTransition
from rcl_interfaces.srv import GetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from .harness import FAULTS_SEEN, RESEND, Harness, Row
from ..contract import LIMIT_PARAMETERS, CoilLimits, CommandResult, DriverState, DriverStatus, Transition, \
    TransitionResult
from ..node import APPLIED_QOS
from ..ros import msg_pieces
from ..registry import driver_class, setting_name
from capsule_graph import qos
from capsule_graph.ros_time import to_seconds, to_time

POLL = 0.002   # [s] wall: how often the harness looks at what arrived


class NodeError(RuntimeError):
    """The node is not there or does not answer."""


class NodeDriver:
    """Stands for the driver inside a driver node (see the module docstring)."""

    def __init__(self, namespace: str, timeout: float = 10.0) -> None:
        self.ns = "/" + namespace.strip("/")
        self.timeout = timeout
        self.node = Node("coil_check", namespace=self.ns)
        self._lock = threading.Lock()
        self.pieces: list = []
        self.statuses: list[CoilDriverStatus] = []
        self.sent = 0
        self._base: int | None = None   # accepted + refused before our first command
        self.pub = self.node.create_publisher(ExcitationCommand, "command", qos.CONTROL)
        self.node.create_subscription(CoilDriverStatus, "status", self._on_status, qos.CONTROL)
        self.node.create_subscription(CoilApplied, "applied", self._on_applied, APPLIED_QOS)
        self.cli = self.node.create_client(DriverTransition, "transition")
        self.params = self.node.create_client(GetParameters, "driver/get_parameters")
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self._spin = threading.Thread(target=self._spin_loop, daemon=True)
        self._stop = False
        self._spin.start()

    def _spin_loop(self) -> None:
        while not self._stop and rclpy.ok():
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        self._stop = True
        self._spin.join(2.0)
        self.executor.shutdown()
        self.node.destroy_node()

    def _on_status(self, m: CoilDriverStatus) -> None:
        with self._lock:
            self.statuses.append(m)

    def _on_applied(self, m: CoilApplied) -> None:
        with self._lock:
            self.pieces.extend(msg_pieces(m))

    # --- connecting ------------------------------------------------------------------------
    def connect(self) -> tuple[CoilLimits, str, dict[str, Any]]:
        """Wait for the node; its limits, driver name and driver settings."""
        end = time.monotonic() + self.timeout
        while not (self.statuses and self.cli.service_is_ready() and self.params.service_is_ready()):
            if time.monotonic() > end:
                raise NodeError(f"no coil driver node at {self.ns} (status, transition and driver/get_parameters "
                                f"not all there after {self.timeout:g} s)")
            time.sleep(0.05)
        name = self._get(["driver"])[0].string_value
        cls = driver_class(name)
        names = [f"coil.{k}" for k in LIMIT_PARAMETERS]
        values = self._get(names)
        limits = CoilLimits(**{k: v.double_value for k, v in zip(LIMIT_PARAMETERS, values)})
        own_num, own_text = list(getattr(cls, "PARAMETERS", {})), list(getattr(cls, "STRING_PARAMETERS", {}))
        settings: dict[str, Any] = {}
        if own_num or own_text:
            got = self._get([setting_name(name, k) for k in own_num + own_text])
            settings = {k: v.double_value for k, v in zip(own_num, got)}
            settings.update({k: v.string_value for k, v in zip(own_text, got[len(own_num):])})
        local = cls(limits, **settings)   # for its declared response_time and tolerance (opens nothing)
        self.response_time = float(getattr(local, "response_time", 0.0))
        self.amplitude_tolerance = float(getattr(local, "amplitude_tolerance", 0.0))
        self.limits = limits
        with self._lock:
            s = self.statuses[-1]
            self._base = s.commands_accepted + s.commands_refused
        return limits, name, settings

    def _get(self, names: list[str]) -> list:
        fut = self.params.call_async(GetParameters.Request(names=names))
        self._wait(fut.done, f"{self.ns}/driver/get_parameters")
        values = fut.result().values
        if len(values) != len(names):
            raise NodeError(f"{self.ns}/driver/get_parameters: {len(values)} values for {len(names)} names")
        return values

    def _wait(self, pred, what: str, timeout: float | None = None) -> None:
        end = time.monotonic() + (self.timeout if timeout is None else timeout)
        while not pred():
            if time.monotonic() > end:
                raise NodeError(f"{what}: no answer from the driver node")
            time.sleep(POLL)

    # --- the driver's face -----------------------------------------------------------------
    def _newest(self) -> CoilDriverStatus:
        with self._lock:
            return self.statuses[-1]

    def status(self) -> DriverStatus:
        m = self._newest()
        return DriverStatus(
            state=DriverState(m.state), driver=m.driver, applied_amplitude=m.applied_amplitude,
            applied_frequency=m.applied_frequency, target_amplitude=m.target_amplitude,
            target_frequency=m.target_frequency, command_age=m.command_age,
            continuous_amplitude_limit=m.continuous_amplitude_limit, peak_amplitude_limit=m.peak_amplitude_limit,
            boost_budget=m.boost_budget, frequency_min=m.frequency_min, frequency_max=m.frequency_max,
            commands_accepted=m.commands_accepted, commands_refused=m.commands_refused,
            last_refusal=m.last_refusal, fault_reason=m.fault_reason)

    @property
    def state(self) -> DriverState:
        return DriverState(self._newest().state)

    @property
    def fault_reason(self) -> str:
        return self._newest().fault_reason

    @property
    def t(self) -> float:
        """The node's present as we know it: the end of the newest piece or status stamp."""
        with self._lock:
            t = self.pieces[-1].t1 if self.pieces else -math.inf
            if self.statuses:
                t = max(t, to_seconds(self.statuses[-1].header.stamp))
        return t

    def _processed(self) -> int:
        m = self._newest()
        return m.commands_accepted + m.commands_refused - (self._base or 0)

    def sync(self) -> None:
        """Wait until the node's status counts every command we published."""
        self._wait(lambda: self._processed() >= self.sent, "command counters")

    def publish(self, amplitude: float, frequency: float, ramp_time: float, start_phase: float = -1.0,
                burst_time: float = 0.0) -> None:
        m = ExcitationCommand()
        m.header.stamp = to_time(max(0.0, self.t))
        m.seq = self.sent
        m.amplitude, m.frequency, m.ramp_time = float(amplitude), float(frequency), float(ramp_time)
        m.start_phase, m.burst_time = float(start_phase), float(burst_time)
        self.pub.publish(m)
        self.sent += 1

    def command(self, *cmd: float) -> CommandResult:
        self.sync()
        before = self._newest().commands_accepted
        self.publish(*cmd)
        self.sync()
        m = self._newest()
        ok = m.commands_accepted > before
        return CommandResult(ok, "" if ok else m.last_refusal)

    @property
    def t_command(self) -> float | None:
        self.sync()
        m = self._newest()
        return to_seconds(m.header.stamp) - m.command_age if m.command_age >= 0 else None

    def transition(self, tr: Transition) -> TransitionResult:
        fut = self.cli.call_async(DriverTransition.Request(transition=int(tr)))
        self._wait(fut.done, f"{self.ns}/transition")
        r = fut.result()
        # the status published at the transition: wait for one at least as new as the answer
        n = len(self.statuses)
        self._wait(lambda: len(self.statuses) > n, "status after a transition", timeout=2.0)
        return TransitionResult(r.success, r.message, DriverState(r.state))

    def harness(self, limits: CoilLimits) -> "NodeHarness":
        return NodeHarness(self, limits)


class NodeHarness(Harness):
    """Harness over ROS: advances by waiting for the node's clock (its pieces)."""

    d: NodeDriver

    def __init__(self, driver: NodeDriver, limits: CoilLimits) -> None:
        super().__init__(driver, limits)   # type: ignore[arg-type]
        with driver._lock:
            self._seen = len(driver.pieces)
            self._status0 = len(driver.statuses)
            t_now = driver.pieces[-1].t1 if driver.pieces else -math.inf
        self._from = t_now

    def send(self, *cmd: float, hold: bool = True):
        self.cmd = cmd if hold else None
        res = self.d.command(*cmd)
        self._last_send = self.t
        return res

    def _take(self) -> None:
        with self.d._lock:
            new = self.d.pieces[self._seen:]
            self._seen = len(self.d.pieces)
        if self.recording:
            self.pieces.extend(new)

    def advance(self, duration: float) -> None:
        end = self.t + duration
        wall_end = time.monotonic() + 3 * duration + self.d.timeout
        while True:
            self._take()
            if self.pieces and self.pieces[-1].t1 >= end - 1e-9 or not self.recording and self.t >= end - 1e-9:
                break
            if time.monotonic() > wall_end:
                raise NodeError(f"the driver node's clock did not reach {end:.3f} s")
            if self.cmd is not None and self.t - self._last_send >= RESEND - 1e-9:
                self.d.publish(*self.cmd)
                self._last_send = self.t
            if self.d.state == DriverState.FAULT and self.d.fault_reason not in FAULTS_SEEN:
                FAULTS_SEEN.append(self.d.fault_reason)
            time.sleep(POLL)

    def t_command(self) -> float:
        t = self.d.t_command
        return self._last_send if t is None else t

    def status_row(self) -> Row:
        with self.d._lock:
            ss = self.d.statuses[self._status0:]
        stamps = [to_seconds(m.header.stamp) for m in ss]
        periods = [b - a for a, b in zip(stamps, stamps[1:]) if b > a]
        seqs = [m.seq for m in ss]
        gaps = sum(1 for a, b in zip(seqs, seqs[1:]) if b != a + 1)
        med = statistics.median(periods) if periods else math.inf
        return Row("status", f"median period {med * 1e3:.1f} ms over {len(ss)} messages ({1 / med:.1f} Hz), "
                   f"{gaps} seq gaps", "<= 22 ms (>= 50 Hz -10 %), 0 gaps", med <= 0.022 and gaps == 0)


def run_node_checks(namespace: str, timeout: float = 10.0) -> tuple[list[Row], str, dict[str, Any]]:
    """Every check against the driver node at namespace; (rows, driver name, its settings)."""
    from .checks import run_with
    own_context = not rclpy.ok()
    if own_context:
        rclpy.init()
    proxy = NodeDriver(namespace, timeout)
    try:
        limits, name, settings = proxy.connect()
        Harness.finish(proxy.harness(limits))   # from wherever it is to unconfigured
        return run_with(lambda: proxy, limits), name, settings
    finally:
        proxy.close()
        if own_context:
            rclpy.try_shutdown()
