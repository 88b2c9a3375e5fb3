"""The player: republish a bag's raw CDR messages with their recorded (log-time) timing.

Playback time is an affine function of wall time, re-anchored on pause, resume and rate
change, so none of them makes the timeline jump. The player thread sleeps until each message's
due time. On an idle machine that is accurate to a fraction of a millisecond; on a loaded one
(other processes using every core) wake-ups come late by milliseconds, which `--realtime`
(SCHED_FIFO for the player and its middleware threads, if permitted) brings back to tens of
microseconds. Services (node `capsule_player`):
`~/pause`, `~/resume`, `~/toggle_paused` (std_srvs/Trigger), `~/set_paused` (std_srvs/SetBool),
`~/set_rate` (capsule_msgs/srv/SetRate).
"""
from __future__ import annotations

import gc
import signal
import sys
import threading
import time

import rclpy
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .reader import BagError, BagReader
from .recorder import message_class, realtime_scheduling
from . import rosbag2_format as fmt


def offer_qos(offers: list[dict]) -> QoSProfile:
    """QoS to publish with: what the recorded publishers offered, lossless when reliable."""
    reliable = bool(offers) and all(q.get("reliability") == "reliable" for q in offers) \
        or not offers
    latched = bool(offers) and all(q.get("durability") == "transient_local" for q in offers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if reliable else HistoryPolicy.KEEP_LAST, depth=1000,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


class Clock:
    """Bag time as an affine function of wall time, with pause and rate."""

    def __init__(self, rate: float, paused: bool) -> None:
        self.rate = rate
        self.paused = paused
        self.cond = threading.Condition()
        self._wall = time.perf_counter()
        self._bag = 0          # ns since the first played message

    def now(self) -> float:
        """Playback position [ns since start]."""
        if self.paused:
            return self._bag
        return self._bag + (time.perf_counter() - self._wall) * 1e9 * self.rate

    def reset(self, bag_ns: int = 0) -> None:
        with self.cond:
            self._wall, self._bag = time.perf_counter(), bag_ns
            self.cond.notify_all()

    def set(self, *, paused: bool | None = None, rate: float | None = None) -> None:
        with self.cond:
            self._bag, self._wall = self.now(), time.perf_counter()
            if paused is not None:
                self.paused = paused
            if rate is not None:
                self.rate = rate
            self.cond.notify_all()

    def wait_until(self, bag_ns: float, stop: threading.Event,
                   wall_deadline: float | None = None) -> bool:
        """Block until playback reaches `bag_ns` (or wall time `wall_deadline`, perf_counter).
        False if stopped. Pause and rate changes wake the wait and are taken into account."""
        while not stop.is_set():
            with self.cond:
                left = None if wall_deadline is None else wall_deadline - time.perf_counter()
                if left is not None and left <= 0:
                    return True
                if self.paused:
                    self.cond.wait(0.1 if left is None else min(0.1, left))
                    continue
                wall = (bag_ns - self.now()) / (1e9 * self.rate)
                if left is not None:
                    wall = min(wall, left)
                if wall <= 0:
                    return True
                self.cond.wait(wall)
        return False


class Player:
    def __init__(self, node, path, *, rate: float = 1.0, loop: bool = False,
                 clock_hz: float | None = None, start_offset: float = 0.0,
                 topics: list[str] | None = None, remap: dict[str, str] | None = None,
                 start_paused: bool = False) -> None:
        if rate <= 0:
            raise ValueError(f"--rate must be > 0, got {rate}")
        self.node = node
        self.path = path
        self.reader = BagReader(path)
        self.contents = self.reader.read_all()
        if not self.contents.topics:
            raise BagError(f"{path}: no topic readable" +
                           (": " + "; ".join(self.contents.problems)
                            if self.contents.problems else ""))
        self.loop = loop
        self.clock_hz = clock_hz
        self.start_offset_ns = int(start_offset * 1e9)
        self.topics = set(topics) if topics else None
        self.remap = dict(remap or {})
        self.clock = Clock(rate, start_paused)
        self.stop = threading.Event()
        self.published = 0
        self.pubs = {}
        for name, info in self.contents.topics.items():
            if self.topics is not None and name not in self.topics:
                continue
            try:
                cls = message_class(info["type"])
            except (ImportError, AttributeError, ValueError) as e:
                print(f"play: skipping {name}: type {info['type']} not importable ({e})",
                      file=sys.stderr)
                continue
            qos = offer_qos(fmt.load_qos(info["metadata"].get("offered_qos_profiles", "")))
            self.pubs[name] = node.create_publisher(cls, self.remap.get(name, name), qos)
        self.clock_pub = None
        if clock_hz:
            from rosgraph_msgs.msg import Clock as ClockMsg
            self._clock_msg = ClockMsg
            self.clock_pub = node.create_publisher(ClockMsg, "/clock", 10)
        self._services()

    def _services(self) -> None:
        from std_srvs.srv import SetBool, Trigger
        try:
            from capsule_msgs.srv import SetRate
        except ImportError:          # interfaces not built/sourced: no set_rate service
            SetRate = None
        n = self.node

        def trig(fn, msg):
            def cb(_req, resp):
                fn()
                resp.success, resp.message = True, msg()
                return resp
            return cb

        state = lambda: ("paused" if self.clock.paused else "playing") + \
            f" at rate {self.clock.rate:g}"   # noqa: E731
        n.create_service(Trigger, "~/pause", trig(lambda: self.clock.set(paused=True), state))
        n.create_service(Trigger, "~/resume", trig(lambda: self.clock.set(paused=False), state))
        n.create_service(Trigger, "~/toggle_paused",
                         trig(lambda: self.clock.set(paused=not self.clock.paused), state))

        def set_paused(req, resp):
            self.clock.set(paused=bool(req.data))
            resp.success, resp.message = True, state()
            return resp
        n.create_service(SetBool, "~/set_paused", set_paused)

        def set_rate(req, resp):
            if not req.rate > 0:
                resp.success, resp.message = False, f"rate must be > 0, got {req.rate}"
            else:
                self.clock.set(rate=float(req.rate))
                resp.success, resp.message = True, state()
            return resp
        if SetRate is not None:
            n.create_service(SetRate, "~/set_rate", set_rate)
        else:
            print("play: capsule_msgs not importable: no ~/set_rate service", file=sys.stderr)

    def wait_for_subscribers(self, timeout: float, count: int = 1) -> list[str]:
        """Wait (bounded) until each publisher has `count` subscriptions; the unmatched."""
        end = time.monotonic() + timeout
        while True:
            missing = [t for t, p in self.pubs.items() if p.get_subscription_count() < count]
            if not missing or time.monotonic() >= end:
                return missing
            time.sleep(0.01)

    def _publish_clock(self, first_log: int) -> None:
        ns = first_log + int(self.clock.now())
        msg = self._clock_msg()
        msg.clock.sec, msg.clock.nanosec = ns // 1_000_000_000, ns % 1_000_000_000
        self.clock_pub.publish(msg)

    def run(self) -> None:
        """Play (in the calling thread) until the end of the bag (or forever with loop)."""
        want = set(self.pubs)
        # Read (decompress, parse) everything first: doing it between messages would stall
        # playback for tens of milliseconds at each chunk.
        first = (self.contents.start or 0) + self.start_offset_ns
        queue = [(m.log_time - first, self.pubs[m.topic], m.data)
                 for m in BagReader(self.path).messages_by_time(want) if m.log_time >= first]
        # A full collection can take milliseconds: none while playing (little is allocated).
        gc.collect()
        gc.freeze()
        gc.disable()
        try:
            self._play(queue)
        finally:
            gc.enable()
            gc.unfreeze()
        for p in self.pubs.values():
            p.wait_for_all_acked(Duration(seconds=5))

    def _play(self, queue: list) -> None:
        first = (self.contents.start or 0) + self.start_offset_ns
        while not self.stop.is_set():
            self.clock.reset(0)
            period = 1.0 / self.clock_hz if self.clock_hz else None
            next_tick = time.perf_counter()
            for due, pub, data in queue:
                while period is not None and not self.stop.is_set():
                    if not self.clock.wait_until(due, self.stop, wall_deadline=next_tick):
                        break
                    if time.perf_counter() >= next_tick:
                        self._publish_clock(first)
                        next_tick += period
                        if next_tick < time.perf_counter():
                            next_tick = time.perf_counter() + period
                        continue
                    break
                if self.stop.is_set() or (
                        (self.clock.paused or self.clock.now() < due)
                        and not self.clock.wait_until(due, self.stop)):
                    break
                pub.publish(data)
                self.published += 1
            if not self.loop or not queue:
                break


def play_main(args) -> int:
    from rclpy.executors import SingleThreadedExecutor
    remap = {}
    for r in args.remap or []:
        src, sep, dst = r.partition(":=")
        if not sep or not src or not dst:
            print(f"play: --remap {r!r}: expected FROM:=TO", file=sys.stderr)
            return 2
        remap[src] = dst
    if args.realtime:
        # before rclpy.init: the middleware's threads inherit the policy
        why = realtime_scheduling(args.rt_priority)
        if why:
            print(f"play: --realtime not applied ({why}); timing may suffer under load",
                  file=sys.stderr)
    # args: none of ours are ROS arguments (a --remap A:=B must not become a global remap)
    rclpy.init(args=[sys.argv[0]], signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = rclpy.create_node("capsule_player")
    try:
        try:
            player = Player(node, args.bag, rate=args.rate, loop=args.loop,
                            clock_hz=args.clock, start_offset=args.start_offset,
                            topics=args.topics, remap=remap, start_paused=args.start_paused)
        except (BagError, ValueError) as e:
            print(f"play: {e}", file=sys.stderr)
            return 2
        for p in player.contents.problems:
            print(f"play: WARNING: {p}; playing what is readable", file=sys.stderr)
        if args.wait_for_subscribers > 0:
            missing = player.wait_for_subscribers(args.wait_for_subscribers,
                                                  args.min_subscribers)
            if missing:
                print(f"play: no subscriber matched within {args.wait_for_subscribers} s on "
                      f"{', '.join(missing)}; playing anyway", file=sys.stderr)
        for sig in (signal.SIGINT, signal.SIGTERM):   # stop cleanly: finish, ack, exit 0
            signal.signal(sig, lambda *_: player.stop.set())
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        spinner = threading.Thread(target=ex.spin, daemon=True)
        spinner.start()
        print(f"PLAYING {args.bag} ({len(player.pubs)} topics)", flush=True)
        player.run()
        ex.shutdown(timeout_sec=1)
        spinner.join(timeout=2)
        print(f"play: published {player.published} messages from {args.bag}",
              file=sys.stderr)
        if player.contents.problems:
            print(f"play: {args.bag} is damaged: " + "; ".join(player.contents.problems),
                  file=sys.stderr)
            return 1
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
