"""The recorder: rclpy raw subscriptions drained by a tight take loop into a BagWriter.

rclpy's executor costs about a quarter of a millisecond per callback here; taking serialized
messages directly from the subscriptions in a wait-set loop is an order of magnitude cheaper,
so this loop, not an executor, does the work. Subscriptions are RELIABLE + KEEP_ALL (unless
every publisher is best effort) so that back-pressure, not loss, is what a slow disk causes.

Bring-up contract: once a subscription exists for every requested topic the recorder prints
`READY` on stdout; producers then wait for their publishers' subscription count before
publishing (see capsule_graph.handshake).
"""
from __future__ import annotations

import faulthandler
import importlib
import os
import platform
import re
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import rclpy
from rclpy.callback_groups import CallbackGroup
from rclpy.exceptions import ParameterException
from rclpy.executors import SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy


from . import rosbag2_format as fmt
from capsule_graph import exits, qos
from capsule_graph.log import logger, summary
from capsule_graph.handshake import conflict_text, node_path, second_publishers
from capsule_graph.liveliness import Heartbeat
from capsule_graph.topics import SUITE_TOPICS, UNIQUE_TOPICS
from capsule_params import repo_root
from .writer import BagWriter, WriteFailed


# The suite's topics (capsule_graph.topics): requested by name, they are subscribed at once,
# before any publisher exists, which is what bring-up needs. "Every topic the suite publishes":
# SUITE_TOPICS; each capsule_msgs type carries a sequence number from 0 (the loss check), /clock
# is rosgraph_msgs (none). ROS's own /rosout and /parameter_events are not the suite's (add them
# by name or with -a); the nodes' parameters are stored as the capsule_parameters record
# (--node-params). A UNIQUE_TOPICS topic with a second publisher is a CONFLICT.


def message_class(type_name: str):
    """`pkg/msg/Type` -> the generated Python class (no rosidl_runtime_py in the wheels)."""
    pkg, ns, typ = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{ns}"), typ)


def realtime_scheduling(priority: int) -> str | None:
    """Best effort: SCHED_FIFO at `priority` for this process (threads created afterwards,
    such as the middleware's, inherit it). Returns why not, or None. Under CPU load from other
    processes, ordinary scheduling delays wake-ups by milliseconds; SCHED_FIFO does not (the
    kernel's RT throttling still leaves other tasks their share)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
        return None
    except (OSError, AttributeError, ValueError) as e:
        return str(e)


def software_version() -> dict[str, str]:
    out = {"python": platform.python_version(), "host": platform.node()}
    try:
        out["git"] = subprocess.run(
            ["git", "-C", str(repo_root()), "describe", "--always", "--dirty", "--tags"],
            capture_output=True, text=True, timeout=5).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        out["git"] = "unknown"
    from importlib.metadata import PackageNotFoundError, version
    for pkg in ("rclpy", "mcap", "capsule_bag"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            pass
    return out


class _TakenByTheLoop(CallbackGroup):
    """The recorder's subscriptions: no executor may take from them (the take loop does), so
    an executor can still serve the node's parameter services (`ros2 param get`)."""

    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        pass


@dataclass
class _Sub:
    topic: str
    type_name: str
    cls: type
    sub: object
    registered: bool = False


class Recorder:
    """Subscribe to topics and write everything they carry into `writer`.

    Args:
        node: the recorder's node (no executor spins it).
        writer: where messages go.
        topics: topic -> type (`pkg/msg/Type`) or None to learn the type from the graph.
        all_topics: also record every topic that appears (like `ros2 bag record -a`).
        exclude: regex of topics not to record with all_topics.
    """

    def __init__(self, node, writer: BagWriter, topics: dict[str, str | None], *,
                 all_topics: bool = False, exclude: str | None = None,
                 include_hidden: bool = False, out=sys.stdout) -> None:
        self.node = node
        self.writer = writer
        self.wanted = dict(topics)
        self.all_topics = all_topics
        self.exclude = re.compile(exclude) if exclude else None
        self.include_hidden = include_hidden
        self.subs: dict[str, _Sub] = {}
        self.out = out
        self.ready = False
        self.stop = False
        self.stop_now = False   # SIGTERM or a second SIGINT: no final fetch of parameters
        self.received = 0
        self.first_take = self.last_take = 0.0     # monotonic times of the first/last take
        self._ws = None
        self._failed: set[str] = set()
        self.param_base: dict[str, str] = {}      # parameter files, stored with fetched ones
        self.conflicts: dict[str, str] = {}       # topic -> what was said (UNIQUE_TOPICS)
        # --linger (see record_main): seconds to record on after the first SIGINT, while the
        # recorded topics have publishers other than `own_nodes`; None: not asked to stop yet
        self.linger = 0.0
        self.linger_since: float | None = None
        self._linger_said = False
        self.own_nodes: set[str] = {node.get_name()}
        self._loop_group = _TakenByTheLoop()

    # -- subscriptions ----------------------------------------------------------------------
    def _subscribe(self, topic: str, type_name: str) -> None:
        try:
            cls = message_class(type_name)
        except (ImportError, AttributeError, ValueError) as e:
            if topic not in self._failed:
                self._failed.add(topic)
                self.node.get_logger().error(f"cannot record {topic}: type {type_name} not importable ({e})")
            return
        offers = [i.qos_profile for i in self.node.get_publishers_info_by_topic(topic)]
        sub = self.node.create_subscription(cls, topic, lambda _m: None, qos.adapted(offers),
                                            raw=True, callback_group=self._loop_group)
        self.subs[topic] = _Sub(topic, type_name, cls, sub)
        self._ws = None
        q = sub.qos_profile
        self.node.get_logger().debug(f"subscribed to {topic} ({type_name}): {q.reliability.name} "
                                     f"{q.durability.name} {q.history.name}, {len(offers)} publisher(s) then")

    def poll_graph(self) -> None:
        """Subscribe to requested (and, with all_topics, any new) topics whose type is known."""
        graph = None
        for topic, typ in self.wanted.items():
            if topic in self.subs:
                continue
            if typ is None:
                if graph is None:
                    graph = dict(self.node.get_topic_names_and_types())
                types = graph.get(topic)
                if not types:
                    continue
                typ = types[0]
            self._subscribe(topic, typ)
        if self.all_topics:
            if graph is None:
                graph = dict(self.node.get_topic_names_and_types())
            for topic, types in graph.items():
                if topic in self.subs or topic in self._failed or not types:
                    continue
                if not self.include_hidden and any(p.startswith("_") for p in topic.split("/")):
                    continue
                if self.exclude and self.exclude.search(topic):
                    continue
                self._subscribe(topic, types[0])
        self.check_conflicts()
        if not self.ready and all(t in self.subs for t in self.wanted):
            self.ready = True
            print(f"READY {' '.join(sorted(self.subs))} -> {self.writer.path}",
                  file=self.out, flush=True)

    def check_conflicts(self) -> None:
        """A recorded UNIQUE_TOPICS topic with more than one publisher: said at once (once per
        topic); the recording goes on (the evidence) but the run is invalid (exit 1)."""
        for topic in UNIQUE_TOPICS:
            if topic not in self.subs or topic in self.conflicts:
                continue
            found = second_publishers(self.node, [topic])
            if found:
                msg = "record: " + conflict_text(topic, found[1], "two runs mix on this domain; this "
                                                 "recording is not a valid run")
                self.conflicts[topic] = msg
                print(msg, file=self.out, flush=True)      # with READY: a status line, at once

    def producers_left(self) -> list[str]:
        """The other nodes that still publish a recorded topic (`/ns/name`), from the graph."""
        return sorted({node_path(i.node_namespace, i.node_name) for t in self.subs
                       for i in self.node.get_publishers_info_by_topic(t)
                       if i.node_name not in self.own_nodes})

    def lingered_enough(self, now: float) -> bool:
        """After a first SIGINT with --linger: the producers have left the graph, or the linger
        time is up (a SIGKILLed producer stays on the graph for its DDS lease, 20 s here)."""
        assert self.linger_since is not None
        left = self.producers_left()
        if left and not self._linger_said:
            self._linger_said = True
            self.node.get_logger().info(f"SIGINT: recording on while {', '.join(left)} publish (at "
                                        f"most {self.linger:g} s; SIGINT again to stop now)")
        if not left:
            self.node.get_logger().info(f"every producer gone {now - self.linger_since:.2f} s after "
                                        "SIGINT: closing the bag")
            return True
        if now - self.linger_since >= self.linger:
            self.node.get_logger().warning(f"--linger {self.linger:g} s up with {', '.join(left)} still "
                                           "publishing: closing the bag")
            return True
        return False

    def _register(self, s: _Sub) -> None:
        """Declare the topic in the bag at its first message: by then the publishers are
        matched, so their offered QoS and type hash are known (rosbag2 records both)."""
        pubs = self.node.get_publishers_info_by_topic(s.topic)
        qos = [fmt.qos_dict(p.qos_profile) for p in pubs]
        hashes = [str(p.topic_type_hash) for p in pubs]
        if not hashes:
            hashes = [str(i.topic_type_hash)
                      for i in self.node.get_subscriptions_info_by_topic(s.topic)]
        self.writer.add_topic(s.topic, s.type_name, qos,
                              next((h for h in hashes if h != "INVALID"), ""))
        s.registered = True
        # a signal for whoever waits on the bag having begun a topic (tests: a late recorder)
        self.node.get_logger().debug(f"first message on {s.topic}: recorded from now on ({len(pubs)} publisher(s))")

    # -- the loop ---------------------------------------------------------------------------
    def _waitset(self):
        if self._ws is None:
            self._ws = (_rclpy.WaitSet(len(self.subs), 0, 0, 0, 0, 0, self.node.context.handle),
                        list(self.subs.values()))
        return self._ws

    DRAIN_LIMIT = 100_000
    heartbeat: Heartbeat | None = None
    reorder_window_ns = 50_000_000     # see spin(); 14.8 ms was the worst disorder measured

    def drain(self, limit: int = DRAIN_LIMIT) -> int:
        """Take every message waiting on every subscription (up to `limit` in all)."""
        n = 0
        write = self.writer.write
        for s in list(self.subs.values()):
            h = s.sub.handle
            while n < limit:
                with h:
                    r = h.take_message(s.cls, True)
                if r is None:
                    break
                data, info = r
                if not self.received and not n:
                    self.first_take = time.monotonic()
                if not s.registered:
                    self._register(s)
                write(s.topic, info["received_timestamp"], data, info["source_timestamp"],
                      info.get("publication_sequence_number") or 0)
                n += 1
        if n:
            self.last_take = time.monotonic()
            self.received += n
        return n

    def watch_parameters(self, nodes: list[str], param_node) -> None:
        """Fetch the parameters of each of `nodes` once it appears on the graph (it may be
        gone by the end of the recording), in a thread of its own so that recording goes on;
        the results land in `self.parameters` and are written by the recording loop."""
        wanted = [n if n.startswith("/") else "/" + n for n in nodes]
        self.parameters: dict[str, str] = {}
        self._params_new = threading.Event()

        def watch() -> None:
            todo = list(wanted)
            while todo and not self.stop:
                present = {(ns.rstrip("/") + "/" + name) for name, ns in
                           param_node.get_node_names_and_namespaces()}
                for full in [n for n in todo if n in present]:
                    todo.remove(full)          # one attempt while recording; again at the end
                    self.parameters.update(fetch_parameters(param_node, [full]))
                    self._params_new.set()
                time.sleep(0.2)

        self._watcher = threading.Thread(target=watch, name="parameters", daemon=True)
        self._watcher.start()

    def _store_parameters(self, base: dict[str, str]) -> None:
        ev = getattr(self, "_params_new", None)
        if ev is not None and ev.is_set():
            ev.clear()
            self.writer.add_metadata(fmt.PARAMS_RECORD, {**base, **self.parameters})

    def spin(self, graph_period: float = 0.2, stop_after: float | None = None) -> None:
        """Record until `stop` is set (signal) or `stop_after` seconds have passed."""
        t_end = None if stop_after is None else time.monotonic() + stop_after
        next_graph = 0.0
        while not self.stop:
            if self.heartbeat is not None:
                self.heartbeat.beat()   # this loop's progress: stuck STUCK_AFTER, its liveliness lapses
            now = time.monotonic()
            if t_end is not None and now >= t_end:
                break
            if now >= next_graph:
                if self.linger_since is not None and self.lingered_enough(now):
                    self.stop = True       # also ends the parameter watcher
                    break
                self.poll_graph()
                self._store_parameters(self.param_base)
                next_graph = now + graph_period
            ws, subs = self._waitset()
            if subs:
                ws.clear_entities()
                for s in subs:
                    ws.add_subscription(s.sub.handle)
                ws.wait(50_000_000)
                # everything received before this pass began is taken by it (unless the
                # limit cut it short), so what is older than that, less a margin for the
                # middleware's stamp-to-queue delay, can be written in log-time order
                started = time.time_ns()
                if self.drain() < self.DRAIN_LIMIT:
                    self.writer.release(started - self.reorder_window_ns)
            else:
                time.sleep(0.05)
            self.writer.tick()
        # Stop: take what already arrived, then close the file properly.
        while self.drain():
            pass


def fetch_parameters(node, names: list[str], timeout: float = 2.0) -> dict[str, str]:
    """YAML of every parameter of each named node (`/ns/name`), via its parameter services."""
    import yaml
    from rcl_interfaces.srv import GetParameters, ListParameters
    from rclpy.parameter import parameter_value_to_python
    out: dict[str, str] = {}
    for full in names:
        full = full if full.startswith("/") else "/" + full
        lc = node.create_client(ListParameters, f"{full}/list_parameters")
        gc = node.create_client(GetParameters, f"{full}/get_parameters")
        try:
            if not lc.wait_for_service(timeout_sec=timeout):
                out[full] = f"# not reachable within {timeout} s"
                continue
            fut = lc.call_async(ListParameters.Request())
            rclpy.spin_until_future_complete(node, fut, timeout_sec=timeout)
            if not fut.done():
                out[full] = f"# no answer within {timeout} s"
                continue
            pnames = list(fut.result().result.names)
            fut = gc.call_async(GetParameters.Request(names=pnames))
            rclpy.spin_until_future_complete(node, fut, timeout_sec=timeout)
            if not fut.done():
                out[full] = f"# no answer within {timeout} s"
                continue
            vals = {n: parameter_value_to_python(v) for n, v in zip(pnames, fut.result().values)}
            out[full] = yaml.safe_dump({full: {"ros__parameters": vals}}, sort_keys=True)
        finally:
            node.destroy_client(lc)
            node.destroy_client(gc)
    return out


def record_main(args) -> int:
    """Run the recorder from parsed CLI args (see capsule_bag.cli)."""
    topics: dict[str, str | None] = {}
    for spec in args.topics:
        name, _, typ = spec.partition(":")
        topics[name] = typ or SUITE_TOPICS.get(name)
    if args.suite:
        for name, typ in SUITE_TOPICS.items():
            topics.setdefault(name, typ)
    out = Path(args.output) if args.output else Path("bags") / time.strftime(
        "rosbag2_%Y_%m_%d-%H_%M_%S")
    run = {"command_line": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]),
           "argv": repr(sys.argv), "cwd": os.getcwd(),
           "start_time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
           "ros_domain_id": os.environ.get("ROS_DOMAIN_ID", "0"),
           "discovery_range": os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "")}
    run.update({f"version.{k}": v for k, v in software_version().items()})
    for kv in args.metadata or []:
        k, _, v = kv.partition("=")
        run[k] = v
    meta = {fmt.RUN_RECORD: run}
    params: dict[str, str] = {}
    for pf in args.param_file or []:
        try:
            params[f"file:{pf}"] = Path(pf).read_text()
        except OSError as e:
            print(f"record: parameter file {pf}: {e.strerror}", file=sys.stderr)
            return exits.BAD_INPUT
    if params:
        meta[fmt.PARAMS_RECORD] = params
    log = logger(args.node_name)   # the node's logger (console; /rosout while the node exists)
    if args.realtime:
        why = realtime_scheduling(args.rt_priority)
        if why:
            log.warning(f"--realtime not applied ({why})")
    # args: none of ours are ROS arguments (a --remap A:=B must not become a global remap)
    rclpy.init(args=[sys.argv[0], *getattr(args, "ros_args", [])],
               signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    # the node before the bag: a parameter rclpy refuses (use_sim_time:=maybe) leaves no bag
    try:
        node = rclpy.create_node(args.node_name)
    except ParameterException as e:
        print(f"record: refused to start: {e}", file=sys.stderr)
        rclpy.try_shutdown()
        return exits.BAD_INPUT
    try:
        writer = BagWriter(out, max_duration_ns=int((args.max_duration or 0) * 1e9),
                           max_size=int(args.max_size or 0), chunk_size=args.chunk_size,
                           flush_interval=args.flush_interval, run_metadata=meta,
                           reorder=args.reorder_window > 0)
    except (WriteFailed, FileExistsError, OSError) as e:   # WriteFailed: e.g. no room for the header
        print(f"record: {e}", file=sys.stderr)
        node.destroy_node()
        rclpy.try_shutdown()
        return exits.FAILED if isinstance(e, WriteFailed) else exits.BAD_INPUT
    rec = Recorder(node, writer, topics, all_topics=args.all, exclude=args.exclude,
                   include_hidden=args.include_hidden)
    rec.reorder_window_ns = int(args.reorder_window * 1e9)
    rec.heartbeat = Heartbeat(node)   # ~/alive (capsule_graph.liveliness): a supervisor finds a frozen recorder by it

    rec.linger = args.linger
    rec.own_nodes.add(args.node_name + "_params")

    def on_signal(signum, _frame):
        # --linger: a bring-up that signals every process at once (ros2 launch's shutdown, a
        # terminal's Ctrl-C) would close the bag before the producers' last messages are in;
        # so the first SIGINT only starts lingering, and a second SIGINT or a SIGTERM stops now
        if signum == signal.SIGINT and rec.linger > 0 and rec.linger_since is None:
            rec.linger_since = time.monotonic()
        else:
            # stop now (SIGTERM, a second SIGINT): without the final fetch of parameters, which
            # waits on a node that cannot answer (a frozen part the demo has killed: 0.5 s)
            rec.stop_now = signum == signal.SIGTERM or rec.stop or rec.linger_since is not None
            rec.stop = True
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    faulthandler.register(signal.SIGUSR1)     # `kill -USR1 PID` prints where it is
    pnode = rclpy.create_node(args.node_name + "_params") if args.node_params else None
    rec.param_base = params
    failed: WriteFailed | None = None
    # the node's services (parameters: `ros2 param get /capsule_recorder use_sim_time`), never
    # its subscriptions (_TakenByTheLoop)
    services = SingleThreadedExecutor()
    services.add_node(node)
    threading.Thread(target=services.spin, name="services", daemon=True).start()
    try:
        if pnode is not None:
            rec.watch_parameters(args.node_params, pnode)
        rec.spin(stop_after=args.stop_after)
        rec.heartbeat.close()   # stopped: ~/alive leaves now, not a lease that lapses while the bag closes
        if pnode is not None:
            rec._watcher.join(timeout=10)
        if pnode is not None and not rec.stop_now:      # final values of the nodes still running
            # only those on the graph (one that has left would cost the whole timeout), and a short
            # timeout: their values are on record from the first fetch, and a node killed a moment
            # ago stays on the graph while it cannot answer (a frozen part the demo killed)
            present = {(ns.rstrip("/") + "/" + name) for name, ns in pnode.get_node_names_and_namespaces()}
            got = fetch_parameters(pnode, [n for n in args.node_params
                                           if (n if n.startswith("/") else "/" + n) in present], timeout=0.5)
            rec.parameters.update({k: v for k, v in got.items()
                                   if not v.startswith("#") or k not in rec.parameters})
            writer.add_metadata(fmt.PARAMS_RECORD, {**params, **rec.parameters})
    except WriteFailed as e:       # the writer has closed what it could (see BagWriter._fail)
        failed = e
        rec.stop = True
    finally:
        services.shutdown()
        if pnode is not None:
            pnode.destroy_node()
        try:
            writer.close()
        except WriteFailed as e:
            failed = e
        node.destroy_node()
        rclpy.try_shutdown()
        # the bag is closed: a further SIGINT has nothing left to stop. Ignored, not handled: at
        # interpreter exit Python resets handled signals to their default action, and a launch's
        # second SIGINT arriving in that last second killed a recorder that had closed its bag
        # whole ("recorder killed by SIGINT when stopped", the fresh-clone rehearsal)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    conflict = "; ".join(rec.conflicts[t] for t in sorted(rec.conflicts))
    if failed is not None:
        log.error(str(failed))
        summary(args.node_name, exit_code=exits.FAILED, conflict=conflict, closed=False, bag=str(writer.path),
                messages={t: x.info.count for t, x in writer.topics.items()})
        return exits.FAILED
    seq = writer.seq.summary()
    gaps = {t: s["gaps"] for t, s in seq.items() if s["gaps"]}
    counts = ", ".join(f"{t} {x.info.count}" for t, x in writer.topics.items())
    span = rec.last_take - rec.first_take
    rate = f" (taken in {span:.3f} s: {(rec.received - 1) / span:.0f} msg/s)" if span > 0 else ""
    log.info(f"{rec.received} messages{rate} into {writer.path} "
             f"({len(writer.files)} file{'s' if len(writer.files) > 1 else ''}): {counts}; "
             f"sequence check: {'GAPS ' + repr(gaps) if gaps else 'complete'}; "
             f"{'log times never decrease' if not writer.out_of_order else f'{writer.out_of_order} messages out of log-time order (older than the reorder window)'}")
    if rec.conflicts:
        log.error(f"run INVALID: CONFLICT on {', '.join(sorted(rec.conflicts))} (a second publisher "
                  "on the domain)")
    code = exits.FAILED if rec.conflicts else exits.OK
    summary(args.node_name, exit_code=code, conflict=conflict, closed=True, bag=str(writer.path),
            messages={t: x.info.count for t, x in writer.topics.items()}, gaps={t: len(g) for t, g in gaps.items()})
    return code
