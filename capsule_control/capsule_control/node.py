"""The controller node: /capsule/state_batch (or /capsule/state) and /coil/status in,
/coil/command and /controller/status out (docs/ros-graph.md). The work is done by
logic.FoldCrossingController.

- State input (`state_input`): by default one /capsule/state_batch per 10 ms chunk, of which
  the logic takes the samples at `state_rate` (1 kHz: the samples /capsule/state carries,
  with the same stamps), sample by sample in order. One message per chunk instead of ten
  costs a fraction of the CPU (bench/controller_cpu.py); the logic's input is the same, it
  arrives at the chunk's end instead of spread over it. `state_input: state` follows every
  /capsule/state message (the former way).

- Parameters: params.PARAMETERS, declared with descriptors and ranges. A parameter file
  (`--params FILE`, ROS layout) is validated before rclpy starts: an invalid one is refused
  with the parameter's name and allowed range, and nothing is started.
- Time: the logic runs on the state's stamps (model time), whatever the node's clock. That
  clock follows /clock (use_sim_time true, the default here) unless told otherwise
  (`-p use_sim_time:=false`, a parameter file, `--ros-args -p ...`): rclpy's own parameters
  (capsule_params.NODE_PARAMETERS) are taken like the controller's and handed to rclpy.
  Commands are sent on every change and re-sent every `command_period` of model time, stamped
  with the newest state's time (the simulator's fast mode bounds its lead on these stamps).
- Staleness is judged on the wall clock (sim time stops with the simulator): no state for
  `stale_timeout` -> no more commands (the driver's watchdog takes the coil to zero) and a
  STALE status saying so.
"""
from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
import time
from typing import Any

import rclpy
from builtin_interfaces.msg import Time
from capsule_msgs.msg import CapsuleState, CapsuleStateBatch, CoilDriverStatus, ControllerStatus, ExcitationCommand
from capsule_params import NODE_PARAMETERS, declare, overrides, split_node_parameters
from capsule_params.cli import Parser
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from capsule_coil.ros import command_to_msg
from capsule_graph import exits, qos
from capsule_graph.args import parameters as ros_parameters
from capsule_graph.args import split as split_ros_args
from capsule_graph.log import NodeLog, summary
from capsule_graph.handshake import wait_acked, wait_for_recorder
from capsule_graph.signals import on_signals
from capsule_graph.ros_time import split, to_seconds, to_time
from capsule_graph import topics as T

from .crossing_map import CrossingMap, load_probability_map, staleness
from .feed import DriverStatusGate, command_due  # noqa: F401  (the node's input rules; replay imports them here)
from .logic import ControllerConfig, DriverInfo, FoldCrossingController, Phase
from .params import (NODE_NAME, PARAMETERS, ParameterError, check, read_file, repo_root, resolve, state_stride,
                     state_topic, validate)



LOG = NodeLog(NODE_NAME)
log = LOG.info      # the node's lines go through rclpy: console, /rosout, --log-level


def to_stamp(t: float) -> Time:
    """Model time -> stamp; a negative time (none yet) stamps 0."""
    return to_time(max(t, 0.0))


def driver_info(m: CoilDriverStatus) -> DriverInfo:
    """What the logic takes from a /coil/status message (also used by capsule_control.replay)."""
    return DriverInfo.from_status(m)


def batch_samples(m: CapsuleStateBatch, rate: float) -> list[tuple[float, float, float]]:
    """(t, x_c, v_c) of the batch's samples whose sequence number is a multiple of the stride
    of `rate` (the simulator's rule for /capsule/state), t as a stamp reads (to the
    nanosecond): what the node would have read from those /capsule/state messages. Also used
    by capsule_control.replay. ValueError if 1/rate is not a whole number of samples."""
    if not len(m.t):
        return []
    k = state_stride(rate, m.dt)
    i0 = (-m.first_seq) % k
    out = []
    for t, x, v in zip(m.t[i0::k], m.x_c[i0::k], m.v_c[i0::k]):
        sec, ns = split(t)
        out.append((sec + ns * 1e-9, x, v))
    return out


def build_controller(values: dict[str, Any]) -> FoldCrossingController:
    """The logic with its map; raises ValueError if the map is missing or has no cruise."""
    cmap = CrossingMap.load(resolve(values["crossing_map"]))
    if values.get("probability_map", "none") != "none":
        path = resolve(values["probability_map"])
        cmap = cmap.with_probabilities(load_probability_map(path), str(path))
    ctrl = FoldCrossingController(ControllerConfig(values), cmap)
    ctrl.cruise_command  # noqa: B018 (a property with a check)  choose now: refuse a map without a usable cruise before starting
    return ctrl


WALL_TICK = 0.05     # [s] period of the staleness check (wall clock)


class ControllerNode(Node):
    def __init__(self, values: dict[str, Any], node_params: dict[str, Any] | None = None, context=None) -> None:
        super().__init__(NODE_NAME, context=context,
                         parameter_overrides=[Parameter(k, value=v) for k, v in (node_params or {}).items()])
        if "use_sim_time" not in overrides(self):   # not set by -p, a file or --ros-args
            self.set_parameters([Parameter("use_sim_time", value=True)])
        LOG.bind(self)
        self.values = dict(values)
        declare(self, PARAMETERS, self.values)
        self.add_on_set_parameters_callback(self._on_set)
        self.ctrl = build_controller(self.values)
        c = self.ctrl.cfg
        self.pub_cmd = self.create_publisher(ExcitationCommand, T.COIL_COMMAND.relative, qos.LOSSLESS)
        self.pub_status = self.create_publisher(ControllerStatus, T.CONTROLLER_STATUS.relative, qos.LOSSLESS)
        from capsule_graph.liveliness import Heartbeat
        self._alive = Heartbeat.on_timer(self)   # ~/alive: a supervisor finds a frozen controller by it
        self.sub_state = self.sub_status = None          # subscriptions: listen()
        self._gate = DriverStatusGate(self._apply_driver)
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(WALL_TICK, self._on_wall_timer, clock=self._wall)
        self._tick: float | None = None          # monotonic time of the wall timer's last run
        self._last_state_wall: float | None = None
        self._t_cmd = -math.inf
        self._t_status = -math.inf
        self._wall_status = 0.0
        self._last_sent = None
        self._phase_seen = None
        self._seq_cmd = self._seq_status = 0     # 0, 1, 2, ... per topic: the loss check's counters
        # for the closing SUMMARY: a judge must not take a run whose controller went silent for a good one
        self.stale_at: list[float] = []          # model time of the last state, each time it went STALE
        self.driver_faults: list[list] = []      # [t [s], reason], each time the driver entered fault
        self._driver_label = ""
        self._t_last_cmd: float | None = None
        cr = self.ctrl.cruise_command
        log(f"cruise A = {cr.amplitude:.3f} N at f = {cr.frequency:.1f} Hz"
            + (f", started at drive phase {cr.start_phase:.2f} rad" if cr.start_phase >= 0 else "")
            + f" (map {c.crossing_map})")
        stale = staleness(self.ctrl.map, repo_root())
        if stale:
            log(stale)
        log("controller ready")

    def account(self, exit_code: int) -> int:
        """The node's closing SUMMARY line (capsule_graph.log.FIELDS); returns `exit_code`."""
        s = self.ctrl.status()
        summary(NODE_NAME, exit_code=exit_code, commands=self._seq_cmd, statuses=self._seq_status,
                folds_crossed=s.folds_crossed, phase=s.phase_label, last_command_t=self._t_last_cmd,
                stale_at=self.stale_at, driver_faults=self.driver_faults)
        return exit_code

    def _apply_driver(self, info: DriverInfo) -> None:
        if info.state_label == "fault" and self._driver_label != "fault":
            self.driver_faults.append([self.ctrl.t if math.isfinite(self.ctrl.t) else None,
                                       info.fault_reason or "fault"])
        self._driver_label = info.state_label
        self.ctrl.on_driver_status(info)

    def listen(self) -> None:
        """Subscribe to the inputs. Called once the node may act on them (after the recorder
        is matched, with --wait-for-recorder): a simulator that waits for these
        subscriptions then starts only when the controller takes what it publishes, and no
        driver status is pushed out of the reader's short history in the meantime."""
        if self.values["state_input"] == "state_batch":
            self.sub_state = self.create_subscription(CapsuleStateBatch, T.STATE_BATCH.relative, self._on_batch, qos.LOSSLESS)
        else:
            self.sub_state = self.create_subscription(CapsuleState, T.STATE.relative, self._on_state, qos.LOSSLESS)
        # KEEP_ALL: a status pushed out of a short history while the node is behind (a loaded
        # machine) would be one input the logic never saw, and the commands would depend on load
        self.sub_status = self.create_subscription(CoilDriverStatus, T.COIL_STATUS.relative, self._on_driver, qos.LOSSLESS)

    # --- parameters ----------------------------------------------------------------------
    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        new = dict(self.values)
        try:
            for p in params:
                if p.name in NODE_PARAMETERS:
                    continue
                new[p.name] = check(p.name, p.value)
            new = validate(new)
        except ParameterError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.values = new
        if hasattr(self, "ctrl"):
            self.ctrl.cfg = ControllerConfig(new)
            self.ctrl._cruise = None
        return SetParametersResult(successful=True)

    # --- callbacks -----------------------------------------------------------------------
    def _on_driver(self, m: CoilDriverStatus) -> None:
        self._gate.offer(to_seconds(m.header.stamp), driver_info(m))
        if self.ctrl.phase == Phase.STALE:
            self._gate.flush()

    def _on_state(self, m: CapsuleState) -> None:
        self._last_state_wall = time.monotonic()
        self._take_statuses()
        self._step(to_seconds(m.header.stamp), m.x_c, m.v_c)

    def _on_batch(self, m: CapsuleStateBatch) -> None:
        self._last_state_wall = time.monotonic()
        try:
            samples = batch_samples(m, self.ctrl.cfg.state_rate)
        except ValueError as exc:
            if not getattr(self, "_bad_rate", False):
                log(f"refusing /capsule/state_batch: {exc}")
                self._bad_rate = True
            return
        self._take_statuses()
        for t, x_c, v_c in samples:
            self._step(t, x_c, v_c)

    def _take_statuses(self) -> None:
        """Statuses already delivered but not yet taken by the executor (it serves the state
        subscription first while states queue up): taken now, so the gate sees them."""
        h = self.sub_status.handle
        while True:
            with h:
                r = h.take_message(CoilDriverStatus, False)
            if r is None:
                break
            self._gate.offer(to_seconds(r[0].header.stamp), driver_info(r[0]))

    def _take_states(self) -> bool:
        """States already delivered but not yet taken by the executor (a node starved of CPU
        runs this timer before the state callbacks that queued meanwhile): stepped now, in
        order; True if there were any. Stale means no state received for stale_timeout, not
        none processed: else a loaded machine makes the node stop commanding on a live stream
        (and a replay go stale where the recording did not)."""
        h = self.sub_state.handle
        batch = self.values["state_input"] == "state_batch"
        took = False
        while True:
            with h:
                r = h.take_message(CapsuleStateBatch if batch else CapsuleState, False)
            if r is None:
                return took
            took = True
            (self._on_batch if batch else self._on_state)(r[0])

    def _step(self, t: float, x_c: float, v_c: float) -> None:
        """One state sample through the gate and the logic; the command and status it makes."""
        self._gate.before_state(t)
        cmd = self.ctrl.on_state(t, x_c, v_c)
        c = self.ctrl.cfg
        if command_due(cmd, self._last_sent, t, self._t_cmd, c.command_period):
            self.pub_cmd.publish(command_to_msg(cmd, max(t, 0.0), self._seq_cmd))
            self._seq_cmd += 1
            self._t_last_cmd = max(t, 0.0)
            self._last_sent, self._t_cmd = cmd, t
        # phases passed through within this sample (engaged -> crossing) are published too
        for s in self.ctrl.take_entered()[:-1]:
            if s.phase != self._phase_seen:
                self._publish_status(s)
        if t - self._t_status >= c.status_period - 1e-9 or self.ctrl.phase != self._phase_seen:
            self._publish_status()
            self._t_status = t

    def _on_wall_timer(self) -> None:
        now = time.monotonic()
        late = now - self._tick - WALL_TICK if self._tick is not None else 0.0
        self._tick = now
        if late > WALL_TICK and self._last_state_wall is not None:
            # The node itself did not run for `late` s (short of CPU, stopped, blocked): that is
            # no silence of its input, whose states may still be on their way in. Counted as
            # silence, it made the node go STALE at once on waking, before the states sent
            # meanwhile were delivered (issue 19: a case 5 demo beside a loaded worker, the
            # controller idle 0.29 s, STALE at 0.260 s while the simulator had sent to 0.55 s).
            self._last_state_wall += late
        c = self.ctrl.cfg
        if self._last_state_wall is not None and now - self._last_state_wall > c.stale_timeout:
            if self.ctrl.phase != Phase.STALE and not self._take_states():
                self._gate.flush()
                self.stale_at.append(self.ctrl.t)
                self.ctrl.on_stale(f"no /{state_topic(self.values)} for {c.stale_timeout:g} s (wall): stopped commanding; "
                                   "the driver's watchdog takes the coil to zero")
                self._last_sent = None
                self._publish_status()
                self._wall_status = now
        if (self._last_state_wall is None or self.ctrl.phase == Phase.STALE) and now - self._wall_status >= 0.5:
            self._publish_status()
            self._wall_status = now

    def _publish_status(self, s=None) -> None:
        s = self.ctrl.status() if s is None else s
        m = ControllerStatus()
        m.header.stamp = to_stamp(s.stamp) if math.isfinite(s.stamp) else to_stamp(0.0)
        m.phase, m.phase_label = int(s.phase), s.phase_label
        m.x_c = s.x_c if math.isfinite(s.x_c) else math.nan
        m.v_avg = s.v_avg if math.isfinite(s.v_avg) else math.nan
        m.fold_position = s.fold_position
        m.folds_crossed = s.folds_crossed
        m.commanded_amplitude, m.commanded_frequency = s.commanded_amplitude, s.commanded_frequency
        m.time_in_phase, m.boost_time_used, m.message = s.time_in_phase, s.boost_time_used, s.message
        m.crossing_probability, m.crossing_probability_lower = s.crossing_probability, s.crossing_probability_lower
        m.seq = self._seq_status
        self.pub_status.publish(m)
        self._seq_status += 1
        if s.phase != self._phase_seen:
            self._phase_seen = s.phase
            log(f"phase {s.phase_label} t={s.stamp:.3f} x_c={s.x_c * 1e3:.2f}mm "
                f"folds_crossed={s.folds_crossed} boost={s.boost_time_used:.3f}s: {s.message}")


def print_kicks(ctrl: FoldCrossingController, shown: int = 5) -> None:
    """The kick entries the controller would try, in its order (within its own limits)."""
    order = ctrl.kick_order()
    src = ctrl.map.meta.get("probability_map")
    print(f"{NODE_NAME}: kicks in the order tried ({len(order)} within the limits"
          + (f"; probability map {src}" if src else "; deterministic map") + "):")
    for k, e in enumerate(order[:shown], start=1):
        ph = f"{e.start_phase:.2f} rad" if e.start_phase >= 0 else "kick_phase"
        if e.samples:
            what = (f"P = {e.probability:.2f}, Wilson 95 % [{e.probability_low:.2f}, {e.probability_high:.2f}], "
                    f"N = {e.samples}")
        else:
            what = f"success {e.success:.0%}, first kick {e.first_kick:.0%} (no interval: deterministic map)"
        print(f"  {k}. A = {e.amplitude:.3f} N, f = {e.frequency:.1f} Hz, phase {ph}: {what}")


def parse_args(argv: list[str]) -> tuple[argparse.Namespace, list[str]]:
    ap = Parser(prog="./capsule control", description="the fold-crossing controller node")
    ap.add_argument("--params", metavar="FILE", action="append", default=[],
                    help="controller parameter file (ROS layout; later files win); default config/controller.yaml")
    ap.add_argument("-p", "--param", action="append", default=[], metavar="NAME:=VALUE", help="one parameter")
    ap.add_argument("--check", action="store_true", help="validate the parameters and the map, then exit")
    ap.add_argument("--wait-for-recorder", nargs="?", const="capsule_recorder", default=None, metavar="NODE",
                    help="publish nothing (and take no input) until the recorder node (default capsule_recorder) "
                         "is matched on /coil/command and /controller/status: the bag then holds the first status")
    ap.add_argument("--recorder-timeout", type=float, default=30.0, metavar="S",
                    help="with --wait-for-recorder: give up (exit 1) after S s of wall time")
    own, ros_args = split_ros_args(argv)
    args = ap.parse_args(own)
    # `ros2 run capsule_control controller_node --ros-args -p NAME:=VALUE --params-file FILE`:
    # the same configuration as --params / -p, checked as a whole before anything starts
    files, items = ros_parameters(ros_args)
    args.params += files
    args.param += [f"{name}:={value}" for name, value in items]
    return args, ros_args


def load_values(args: argparse.Namespace) -> dict[str, Any]:
    """The controller's parameters from --params files and -p, validated."""
    return read_values(args)[0]


def read_values(args: argparse.Namespace) -> tuple[dict[str, Any], dict[str, Any]]:
    """(the controller's parameters, validated; rclpy's own, e.g. use_sim_time) from --params
    files (later ones win) and -p. ParameterError or ValueError naming what is wrong."""
    import yaml

    files = args.params or [str(resolve("config/controller.yaml"))]
    merged: dict[str, Any] = {}
    for f in files:
        p = resolve(f) if not f.startswith("/") and not __import__("os").path.exists(f) else f
        merged.update(read_file(p))
    for item in args.param:
        name, sep, text = item.partition(":=")
        if not sep:
            raise ParameterError(item, item, "NAME:=VALUE")
        merged[name] = yaml.safe_load(text)
    own, node_params = split_node_parameters(merged)
    return validate(own), node_params


def checked(args: argparse.Namespace) -> tuple[dict[str, Any], dict[str, Any], FoldCrossingController]:
    """The node's start-up check (read_values, build_controller), as `--check` and a demo run it
    before anything starts: (its parameters, rclpy's own, the logic). A refusal is one line on
    stderr, `capsule_controller: refused to start: ...`, and SystemExit(2), as the option
    parser's own refusals are."""
    try:
        values, node_params = read_values(args)
        return values, node_params, build_controller(values)
    except ValueError as exc:   # ParameterError too
        print(f"{NODE_NAME}: refused to start: {exc}", file=sys.stderr, flush=True)
        raise SystemExit(exits.BAD_INPUT) from None


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args, ros_args = parse_args(argv)
    values, node_params, ctrl = checked(args)
    if args.check:
        cr = ctrl.cruise_command
        print(f"{NODE_NAME}: parameters and map OK; cruise A = {cr.amplitude:.3f} N, f = {cr.frequency:.1f} Hz"
              + (f", start phase {cr.start_phase:.2f} rad" if cr.start_phase >= 0 else ""))
        stale = staleness(ctrl.map, repo_root())
        print(f"{NODE_NAME}: {stale or 'crossing map is current (inputs hash matches)'}")
        print_kicks(ctrl)
        return exits.OK
    # SIGINT / SIGTERM only set a flag; the loop below then stops spinning and shuts down in
    # order. (rclpy's own handler shuts the context down under a running executor, which can
    # make spin() raise from inside a take.)
    rclpy.init(args=["capsule_control", *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    signals: list[int] = []

    def on_signal(signum) -> None:
        signals.append(signum)
        stop.set()
    on_signals(on_signal)   # not in the signal's interruption of the main thread: see capsule_graph.signals
    node = None
    try:
        node = ControllerNode(values, node_params)
        if args.wait_for_recorder:
            # the recorder is matched before the first message (idle status, first command),
            # or that message would never reach it: the bag would start mid-run
            short = wait_for_recorder(node, [node.pub_cmd, node.pub_status], args.wait_for_recorder,
                                      timeout=args.recorder_timeout, stop=stop)
            if stop.is_set():
                return node.account(exits.OK)
            if short:
                print(f"{NODE_NAME}: gave up after {args.recorder_timeout:g} s waiting for the recorder "
                      f"{args.wait_for_recorder} on {', '.join(short)}", file=sys.stderr, flush=True)
                return node.account(exits.FAILED)
            log(f"recorder {args.wait_for_recorder} matched on /coil/command and /controller/status")
        node.listen()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.05)
        executor.shutdown()
        node._alive.close()   # stopped: ~/alive leaves now, not a lease that lapses during the drain
        # Before the node goes, every subscriber has acknowledged every command and status
        # (RELIABLE KEEP_ALL): a process that exits with samples in flight loses them, a tail no
        # sequence gap shows (fast demos' bags lacked 88 of 260 /controller/status, and 535 of
        # 626 /coil/command, when the controller was stopped at stale). A SIGTERM: no more waiting
        # (a supervisor escalating its stop); not a second SIGINT, which launch sends as a rule
        # (its group, then the child itself, ~20 ms apart) and which cut this drain at once.
        late = wait_acked((node.pub_cmd, node.pub_status), 10.0, abort=lambda: signal.SIGTERM in signals)
        for topic in late:
            log(f"{topic}: subscribers did not acknowledge everything (exit 1)")
        return node.account(1 if late else 0)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        # stopped: a second SIGINT (a launch without a terminal signals its group, then each
        # child itself) must not land in the interpreter's teardown, where SIGINT is fatal again
        # (exit -2; measured: controller_node, 2 of 3 stops with SIGINTs 20 ms apart)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    return exits.OK


if __name__ == "__main__":
    sys.exit(main())
