"""The simulator node: the model on the ROS graph, the way a Gazebo user expects it (/clock,
real-time factor, pause/step/reset), with the coil behind its driver contract.

Parameters in (sim_config.py: descriptors with ranges, YAML files in config/sim/), messages out
(docs/ros-graph.md); the run itself is `loop.SimLoop` (ROS-free: chunks, pacing, requests,
fast-mode lead, external pieces, statistics), to which this node is the `Port`: it wires
publishers, subscriptions and services, waits for the run's subscribers before it starts, and
publishes with the back-pressure of RELIABLE KEEP_ALL topics.

Threads: the executor (main thread) only queues (commands, transitions, services, pieces); the
simulation thread runs the loop, which owns the runner and the driver.
"""
from __future__ import annotations

import math
import sys
import threading
import time

import rclpy
from capsule_msgs.msg import CapsuleState, CapsuleStateBatch, CoilApplied, ExcitationCommand, HybridEventArray
from capsule_msgs.srv import ResetSimulation, StepSimulation
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock
from std_srvs.srv import SetBool

from capsule_coil.ros import CoilEndpoint, NoEndpoint, msg_pieces, pieces_msg
from capsule_graph import exits, qos
from capsule_graph import topics as T
from capsule_graph.handshake import conflict_text, second_publishers, wait_acked
from capsule_graph.log import NodeLog
from capsule_graph.ros_time import set_stamp, to_seconds
from capsule_graph.signals import on_signals
from capsule_params import ParameterError, declare, overrides

from . import gate
from .loop import SimLoop, SimRequest
from .messages import StateWriter, batch_msg, events_msg
from .publish import is_required, publish
from .sim_config import PARAMETERS, SimConfig, build_config, check_value
from .sim_runner import Chunk

NODE_NAME = "capsule_sim"
LOG = NodeLog(NODE_NAME)
log = LOG.info      # the node's lines go through rclpy: console, /rosout, --log-level


def declare_parameters(node: Node) -> SimConfig:
    """Validate the overrides (params files, -p) against the table, then declare every
    parameter with its descriptor and range. ParameterError if anything is refused."""
    values = overrides(node)
    values.pop("use_sim_time", None)
    config = build_config(values)
    declare(node, PARAMETERS, config.values)
    return config


class SimNode(Node):
    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        LOG.bind(self)
        self.config = c = declare_parameters(self)
        self.loop = SimLoop(c, self, log=log)
        self.loop.runner.warm_up()
        self.state_pub = self.create_publisher(CapsuleState, T.STATE.relative, qos.LOSSLESS)
        self.batch_pub = self.create_publisher(CapsuleStateBatch, T.STATE_BATCH.relative, qos.LOSSLESS)
        self.events_pub = self.create_publisher(HybridEventArray, T.EVENTS.relative, qos.LOSSLESS)
        self.clock_pub = self.create_publisher(Clock, T.CLOCK.name, qos.CLOCK)
        self.writer = StateWriter()
        self._clock_msg = Clock()
        self.external = c.external
        self.applied_seq = 0
        if self.external:
            self.coil = NoEndpoint()
            self._applied_sub = self.create_subscription(CoilApplied, T.COIL_APPLIED.name, self._on_applied,
                                                         qos.LOSSLESS)
            # only to see how far a commanding client has got (fast_max_lead), as CoilEndpoint does
            self._command_sub = self.create_subscription(
                ExcitationCommand, T.COIL_COMMAND.name, lambda m: self.coil.client_seen(to_seconds(m.header.stamp)),
                qos.COMMAND)
        else:
            self.coil = CoilEndpoint(self)
            self._command_sub = self.coil.sub
            self.applied_pub = self.create_publisher(CoilApplied, T.COIL_APPLIED.name, qos.LOSSLESS)
        self.coil.on_request = self.loop.notify
        gate.follow_progress(self)
        # the sim/* services wait for the simulation thread: coroutines (capsule_graph.request) in
        # a group of their own, so that one request at a time is handed over and the subscriptions
        # are served meanwhile (a /sim/step with an external coil waits for the driver's pieces)
        services = MutuallyExclusiveCallbackGroup()
        self.create_service(SetBool, "sim/pause", self._on_pause, callback_group=services)
        self.create_service(StepSimulation, "sim/step", self._on_step, callback_group=services)
        self.create_service(ResetSimulation, "sim/reset", self._on_reset, callback_group=services)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.stuck: set[str] = set()   # topics whose subscriber stopped acknowledging
        self._next_conflict_check, self._conflict = 0.0, ""     # the CONFLICT text, once said
        self._conflict_stop_at: float | None = None

    # --- services and callbacks (executor thread) --------------------------------------------
    async def _ask(self, req: SimRequest, timeout: float = 30.0) -> SimRequest:
        executor = self.executor
        return await self.loop.ask(req, timeout, executor.wake if executor is not None else None)

    async def _on_pause(self, req: SetBool.Request, resp: SetBool.Response):
        r = await self._ask(SimRequest("pause", pause=bool(req.data)))
        resp.success, resp.message = r.ok, r.message
        return resp

    async def _on_step(self, req: StepSimulation.Request, resp: StepSimulation.Response):
        if not (math.isfinite(req.duration) and 0.0 < req.duration <= 3600.0):
            resp.success, resp.message = False, f"duration = {req.duration!r}: allowed (0, 3600] s"
            resp.model_time = self.loop.runner.t
            return resp
        r = await self._ask(SimRequest("step", duration=float(req.duration)), timeout=600.0)
        resp.success, resp.message, resp.model_time = r.ok, r.message, r.model_time
        return resp

    async def _on_reset(self, req: ResetSimulation.Request, resp: ResetSimulation.Response):
        if req.use_state:  # the same ranges as the start-up parameters x_c0, v_c0, x_r0, v_r0
            try:
                for name in ("x_c", "v_c", "x_r", "v_r"):
                    check_value(f"{name}0", getattr(req, name))
            except ParameterError as exc:
                resp.success, resp.message = False, f"reset refused: {name} = {getattr(req, name)!r}: " \
                    f"allowed {exc.allowed} (as the start-up parameter {name}0)"
                return resp
        r = await self._ask(SimRequest("reset", use_state=req.use_state, x_c=req.x_c, v_c=req.v_c,
                                       x_r=req.x_r, v_r=req.v_r, fold=req.fold))
        resp.success, resp.message = r.ok, r.message
        return resp

    def _on_set_parameters(self, params) -> SetParametersResult:
        for p in params:
            if p.name == "real_time_factor":
                try:
                    rtf = check_value(p.name, p.value)
                except ParameterError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
                self.loop.pacer.set_rtf(rtf)
        return SetParametersResult(successful=True)

    def _on_applied(self, msg: CoilApplied) -> None:
        self.loop.add_pieces(msg_pieces(msg))

    # --- the Port of the loop (simulation thread) ------------------------------------------
    def ready(self) -> bool:
        return gate.ready(self)

    def wants_state(self) -> bool:
        return self.state_pub.get_subscription_count() > 0

    def start_chunk(self, chunk: Chunk, idx) -> None:
        self.writer.load(chunk.seg, idx)

    def state(self, n: int, seq: int) -> None:
        publish(self, self.state_pub, self.writer.fill(n, seq))

    def clock(self, t: float) -> None:
        set_stamp(self._clock_msg.clock, t)
        self.clock_pub.publish(self._clock_msg)

    def end_chunk(self, chunk: Chunk) -> tuple[int, int]:
        timing, batches, events = self.loop.timing, 0, 0
        t0 = time.perf_counter()
        if self.batch_pub.get_subscription_count():
            msg = batch_msg(chunk, self.config["sample_period"])
            t1 = time.perf_counter()
            publish(self, self.batch_pub, msg)
            timing["publish_batch"] += time.perf_counter() - t1
            timing["build_batch"] += t1 - t0
            batches = 1
        if self.events_pub.get_subscription_count():
            publish(self, self.events_pub, events_msg(chunk))
            events = len(chunk.seg.events)
        if not self.external and chunk.pieces:   # what the in-process driver applied, as a driver node says it
            driver = self.loop.runner.driver
            publish(self, self.applied_pub, pieces_msg(chunk.pieces, self.applied_seq, driver.name, driver.state))
            self.applied_seq += 1
        return batches, events

    def status(self, driver, t: float) -> None:
        self.coil.publish_status(driver, t)

    def apply_pending(self, driver) -> bool:
        return self.coil.apply_pending(driver)

    def pending(self) -> bool:
        return self.coil.pending()

    def cancel_pending(self, why: str, driver) -> None:
        self.coil.cancel_pending(why, driver)

    def client(self) -> tuple[float, float]:
        return self.coil.client_time, self.coil.client_wall

    def conflict(self) -> bool:
        """Another publisher of our topics on this domain (two runs would mix, each controller commanding both coils):
        checked every 0.5 s of wall time, said once; the run fails 1 s later, so the other simulator sees it too."""
        now = time.monotonic()
        if self._conflict_stop_at is not None:
            return now >= self._conflict_stop_at
        if not self.config["exclusive"] or now < self._next_conflict_check:
            return False
        self._next_conflict_check = now + 0.5
        found = second_publishers(self, [p.topic_name for p in (self.state_pub, self.batch_pub, self.events_pub)])
        if found:
            self._conflict = conflict_text(*found, "another simulator runs on this domain and the runs would mix; "
                                           "stopping (run FAILED). Use another ROS_DOMAIN_ID (a demo picks one).")
            LOG.error(self._conflict)
            self.loop.fail()
            self._conflict_stop_at = now + 1.0
        return False

    def account(self) -> dict:   # the SUMMARY fields of the graph side: conflict, the in-process coil's
        return {"conflict": self._conflict, "applied": self.applied_seq, **self.coil.account()}   # external: applied 0

    def finish(self, drain: bool) -> None:
        if not self.external:
            log(f"coil: {self.coil.admission.summary()}")   # one commander (capsule_coil.commander)
        if not drain:
            return
        timeout = self.config["drain_timeout"]
        own_coil = [] if self.external else [self.applied_pub, self.coil.status_pub]   # in-process driver's
        pubs = [p for p in (self.state_pub, self.batch_pub, self.events_pub, *own_coil) if p.topic_name not in self.stuck]
        # a second SIGINT/SIGTERM (drain off) ends the wait: how a supervisor stops a simulator
        # whose subscriber it found frozen and killed
        for topic in wait_acked(pubs, timeout, abort=lambda: not self.loop.drain):
            subs = ", ".join(f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in
                             self.get_subscriptions_info_by_topic(topic))
            # a required subscriber that did not get the whole run: never exit 0 (issue 23: a frozen
            # controller, its KEEP_ALL history not full, ran the whole run and exited 0)
            required = is_required(self.config, topic, subs)
            why = "drain cut short by a second signal" if not self.loop.drain else f"within {timeout:g} s"
            log(f"{topic}: subscribers did not acknowledge everything ({why}; subscribers: {subs or 'none left'})"
                + ("; a required topic: the run FAILED" if required else ""))
            if required:
                self.loop.fail()


def main(argv: list[str] | None = None) -> int:
    """Run the node until SIGINT/SIGTERM or `duration`; exit 2 on a refused parameter."""
    args = sys.argv if argv is None else argv
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # rcl refuses an unreadable params file here
        print(f"{NODE_NAME}: cannot start: {exc}", file=sys.stderr)
        return exits.BAD_INPUT
    node = None
    try:
        try:
            node = SimNode()
        except (ParameterError, ParameterException) as exc:   # rclpy's: use_sim_time not a bool
            print(f"{NODE_NAME}: refused to start: {exc}", file=sys.stderr, flush=True)
            return exits.BAD_INPUT
        loop = node.loop
        sim_thread = threading.Thread(target=loop.run, name="simulation", daemon=True)

        def on_signal(signum) -> None:
            # first signal: finish the chunk, let lossless subscribers catch up, exit;
            # second: finish the chunk and exit without waiting.
            loop.request_stop(drain=not loop.stop_requested.is_set())

        # SIGINT, SIGTERM: not in the signal's interruption of the main thread (request_stop
        # takes locks; a burst of signals deadlocked in them): see capsule_graph.signals
        on_signals(on_signal)
        # One executor thread, in every mode: a MultiThreadedExecutor(2) competed for the GIL
        # with the simulation thread (the real-time schedule fell > 100 ms behind 51-77 times in
        # 12 s, against 0 with one thread) and delivered /coil/applied late (p50 39 ms, max
        # 387 ms from a probe's receive stamp to our callback; one thread: p50 0.2 ms, max 1 ms).
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        sim_thread.start()
        while sim_thread.is_alive():
            executor.spin_once(timeout_sec=0.05)
        sim_thread.join()
        # replies still to be sent (a step that reached the duration, requests refused at the stop): their coroutines
        end = time.monotonic() + 1.0
        while loop.unanswered() and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        return loop.exit_code
    except (KeyboardInterrupt, ExternalShutdownException):
        return exits.INTERRUPTED
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == "__main__":
    sys.exit(main())
