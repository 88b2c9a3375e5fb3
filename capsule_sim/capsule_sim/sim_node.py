"""The simulator node: the model on the ROS graph, the way a Gazebo user expects it (/clock,
real-time factor, pause/step/reset), with the coil behind its driver contract.

Parameters in (sim_config.py: descriptors with ranges, YAML files in config/sim/), messages out
(docs/ros-graph.md), the work done by `SimRunner` (model + driver) and the model's `advance`.

Threads: the executor (main thread) only queues requests (commands, transitions, services);
the simulation thread owns the runner and the driver, integrates a chunk ahead of what it
publishes, and publishes every message of a chunk in model-time order, paced to the wall
clock in real-time mode or as fast as RELIABLE KEEP_ALL back-pressure allows in fast mode.
Pause, step, reset and stop take effect between chunks, so a batch always covers a whole
chunk and every per-sample state lies in a published batch.
"""
from __future__ import annotations

import math
import signal
import sys
import threading
import time
from typing import Any, Callable

import numpy as np
import rclpy
from capsule_msgs.msg import CapsuleState, CapsuleStateBatch, HybridEventArray
from capsule_msgs.srv import ResetSimulation, StepSimulation
from rcl_interfaces.msg import SetParametersResult
from rclpy._rclpy_pybind11 import RCLError
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock
from std_srvs.srv import SetBool

from capsule_coil.contract import Piece, piece_from
from capsule_graph import exits, qos
from capsule_graph.log import NodeLog
from capsule_graph import topics as T
from capsule_graph.handshake import conflict_text, second_publishers, wait_acked, wait_for_recorder
from capsule_graph.ros_time import set_stamp, to_seconds
from capsule_coil.ros import CoilEndpoint, msg_pieces, pieces_msg
from capsule_msgs.msg import CoilApplied, ExcitationCommand
from capsule_params import ParameterError, declare, overrides
from .messages import StateWriter, batch_msg, events_msg
from .pacing import Pacer
from .sim_config import PARAMETERS, SimConfig, build_config, check_value
from .sim_runner import Chunk, SimRunner

NODE_NAME = "capsule_sim"


LOG = NodeLog(NODE_NAME)
log = LOG.info      # the node's lines go through rclpy: console, /rosout, --log-level


class _Request:
    """A service request handed to the simulation thread. The service callback (a coroutine)
    awaits it: the executor resumes the callback at each wake-up until the simulation thread
    has finished it (`finish` wakes the executor) or `timeout` s of wall time have passed, and
    meanwhile serves every other callback. A blocking wait would stall the executor's one
    thread: /coil/command, /coil/applied (coil.driver external: a /sim/step would then wait for
    pieces that nobody takes) and parameter services would go unanswered."""

    def __init__(self, kind: str, **args: Any) -> None:
        self.kind, self.args = kind, args
        self.done = threading.Event()
        self.ok, self.message, self.model_time = False, "", 0.0
        self.timeout = 30.0
        self.wake: Callable[[], None] = lambda: None
        # takes the request back from the simulation thread's queue; False once it took it
        self.withdraw: Callable[[_Request], bool] = lambda r: True
        self._lock = threading.Lock()

    def finish(self, ok: bool, message: str, model_time: float) -> None:
        """The answer; the first one given stands (a request given up as busy, or answered at
        the simulator's stop, is not answered again)."""
        with self._lock:
            if self.done.is_set():
                return
            self.ok, self.message, self.model_time = ok, message, model_time
            self.done.set()
        self.wake()

    def __await__(self):
        deadline = time.monotonic() + self.timeout
        while not self.done.is_set():
            # busy only if the simulation thread has not taken it: one it took, it answers
            # (and is made to answer at its stop, SimNode._close_requests), never half-done
            if time.monotonic() > deadline and self.withdraw(self):
                self.finish(False, "simulator busy: request not handled in time", self.model_time)
                break
            yield
        return self


def declare_parameters(node: Node) -> SimConfig:
    """Validate the overrides (params files, -p) against the table, then declare every
    parameter with its descriptor and range. ParameterError if anything is refused."""
    values = overrides(node)
    values.pop("use_sim_time", None)
    config = build_config(values)
    declare(node, PARAMETERS, config.values)
    return config


class _NoEndpoint:
    """coil.driver external: the driver node serves /coil/*; the simulator serves nothing of it."""

    client_time = client_wall = -math.inf
    on_request: Callable[[], None] = staticmethod(lambda: None)

    def apply_pending(self, driver) -> bool:
        return False

    def pending(self) -> bool:
        return False

    def cancel_pending(self, why: str, driver) -> None:
        pass

    def publish_status(self, driver, t: float) -> None:
        pass


class SimNode(Node):
    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        LOG.bind(self)
        self.config = declare_parameters(self)
        c = self.config
        self.dt = c["sample_period"]
        self.runner = SimRunner(c)
        self.runner.warm_up()
        self.state_pub = self.create_publisher(CapsuleState, "capsule/state", qos.LOSSLESS)
        self.batch_pub = self.create_publisher(CapsuleStateBatch, "capsule/state_batch", qos.LOSSLESS)
        self.events_pub = self.create_publisher(HybridEventArray, "capsule/events", qos.LOSSLESS)
        self.clock_pub = self.create_publisher(Clock, "/clock", qos.CLOCK)
        self.writer = StateWriter()
        self.external = c.external
        self._pieces: list[Piece] = []   # external: received from /coil/applied, not yet integrated
        self._starved = False            # external: integrating with zero force (no pieces in time)
        self.applied_seq = 0
        if self.external:
            self.coil = _NoEndpoint()
            self._applied_sub = self.create_subscription(CoilApplied, "/coil/applied", self._on_applied, qos.LOSSLESS)
            # only to see how far a commanding client has got (fast_max_lead), as CoilEndpoint does
            self._command_sub = self.create_subscription(ExcitationCommand, "/coil/command",
                                                         self._on_command_seen, qos.COMMAND)
        else:
            self.coil = CoilEndpoint(self)
            self._command_sub = self.coil.sub
            self.applied_pub = self.create_publisher(CoilApplied, "/coil/applied", qos.LOSSLESS)
        # the sim/* services wait for the simulation thread: coroutines (see _Request) in a group
        # of their own, so that one request at a time is handed over and the subscriptions are
        # served meanwhile (a /sim/step with an external coil waits for the driver's /coil/applied)
        services = MutuallyExclusiveCallbackGroup()
        self.create_service(SetBool, "sim/pause", self._on_pause, callback_group=services)
        self.create_service(StepSimulation, "sim/step", self._on_step, callback_group=services)
        self.create_service(ResetSimulation, "sim/reset", self._on_reset, callback_group=services)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.pacer = Pacer(c["real_time_factor"])  # real-time mode: the schedule and its lateness
        self.fast = c["fast"]
        self.paused = c["start_paused"]
        self.stop_requested = threading.Event()
        self.drain = True
        self._wake = threading.Condition()
        self._requests: list[_Request] = []   # queued for the simulation thread
        self._taken: list[_Request] = []      # taken by it, being handled
        self._closed = False                  # the simulation thread has ended
        self._in_flight = 0                   # sim/* calls not yet answered (executor thread only)
        self.coil.on_request = self._notify
        self.counts = {"state": 0, "batch": 0, "events": 0, "clock": 0, "late": 0, "blocked": 0, "dropped": 0,
                       "zero_force": 0}
        self.timing = {k: 0.0 for k in ("integrate", "build_batch", "publish_batch", "wait_client")}
        self.t_start = time.perf_counter()
        self._next_status = 0.0
        self._ahead: Chunk | None = None  # integrated, not yet published
        self.exit_code = 0
        self.stuck: set[str] = set()   # topics whose subscriber stopped acknowledging
        self.max_stall = 0.0           # longest wall time one publish stayed blocked [s]
        self._next_conflict_check = 0.0
        self._conflict_stop_at: float | None = None

    # --- requests from the executor thread ---------------------------------------------------
    def _notify(self) -> None:
        with self._wake:
            self._wake.notify_all()

    def _submit(self, req: _Request, timeout: float = 30.0) -> _Request:
        """Hand `req` to the simulation thread; the caller awaits the returned request. After
        the simulation thread has stopped, answered at once (refused)."""
        req.timeout = timeout
        executor = self.executor
        req.wake = executor.wake if executor is not None else req.wake
        req.withdraw = self._withdraw
        with self._wake:
            closed = self._closed
            if not closed:
                self._requests.append(req)
                self._wake.notify_all()
        if closed:
            self._refuse_stopped(req)
        return req

    async def _ask(self, req: _Request, timeout: float = 30.0) -> _Request:
        """Submit and await; counted while unanswered (the response is sent right after)."""
        self._in_flight += 1
        try:
            return await self._submit(req, timeout)
        finally:
            self._in_flight -= 1

    def unanswered(self) -> int:
        """Service calls whose coroutine has not returned its response yet."""
        return self._in_flight

    def _withdraw(self, req: _Request) -> bool:
        with self._wake:
            if req in self._requests:
                self._requests.remove(req)
                return True
            return False

    def _close_requests(self) -> None:
        """The simulation thread ends: every request still queued, or taken and not answered
        (an error mid-request), is answered as refused, so that no client waits for a reply
        that never comes; main() spins until those replies are sent."""
        with self._wake:
            self._closed = True
            reqs, self._requests = self._requests + self._taken, []
        for r in reqs:
            self._refuse_stopped(r)

    def _refuse_stopped(self, req: _Request) -> None:
        req.finish(False, f"simulator stopped at t = {self.runner.t:.6f} s", self.runner.t)

    async def _on_pause(self, req: SetBool.Request, resp: SetBool.Response):
        r = await self._ask(_Request("pause", pause=bool(req.data)))
        resp.success, resp.message = r.ok, r.message
        return resp

    async def _on_step(self, req: StepSimulation.Request, resp: StepSimulation.Response):
        if not (math.isfinite(req.duration) and 0.0 < req.duration <= 3600.0):
            resp.success, resp.message = False, f"duration = {req.duration!r}: allowed (0, 3600] s"
            resp.model_time = self.runner.t
            return resp
        r = await self._ask(_Request("step", duration=float(req.duration)), timeout=600.0)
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
        r = await self._ask(_Request("reset", use_state=req.use_state, x_c=req.x_c, v_c=req.v_c,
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
                self.pacer.set_rtf(rtf)
        return SetParametersResult(successful=True)

    def request_stop(self, drain: bool = True) -> None:
        self.drain = self.drain and drain
        self.stop_requested.set()
        self._notify()

    # --- simulation thread -----------------------------------------------------------------
    def run(self) -> None:
        try:
            if not self._wait_for_subscribers():
                return
            if self.external and not self._wait_for_driver():
                return
            self._hold_for_commanders()
            mode = "fast" if self.fast else f"real-time x{self.pacer.rtf:g}"
            log(f"running ({mode}, {len(self.config.folds)} fold(s), coil driver {'external (/coil/applied)' if self.external else self.runner.driver.name}, "
                f"state {self.config['state_rate']:g} Hz, batch every {self.config.chunk * 1e3:g} ms)")
            self._loop()
        except Exception as exc:  # the node must not hang with a dead simulation thread
            log(f"simulation stopped by an error: {exc!r}")
            self.exit_code = 1
            raise
        finally:
            self._close_requests()
            self._finish()

    def _hold_for_commanders(self) -> None:
        """Fast mode: a commanding client matched on /coil/command before the start has seen
        model time 0 at most, so the lead limit holds from t = 0 (for fast_lead_timeout, as for
        any client) rather than from its first command. Without this the simulator ran free
        until a command arrived: on a loaded machine a probe's first command acted from 0.4 s of
        model time (0.25 s at most since), and in the failures seen after a whole 1 s run
        (test_rl_coil_swapped_..., test_batched_samples_...: no command applied, no events)."""
        if self.fast and self._command_sub.get_publisher_count() > 0:
            with self._wake:
                if self.coil.client_time < self.runner.t:
                    self.coil.client_time, self.coil.client_wall = self.runner.t, time.monotonic()

    def _wait_for_driver(self) -> bool:
        """coil.driver external: until a driver node publishes /coil/applied and hears /clock (else
        the first chunks would be zero force for nothing); bounded by subscriber_timeout."""
        timeout = self.config["subscriber_timeout"]
        log("coil external: waiting for a driver node on /coil/applied and /clock")
        start = time.monotonic()
        while not self.stop_requested.is_set():
            # matched on our side, both ways (the graph showing the driver's publisher is not
            # enough: pieces published before its writer matched our reader never arrive, and the
            # first chunks starved a live driver on a loaded machine, 0-0.35 s at zero force)
            if self._applied_sub.get_publisher_count() and self.clock_pub.get_subscription_count():
                time.sleep(0.2)   # let the driver's side of discovery match us too
                return True
            if timeout and time.monotonic() - start > timeout:
                log(f"gave up after {timeout:g} s waiting for a coil driver node")
                self.exit_code = exits.FAILED
                return False
            time.sleep(0.01)
        return False

    def _lossless_subscribers(self, pub) -> int:
        """Matched subscribers that count for required_subscribers: the RELIABLE ones. An
        observer (the live view, BEST_EFFORT) is matched too but must not stand in for the
        controller or the recorder; one seen in the graph and not yet matched makes this count
        low, so the wait errs on the side of waiting."""
        observers = sum(1 for i in self.get_subscriptions_info_by_topic(pub.topic_name)
                        if i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT)
        return pub.get_subscription_count() - observers

    def _wait_for_subscribers(self) -> bool:
        rec = self.config["wait_for_recorder"]
        if rec:
            pubs = [self.state_pub, self.batch_pub, self.events_pub, self.clock_pub,
                # coil.driver external: /coil/status and /coil/applied are the driver node's
                *([] if self.external else [self.coil.status_pub, self.applied_pub])]
            log(f"waiting for the recorder {rec} on every published topic")
            timeout = self.config["subscriber_timeout"] or 1e9
            short = wait_for_recorder(self, pubs, rec, timeout=timeout, stop=self.stop_requested)
            if self.stop_requested.is_set():
                return False
            if short:
                log(f"gave up after {timeout:g} s waiting for the recorder {rec} on {', '.join(short)}")
                self.exit_code = exits.FAILED
                return False
        n = self.config["required_subscribers"]
        if n <= 0:
            return True
        by_topic = {T.STATE.relative: self.state_pub, T.STATE_BATCH.relative: self.batch_pub,
                    T.EVENTS.relative: self.events_pub, T.COIL_STATUS.relative: getattr(self.coil, "status_pub", None),
                    T.CLOCK.relative: self.clock_pub}
        pubs = [p for p in (by_topic[t.lstrip("/")] for t in self.config["required_topics"]) if p is not None]
        timeout = self.config["subscriber_timeout"]
        log(f"waiting for {n} subscriber(s) on " + ", ".join(p.topic_name for p in pubs))
        start = time.monotonic()
        while not self.stop_requested.is_set():
            if self._conflict():
                return False
            short = [p.topic_name for p in pubs if self._lossless_subscribers(p) < n]
            # a commander the graph shows but our /coil/command reader has not matched yet would
            # lose its first commands (published before the match): wait for it too
            if self._command_sub.get_publisher_count() < self.count_publishers("/coil/command"):
                short.append(f"{self._command_sub.topic_name} (a commanding client not matched yet)")
            if not short:
                time.sleep(0.2)  # let the subscribers' side of discovery match us too
                return True
            if timeout and time.monotonic() - start > timeout:
                log(f"gave up after {timeout:g} s waiting for subscribers on {', '.join(short)}")
                self.exit_code = exits.FAILED
                return False
            time.sleep(0.01)
        return False

    def _loop(self) -> None:
        duration = self.config["duration"]
        while True:
            self._handle_requests()
            if self.stop_requested.is_set():
                self._play_ahead()  # computed, so published: a run never ends mid-chunk
                return
            if self._at_duration(self.runner.t) and self._ahead is None:
                log(f"duration {duration:g} s of model time reached")
                return
            if self.paused and self._ahead is None:
                self.pacer.restart()
                with self._wake:
                    if not self._requests and not self.stop_requested.is_set() and not self.coil.pending():
                        self._wake.wait(0.1)
                continue
            chunk = self._ahead if self._ahead is not None else self._compute()
            self._ahead = None

            def compute_ahead() -> None:   # called by _play below, for this chunk
                if not self.paused and not self.stop_requested.is_set() and not self._request_pending() \
                        and not self._at_duration(chunk.t1):  # noqa: B023
                    self._ahead = self._compute()

            self._play(chunk, compute_ahead)

    def _at_duration(self, t: float) -> bool:
        """Model time t is at the run's `duration` (0: none)."""
        duration = self.config["duration"]
        return bool(duration) and t >= duration - 1e-12

    def _play_ahead(self) -> None:
        if self._ahead is not None:
            chunk, self._ahead = self._ahead, None
            self._play(chunk, None)

    def _request_pending(self) -> bool:
        with self._wake:
            return any(r.kind in ("reset", "pause", "step") for r in self._requests)

    def _wait_for_clients(self) -> None:
        """Fast mode: a controller on sim time stamps its commands with the model time it has
        seen; do not integrate further than fast_max_lead beyond that, or the controller acts
        on a stale state and its watchdog sees silence it never made. A client whose stamps
        stop advancing is waited for at most fast_lead_timeout (wall), then left behind."""
        lead, patience = self.config["fast_max_lead"], self.config["fast_lead_timeout"]
        if not self.fast or lead <= 0.0:
            return
        # the client cannot have seen more than the chunk before the one being published
        lead += 2 * self.config.chunk
        c = self.coil
        t0 = time.perf_counter()
        with self._wake:
            while (self.runner.t - c.client_time > lead and time.monotonic() - c.client_wall < patience
                   and not self.stop_requested.is_set() and not self._requests):
                self._wake.wait(0.01)
        self.timing["wait_client"] += time.perf_counter() - t0

    # --- coil.driver external ------------------------------------------------------------------
    def _on_command_seen(self, msg: ExcitationCommand) -> None:
        t = to_seconds(msg.header.stamp)
        with self._wake:
            if t > self.coil.client_time:
                self.coil.client_time, self.coil.client_wall = t, time.monotonic()
                self._wake.notify_all()   # _wait_for_clients resumes now, not at its next 10 ms poll

    def _on_applied(self, msg: CoilApplied) -> None:
        with self._wake:
            self._pieces.extend(msg_pieces(msg))
            self._wake.notify_all()

    def _external_pieces(self, t1: float) -> list[Piece]:
        """The driver node's pieces from now to t1. Its clock is our /clock, so /clock = t1 goes
        out first and the driver answers with what it applied up to t1. Late pieces are waited
        for (nothing is invented) up to the driver's watchdog horizon of wall time; then the
        chunk is integrated with zero force, said once in the log and counted. Pieces for
        times already integrated are dropped; a gap before the driver's first piece is zero force."""
        t = self.runner.t
        clk = Clock()
        set_stamp(clk.clock, t1)
        self.clock_pub.publish(clk)
        self.counts["clock"] += 1
        horizon = self.config["coil.watchdog_timeout"] or 0.5
        deadline = time.monotonic() + horizon
        eps = 1e-9 * self.config.chunk
        out: list[Piece] = []
        f = self.runner.driver.limits.frequency_min
        with self._wake:
            while True:
                while self._pieces and t < t1 - eps:
                    p = self._pieces.pop(0)
                    if p.t1 <= t + eps:
                        continue
                    if p.t0 > t + eps:   # the driver's time starts later: no force before it
                        out.append(Piece(t, p.t0, 0.0, p.frequency0, 0.0, p.frequency0, self.runner.state.phase))
                    elif p.t0 < t - eps:
                        p = piece_from(p, t)
                    out.append(p)
                    t = p.t1
                if t >= t1 - eps or self.stop_requested.is_set():
                    break
                if time.monotonic() > deadline:
                    if not out:
                        out.append(Piece(t, t1, 0.0, f, 0.0, f, self.runner.state.phase))
                    break
                self._wake.wait(0.005)
        if out and all(p.amplitude0 == p.amplitude1 == 0.0 for p in out) and t < t1 - eps:
            self.counts["zero_force"] += 1
            if not self._starved:
                log(f"coil external: no /coil/applied up to t = {t1:.6f} s within {horizon:g} s (the driver's "
                    "watchdog horizon): integrating with zero force until pieces come back")
            self._starved = True
        elif self._starved and t >= t1 - eps:
            log(f"coil external: pieces from the driver again at t = {t1:.6f} s")
            self._starved = False
        return out

    def _compute(self, limit: float = 0.0, wait: bool = True) -> Chunk:
        if wait:
            self._wait_for_clients()
        self.coil.apply_pending(self.runner.driver)
        duration = self.config["duration"]
        if duration and (not limit or duration < limit):
            limit = duration
        t0 = time.perf_counter()
        if self.external:
            t1 = self.runner.next_boundary(limit)
            chunk = self.runner.step(t1, self._external_pieces(t1) if t1 > self.runner.t else [])
        else:
            chunk = self.runner.step(self.runner.next_boundary(limit))
        self.timing["integrate"] += time.perf_counter() - t0
        return chunk

    def _conflict(self) -> bool:
        """Another publisher of the simulator's own topics on this domain: two runs mix (each
        controller would command both coils, each recorder record both capsules). Checked
        every 0.5 s of wall time; said once; the run ends as failed 1 s later (not at once, so
        that the other simulator sees the conflict too before this one's publishers vanish)."""
        now = time.monotonic()
        if self._conflict_stop_at is not None:
            if now >= self._conflict_stop_at:
                self.request_stop(drain=True)
                return True
            return False
        if not self.config["exclusive"] or now < self._next_conflict_check:
            return False
        self._next_conflict_check = now + 0.5
        found = second_publishers(self, [p.topic_name for p in (self.state_pub, self.batch_pub, self.events_pub)])
        if found:
            LOG.error(conflict_text(*found, "another simulator runs on this domain and the runs would mix; "
                              "stopping (run FAILED). Use another ROS_DOMAIN_ID (./capsule demo picks a free one)."))
            self.exit_code = 1
            self._conflict_stop_at = now + 1.0
            return False
        return False

    def _handle_requests(self) -> None:
        self._conflict()
        if self.coil.apply_pending(self.runner.driver):
            self._publish_status()
        with self._wake:
            reqs, self._requests = self._requests, []
            self._taken = reqs
        for r in reqs:
            if r.kind == "pause":
                self._play_ahead()
                self.paused = r.args["pause"]
                r.finish(True, f"{'paused' if self.paused else 'running'} at t = {self.runner.t:.6f} s", self.runner.t)
            elif r.kind == "step":
                if not self.paused:
                    r.finish(False, "step needs a paused simulator (call sim/pause true first)", self.runner.t)
                    continue
                target = self.runner.t + r.args["duration"]
                while self.runner.t < target - 1e-12 and not self.stop_requested.is_set() \
                        and not self._at_duration(self.runner.t):
                    self._play(self._compute(limit=target, wait=False), None, paced=False)
                if self.runner.t < target - 1e-12:   # the run's duration or a stop came first
                    why = "the run's duration" if self._at_duration(self.runner.t) else "a stop"
                    r.finish(False, f"stopped at t = {self.runner.t:.6f} s before the step's end "
                                    f"{target:.6f} s ({why})", self.runner.t)
                else:
                    r.finish(True, f"stepped to t = {self.runner.t:.6f} s", self.runner.t)
            elif r.kind == "reset":
                self._reset(r)
        with self._wake:
            self._taken = []
        if self.runner.t >= self._next_status:
            self._publish_status()

    def _reset(self, r: _Request) -> None:
        if self.external:
            r.finish(False, "coil.driver external: the driver node's clock cannot go back to 0; "
                            "restart the driver node and the simulator instead", self.runner.t)
            return
        self._ahead = None  # integrated but never published: dropping it leaves no trace
        a = r.args
        model = None
        if a["fold"]:
            try:
                model = build_config({**{k: v for k, v in self.config.values.items() if PARAMETERS[k].default != v},
                                      "fold": a["fold"], "folds": []}).model
            except ParameterError as exc:
                r.finish(False, str(exc), self.runner.t)
                return
        try:
            if a["use_state"]:
                self.runner.reset(a["x_c"], a["v_c"], a["x_r"], a["v_r"], model=model)
            else:
                self.runner.reset(0.0, 0.0, 0.0, 0.0, model=model)
        except ValueError as exc:
            r.finish(False, str(exc), self.runner.t)
            return
        self.pacer.restart()
        self._next_status = 0.0
        self.coil.cancel_pending("simulator reset: driver replaced", self.runner.driver)
        r.finish(True, f"reset to t = 0 (fold: {a['fold'] or 'unchanged'})", 0.0)

    def _publish_status(self) -> None:
        self.coil.publish_status(self.runner.driver, self.runner.t)
        self._next_status = self.runner.t + 1.0 / self.config["status_rate"] - 1e-12

    # --- publishing one chunk --------------------------------------------------------------------
    def _play(self, chunk: Chunk, midway: Callable[[], None] | None, paced: bool | None = None) -> None:
        """Publish the chunk's messages in model-time order; call `midway` halfway through
        (the next chunk is integrated there, away from the batch at the chunk's end).
        Lossless topics nobody subscribes to are not built (no one could receive them)."""
        seg = chunk.seg
        c = self.config
        paced = (not self.fast) if paced is None else paced
        seq = seg.seq
        se, ce = c.state_every, c.clock_every
        want_state = bool(se) and self.state_pub.get_subscription_count() > 0
        none = np.zeros(len(seq), dtype=bool)
        m_state = (seq % se == 0) if want_state else none
        # external coil: /clock goes out at each chunk's end before the chunk (_external_pieces)
        m_clock = (seq % ce == 0) if not self.external else none
        idx_a = np.flatnonzero(m_state | m_clock)   # samples that publish something, in order
        is_state = m_state[idx_a].tolist()
        is_clock = m_clock[idx_a].tolist()
        idx = idx_a.tolist()
        times = seg.t[idx_a].tolist()
        seqs = seq[idx_a].tolist()
        if want_state:
            self.writer.load(seg, idx_a)
        mid = len(idx) // 2
        clk = Clock()
        for n in range(len(idx)):
            t = times[n]
            if paced:
                self._pace(t)
            if is_state[n]:
                self._publish(self.state_pub, self.writer.fill(n, seqs[n] // se))
                self.counts["state"] += 1
            if is_clock[n]:
                set_stamp(clk.clock, t)
                self.clock_pub.publish(clk)
                self.counts["clock"] += 1
            if midway is not None and n == mid:
                midway()
                midway = None
        if paced:
            self._pace(chunk.t1)
        if midway is not None:
            midway()
        t0 = time.perf_counter()
        if self.batch_pub.get_subscription_count():
            msg = batch_msg(chunk, self.dt)
            t1 = time.perf_counter()
            self._publish(self.batch_pub, msg)
            self.timing["publish_batch"] += time.perf_counter() - t1
            self.timing["build_batch"] += t1 - t0
            self.counts["batch"] += 1
        if self.events_pub.get_subscription_count():
            self._publish(self.events_pub, events_msg(chunk))
            self.counts["events"] += len(seg.events)
        if not self.external and chunk.pieces:   # what the in-process driver applied, as a driver node says it
            self._publish(self.applied_pub, pieces_msg(chunk.pieces, self.applied_seq, self.runner.driver.name,
                                                       self.runner.driver.state))
            self.applied_seq += 1
        if chunk.t1 >= self._next_status:
            self.coil.publish_status(self.runner.driver, chunk.t1)
            self._next_status = chunk.t1 + 1.0 / c["status_rate"] - 1e-12

    def _publish(self, pub, msg) -> None:
        """Publish on a RELIABLE KEEP_ALL topic. When a subscriber is behind and the history is
        full for Fast DDS's max_blocking_time, rcl reports an error and the sample was not
        taken: that is back-pressure, so wait and offer it again (a second Ctrl-C gives up)."""
        topic = pub.topic_name
        if topic in self.stuck:
            return  # a subscriber stopped acknowledging: no longer published (said so once)
        t_block = None
        while True:
            try:
                pub.publish(msg)
                if t_block is not None:
                    self.max_stall = max(self.max_stall, time.monotonic() - t_block)
                return
            except RCLError:
                self.counts["blocked"] += 1
                now = time.monotonic()
                if t_block is None:
                    t_block = now
                if self.stop_requested.is_set() and not self.drain:
                    self.counts["dropped"] += 1
                    return
                if now - t_block > self.config["publish_timeout"]:
                    self._give_up(pub, now - t_block)
                    return

    def _give_up(self, pub, stalled: float) -> None:
        """A lossless subscriber has not acknowledged for publish_timeout (dead, stuck): stop
        publishing that topic rather than freeze the model; a required topic fails the run."""
        topic = pub.topic_name
        self.stuck.add(topic)
        self.max_stall = max(self.max_stall, stalled)
        self.counts["dropped"] += 1
        subs = ", ".join(f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in
                         self.get_subscriptions_info_by_topic(topic)) or "none left"
        required = (topic.lstrip("/") in [t.lstrip("/") for t in self.config["required_topics"]]
                    and self.config["required_subscribers"] > 0) \
            or bool(self.config["wait_for_recorder"] and self.config["wait_for_recorder"] in subs)
        log(f"{topic}: publish blocked {stalled:.2f} s (publish_timeout {self.config['publish_timeout']:g} s): "
            f"a subscriber is not acknowledging (dead or stuck; subscribers: {subs}); stopped publishing {topic}"
            + ("; it is a required topic: ending the run as FAILED" if required else ""))
        if required:
            self.exit_code = 1
            self.request_stop(drain=True)

    def _pace(self, t: float) -> None:
        if self.pacer.pace(t):
            self.counts["late"] += 1

    def _finish(self) -> None:
        c = self.counts
        if self.drain:
            timeout = self.config["drain_timeout"]
            own_coil = [] if self.external else [self.applied_pub, self.coil.status_pub]   # in-process driver's
            pubs = [p for p in (self.state_pub, self.batch_pub, self.events_pub, *own_coil)
                    if p.topic_name not in self.stuck]
            for topic in wait_acked(pubs, timeout):
                log(f"{topic}: subscribers did not acknowledge everything within {timeout:g} s")
        log(f"stopped at t = {self.runner.t:.6f} s model time: {c['state']} state, {c['batch']} batches, "
            f"{c['events']} events, {c['clock']} clock; real-time schedule restarted {c['late']} time(s); "
            f"publish blocked {c['blocked']} time(s), longest stall {self.max_stall:.3f} s, dropped {c['dropped']} "
            f"(only on a forced stop or a subscriber given up)"
            + (f"; coil external: {c['zero_force']} chunk(s) at zero force (no pieces in time)" if self.external else ""))
        lateness = self.pacer.summary()
        if lateness:
            log(f"real-time schedule: {lateness}")
        wall = time.perf_counter() - self.t_start
        log(f"since start-up {wall:.3f} s wall: " + ", ".join(f"{k} {v:.3f} s" for k, v in self.timing.items()))


def main(argv: list[str] | None = None) -> int:
    """Run the node until SIGINT/SIGTERM or `duration`; exit 2 on a refused parameter."""
    args = sys.argv if argv is None else argv
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # rcl refuses an unreadable params file here
        print(f"{NODE_NAME}: cannot start: {exc}", file=sys.stderr)
        return 2
    node = None
    try:
        try:
            node = SimNode()
        except ParameterError as exc:
            print(f"{NODE_NAME}: refused to start: {exc}", file=sys.stderr, flush=True)
            return 2
        sim_thread = threading.Thread(target=node.run, name="simulation", daemon=True)

        def on_signal(signum, frame) -> None:
            # first signal: finish the chunk, let lossless subscribers catch up, exit;
            # second: finish the chunk and exit without waiting.
            node.request_stop(drain=not node.stop_requested.is_set())

        signal.signal(signal.SIGINT, on_signal)
        signal.signal(signal.SIGTERM, on_signal)
        # One executor thread, in every mode. A MultiThreadedExecutor(2) competed for the GIL
        # with the simulation thread (real time at the fold, case 2, fixed cruise: the schedule
        # fell > 100 ms behind 51-77 times in 12 s, against 0 with one thread), and it delivered
        # /coil/applied late: measured, coil.driver external, no fold, fast, 5 s of model time,
        # a probe's receive stamp to the simulator's callback p50 39 ms, p90 186 ms, max 387 ms
        # (the driver's answer to /clock itself: p50 0.6 ms), so chunks starved of pieces and a
        # fast run took 7.4 s; with this one thread: p50 0.2 ms, max 1.0 ms, 0.18 s.
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        sim_thread.start()
        while sim_thread.is_alive():
            executor.spin_once(timeout_sec=0.05)
        sim_thread.join()
        # replies still to be sent (a step that reached the duration, requests refused at the
        # stop): the executor resumes their coroutines, which send them
        end = time.monotonic() + 1.0
        while node.unanswered() and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        return node.exit_code
    except (KeyboardInterrupt, ExternalShutdownException):
        return 130
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == "__main__":
    sys.exit(main())
