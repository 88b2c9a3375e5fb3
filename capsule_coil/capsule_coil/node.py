"""The coil driver as its own ROS 2 lifecycle node: `./capsule coil --driver NAME`.

One driver (found by name in the registry) behind the standard lifecycle services
(`<ns>/driver/change_state`, `get_state`, `get_available_transitions`; namespace `/coil` by
default), so any lifecycle manager drives it, and behind the suite's own names:
`<ns>/command` (ExcitationCommand, in), `<ns>/status` (CoilDriverStatus, out, `status_rate`
Hz of wall time, and at every transition), `<ns>/applied` (CoilApplied, out, RELIABLE
KEEP_ALL: every piece of excitation the driver applied, in order, tiling its time from its
first update) and the contract's `<ns>/transition` service (DriverTransition, kept for existing
clients; it triggers the same lifecycle transitions).

The driver's clock: `time.monotonic()` since the node started, advanced `update_rate` times a
wall second; under `use_sim_time` the model time of `/clock`, advanced at every /clock message
(the simulator with `coil.driver: external` publishes /clock at each chunk's end before it
integrates the chunk, and integrates exactly the pieces that come back).

Lifecycle <-> contract (the contract's own state is what /coil/status reports):

| lifecycle transition | driver (contract)                   | SUCCESS -> / FAILURE ->        |
| configure            | CONFIGURE, or RESET_FAULT after a fault | inactive / unconfigured    |
| activate             | ACTIVATE (output starts from zero)  | active / inactive              |
| deactivate           | DEACTIVATE (amplitude ramps to zero)| inactive / active              |
| cleanup              | CLEANUP                             | unconfigured / inactive        |
| shutdown             | DEACTIVATE if active                | finalized                      |

A contract fault (watchdog, a hardware error) is the lifecycle's error processing: the driver
ramps its output to zero within `coil.fault_ramp_time`; once it is zero the node triggers
deactivate, whose callback returns ERROR, and `on_error` returns SUCCESS: the node is then
`unconfigured` while the driver stays in FAULT with its reason (so /coil/status still says why).
To leave it: configure (= RESET_FAULT: the driver is inactive) and activate, as after any start.
/coil/transition RESET_FAULT does that configure.

Exit: SIGINT or SIGTERM stop the node (the driver is deactivated, a last status is published,
every subscriber has acknowledged every /coil/applied and /coil/status message) with exit code 0
(1 if a subscriber did not within 10 s); a refused parameter exits 2 with one line naming it; a second publisher of
/coil/status or /coil/applied on the domain (another driver node, or a simulator with its coil
in-process) is said at once (CONFLICT) and the node exits 1 a second later.
"""
from __future__ import annotations

import signal
import sys
import time

import rclpy
from capsule_msgs.msg import CoilApplied, CoilDriverStatus, ExcitationCommand
from capsule_msgs.srv import DriverTransition
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock as ClockMsg

from capsule_params import ParameterError, Spec, check_table, declare, overrides as node_overrides

from .commander import CommandAdmission, refuse
from .contract import LIMIT_PARAMETERS, DriverState, Transition, send
from .registry import INSTALL_HINT, driver_specs, drivers, limits_and_settings, make_driver, parameter_table, \
    setting_name
from capsule_graph import exits, qos
from capsule_graph.log import NodeLog, summary
from capsule_graph.handshake import conflict_text, second_publishers, wait_acked, wait_for_recorder

from .ros import command_from_msg, pieces_msg, status_to_msg
from capsule_graph.ros_time import to_seconds
from capsule_graph import topics as T

NODE_NAME = "driver"
NAMESPACE = "/coil"
APPLIED_QOS = qos.LOSSLESS   # every piece the driver applied, to every reader
# the node's own settings (beside coil.* of the registry and `driver`)
NODE_PARAMETERS = {
    "update_rate": Spec(100.0, 1.0, 1e4, "Hz", "driver updates per wall second on the monotonic clock"),
    "status_rate": Spec(50.0, 1.0, 1e4, "Hz", "/coil/status messages per wall second"),
}
OK, FAIL, ERROR = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE, TransitionCallbackReturn.ERROR


LOG = NodeLog(NODE_NAME)
log = LOG.info      # the node's lines go through rclpy: console, /rosout, --log-level


def check_settings(overrides: dict) -> tuple[str, dict]:
    """The driver name and its settings (node's, limits, the driver's own; defaults filled in),
    validated: ParameterError naming the first value refused."""
    overrides = dict(overrides)
    overrides.pop("use_sim_time", None)
    name = overrides.pop("driver", "sim")
    if not isinstance(name, str) or name not in drivers():
        raise ParameterError("driver", name, f"one of {', '.join(drivers())}; {INSTALL_HINT}")
    table = node_table(name)
    mine = {*NODE_PARAMETERS, *(f"coil.{k}" for k in LIMIT_PARAMETERS),
            *(setting_name(name, k) for k in driver_specs(drivers()[name]))}
    for key, v in overrides.items():
        if key in table and key not in mine:
            raise ParameterError(key, v, f"not a setting of the {name} driver")
    values = check_table(table, overrides, what="the coil driver node: driver, "
                                                f"{', '.join(NODE_PARAMETERS)}, coil.<limit>, coil.<driver>.<setting>")
    limits_and_settings(name, values)   # limits consistent with each other (peak >= continuous, ...)
    return name, values


def node_table(name: str) -> dict[str, Spec]:
    """Every parameter the node declares beside `driver`: coil.<limit>, every installed driver's
    numeric settings (so that a parameter file for another driver still loads), the node's own,
    and the text settings of driver `name` (serial_coil's coil.serial_coil.port, ...)."""
    strings = {setting_name(name, k): s for k, s in driver_specs(drivers()[name]).items() if not s.numeric}
    return {**parameter_table(), **NODE_PARAMETERS, **strings}


class CoilDriverNode(LifecycleNode):
    def __init__(self, namespace: str = NAMESPACE) -> None:
        super().__init__(NODE_NAME, namespace=namespace)
        LOG.bind(self)
        self.driver_name, values = check_settings(node_overrides(self))
        limits, settings = limits_and_settings(self.driver_name, values)
        self.driver = make_driver(self.driver_name, limits, settings)
        self._declare(values)
        self.sim_time = bool(self.get_parameter("use_sim_time").value)
        self._t_origin = time.monotonic()
        self._clock_t: float | None = None   # newest /clock [s] under use_sim_time
        self.applied_seq = 0
        self.status_seq = 0
        self._message = ""   # the driver's answer to the last transition
        self.status_pub = self.create_publisher(CoilDriverStatus, "status", qos.LOSSLESS)
        self.applied_pub = self.create_publisher(CoilApplied, "applied", APPLIED_QOS)
        cmd_sub = self.create_subscription(ExcitationCommand, "command", self._on_command, qos.COMMAND)
        self.create_service(DriverTransition, "transition", self._on_transition)
        # one commander (capsule_coil.commander); <ns>/take_over hands the coil to the next one
        self.admission = CommandAdmission(self, cmd_sub, log)
        self.admission.serve(log=log)
        from capsule_graph.liveliness import Heartbeat
        self._alive = Heartbeat.on_timer(self)   # ~/alive: a supervisor finds a frozen driver node by it
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0 / values["status_rate"], self.publish_status, clock=steady)
        if self.sim_time:
            self.create_subscription(ClockMsg, T.CLOCK.name, self._on_clock, qos.CLOCK)
        else:
            self.create_timer(1.0 / values["update_rate"], lambda: self.update(), clock=steady)

    def _declare(self, values: dict) -> None:
        declare(self, {"driver": Spec(self.driver_name, meaning=f"coil driver implementation: {', '.join(drivers())}")})
        declare(self, node_table(self.driver_name), values)

    # --- the driver's clock ----------------------------------------------------------------
    def now(self) -> float | None:
        if self.sim_time:
            return self._clock_t
        return time.monotonic() - self._t_origin

    def _on_clock(self, msg: ClockMsg) -> None:
        t = to_seconds(msg.clock)
        if self._clock_t is None or t > self._clock_t:
            self._clock_t = t
            self.update()

    def update(self) -> None:
        """Advance the driver to now, publish what it applied, and enter error processing
        once a fault has brought the output to zero."""
        t = self.now()
        if t is None or t <= self.driver.t:
            return
        pieces = self.driver.update(t)
        if pieces:
            self.applied_pub.publish(pieces_msg(pieces, self.applied_seq, self.driver_name, self.driver.state))
            self.applied_seq += 1
        if self.driver.state == DriverState.FAULT and self.driver.A == 0.0 and self.lifecycle_state() == "active":
            log(f"fault ({self.driver.fault_reason}): output at zero; lifecycle error processing")
            self.trigger_deactivate()
            self.publish_status()

    def lifecycle_state(self) -> str:
        return self._state_machine.current_state[1]

    # --- inputs ------------------------------------------------------------------------------
    def _on_command(self, msg: ExcitationCommand, info) -> None:
        self.update()   # the command takes effect at the driver's present, not at its last tick
        refusal = self.admission.check(info, msg.seq, time.monotonic())
        if refusal is not None:
            refuse(self.driver, refusal)
        else:
            send(self.driver, command_from_msg(msg))

    def _on_transition(self, req: DriverTransition.Request, resp: DriverTransition.Response):
        self.update()
        trigger = {Transition.CONFIGURE: self.trigger_configure, Transition.ACTIVATE: self.trigger_activate,
                   Transition.DEACTIVATE: self.trigger_deactivate, Transition.CLEANUP: self.trigger_cleanup}
        before = self.lifecycle_state()
        was_fault = self.driver.state == DriverState.FAULT
        self._message = ""
        tr = req.transition
        if tr == Transition.RESET_FAULT:
            if self.driver.state == DriverState.FAULT and before == "unconfigured":
                self.trigger_configure()
            else:   # refused by the driver (still ramping down, or not in fault): it says why
                self._message = self.driver.transition(Transition.RESET_FAULT).message
        elif tr in trigger:
            allowed = {Transition.CONFIGURE: "unconfigured", Transition.ACTIVATE: "inactive",
                       Transition.DEACTIVATE: "active", Transition.CLEANUP: "inactive"}[Transition(tr)]
            if before != allowed:
                self._message = self.driver.transition(Transition(tr)).message \
                    if self.driver.state != DriverState.FAULT else \
                    f"cannot {Transition(tr).name.lower()}: driver in fault ({self.driver.fault_reason})"
            else:
                trigger[Transition(tr)]()
        else:
            self._message = f"unknown transition {tr}"
        resp.success = self.lifecycle_state() != before or (tr == Transition.RESET_FAULT and was_fault and
                                                            self.driver.state == DriverState.INACTIVE)
        resp.message = self._message or f"now {self.driver.state.label}"
        resp.state = int(self.driver.state)
        return resp

    # --- lifecycle callbacks -------------------------------------------------------------------
    def _driver(self, tr: Transition) -> bool:
        r = self.driver.transition(tr)
        self._message = r.message
        log(f"{tr.name.lower()}: {r.message}")
        self.publish_status()
        return r.success

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """CONFIGURE (RESET_FAULT after a fault): SUCCESS -> inactive; FAILURE -> stays unconfigured."""
        tr = Transition.RESET_FAULT if self.driver.state == DriverState.FAULT else Transition.CONFIGURE
        return OK if self._driver(tr) else FAIL

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """ACTIVATE, output from zero: SUCCESS -> active; FAILURE -> stays inactive."""
        return OK if self._driver(Transition.ACTIVATE) else FAIL

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """DEACTIVATE (ramp to zero): SUCCESS -> inactive. A driver in fault: ERROR -> on_error."""
        if self.driver.state == DriverState.FAULT:
            self._message = f"fault: {self.driver.fault_reason}"
            return ERROR
        return OK if self._driver(Transition.DEACTIVATE) else FAIL

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """CLEANUP (release resources): SUCCESS -> unconfigured; FAILURE -> stays inactive."""
        return OK if self._driver(Transition.CLEANUP) else FAIL

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Deactivate if active: SUCCESS -> finalized."""
        if self.driver.state == DriverState.ACTIVE:
            self._driver(Transition.DEACTIVATE)
        return OK

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """A contract fault, output at zero: SUCCESS -> unconfigured, the driver kept in FAULT
        with its reason until configure (= RESET_FAULT)."""
        log(f"error processing: unconfigured; driver {self.driver.state.label} ({self.driver.fault_reason}); "
            "configure and activate to leave it")
        return OK

    # --- outputs ------------------------------------------------------------------------------
    def publish_status(self) -> None:
        m = status_to_msg(self.driver.status(), self.driver.t)
        m.seq = self.status_seq
        self.status_seq += 1
        self.status_pub.publish(m)


def drain(node: CoilDriverNode, timeout: float = 10.0, abort=None) -> bool:
    """Before the node goes: wait until every subscriber has acknowledged every /coil/applied
    and /coil/status message (RELIABLE KEEP_ALL), as the simulator drains its own topics. A
    process that exits with samples in flight loses them: a demo's bag lacked the last 132 of
    250 /coil/applied messages, the tail that no sequence gap shows. False if one did not."""
    late = wait_acked((node.applied_pub, node.status_pub), timeout, abort)
    for topic in late:
        log(f"{topic}: subscribers did not acknowledge everything within {timeout:g} s")
    return not late


def conflict(node: CoilDriverNode) -> str:
    """Another publisher of this node's /coil/status or /coil/applied on the domain (a second
    driver node, or a simulator with its coil in-process): two coils would answer one
    controller and the simulator would integrate both. Says so and returns the CONFLICT text
    ("" when there is none)."""
    found = second_publishers(node, [node.status_pub.topic_name, node.applied_pub.topic_name])
    if not found:
        return ""
    text = conflict_text(*found, "another coil driver serves this domain and the runs would mix; stopping "
                         "(run FAILED). Use another ROS_DOMAIN_ID (./capsule demo picks a free one).")
    LOG.error(text)
    return text


def account(node: CoilDriverNode, exit_code: int, conflict: str = "", drained: bool = False) -> int:
    """The node's closing SUMMARY line (capsule_graph.log.FIELDS); returns `exit_code`."""
    summary(NODE_NAME, exit_code=exit_code, conflict=conflict, applied=node.applied_seq, status=node.status_seq,
            driver_state=node.driver.state.label, drained=drained, **node.admission.account())
    return exit_code


def main(argv: list[str] | None = None) -> int:
    """Run the driver node until SIGINT/SIGTERM (exit 0); exit 2 on a refused parameter; exit 1
    when another publisher of /coil/status or /coil/applied appears (CONFLICT)."""
    args = list(sys.argv if argv is None else argv)
    namespace = NAMESPACE
    if "--namespace" in args:
        i = args.index("--namespace")
        if i + 1 >= len(args):
            print("coil driver node: --namespace needs a value", file=sys.stderr)
            return exits.BAD_INPUT
        namespace = "/" + args[i + 1].strip("/")
        del args[i:i + 2]
    activate = "--activate" in args
    if activate:
        args.remove("--activate")
    recorder = None
    if "--wait-for-recorder" in args:   # NODE: the recorder hears every message from the first
        i = args.index("--wait-for-recorder")
        recorder = args[i + 1]
        del args[i:i + 2]
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # rcl refuses an unreadable params file here
        print(f"coil driver node: cannot start: {exc}", file=sys.stderr)
        return exits.BAD_INPUT
    node = None
    stop = []
    try:
        try:
            node = CoilDriverNode(namespace)
        except (ParameterError, ParameterException) as exc:   # rclpy's: use_sim_time not a bool
            print(f"coil driver node: refused to start: {exc}", file=sys.stderr, flush=True)
            return exits.BAD_INPUT

        def on_signal(signum, frame) -> None:
            stop.append(signum)

        signal.signal(signal.SIGINT, on_signal)
        signal.signal(signal.SIGTERM, on_signal)
        if recorder:
            log(f"waiting for the recorder {recorder}")
            short = wait_for_recorder(node, [node.status_pub, node.applied_pub], recorder, timeout=60.0)
            if short:
                print(f"coil driver node: gave up after 60 s waiting for the recorder {recorder} on "
                      f"{', '.join(short)}", file=sys.stderr, flush=True)
                return exits.FAILED
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        if activate:   # like the simulator's coil.auto_activate
            node.trigger_configure()
            if node.lifecycle_state() == "inactive":   # activate exists only from inactive
                node.trigger_activate()
            if node.lifecycle_state() != "active":   # e.g. serial_coil without coil.serial_coil.port
                print(f"coil driver node: refused to start: --activate: {node._message} (lifecycle "
                      f"{node.lifecycle_state()})", file=sys.stderr, flush=True)
                return exits.BAD_INPUT
        clock = "/clock (use_sim_time)" if node.sim_time else "monotonic"
        log(f"ready: driver {node.driver_name}, namespace {namespace}, clock {clock}; lifecycle "
            f"{node.lifecycle_state()}: configure and activate it ({namespace}/{NODE_NAME}/change_state "
            f"or {namespace}/transition)")
        next_check, conflict_at, clash = 0.0, None, ""
        while not stop:
            executor.spin_once(timeout_sec=0.05)
            now = time.monotonic()
            if conflict_at is None and now >= next_check:
                next_check = now + 0.5
                clash = conflict(node)
                if clash:
                    conflict_at = now   # ends 1 s later: the other publisher sees this one too
            elif conflict_at is not None and now - conflict_at >= 1.0:
                node.trigger_shutdown()
                return account(node, exits.FAILED, clash)
        node.trigger_shutdown()
        node._alive.close()   # stopped: ~/alive leaves now, not a lease that lapses during the drain
        drained = drain(node, abort=lambda: len(stop) > 1)   # a second signal: no more waiting
        log(f"stopped by {signal.Signals(stop[0]).name}: {node.applied_seq} applied messages, "
            f"{node.status_seq} status, driver {node.driver.state.label}; {node.admission.summary()}"
            + ("" if drained else "; NOT every message acknowledged by its subscribers (exit 1)"))
        return account(node, exits.OK if drained else exits.FAILED, drained=drained)
    except (KeyboardInterrupt, ExternalShutdownException):
        return exits.INTERRUPTED
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
        # stopped: a second SIGINT (a launch without a terminal signals its group, then each
        # child itself) must not land in the interpreter's teardown, where SIGINT is fatal again
        # (exit -2; measured: coil_node, 2 of 2 stops with SIGINTs 20 ms apart)
        signal.signal(signal.SIGINT, signal.SIG_IGN)


if __name__ == "__main__":
    sys.exit(main())
