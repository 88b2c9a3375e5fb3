"""The player: republish a bag's raw CDR messages with their recorded (log-time) timing, as a
PlayOptions (play_options.py: the options, their limits, the topic filter) asks.

Playback time is an affine function of wall time, re-anchored on pause, resume and rate
change, so none of them makes the timeline jump. The player thread sleeps until each message's
due time. On an idle machine that is accurate to a fraction of a millisecond; on a loaded one
(other processes using every core) wake-ups come late by milliseconds, which `--realtime`
(SCHED_FIFO for the player and its middleware threads, if permitted) brings back to tens of
microseconds.

Streaming, as `ros2 bag play`: a reader thread keeps at most `--read-ahead-queue-size`
messages ahead of the play loop, so memory does not grow with the bag.

Start, so that a bag is never half played into a node still starting: `--wait-for-node NODE`
(that node subscribed to every played topic and matched), `--wait-for-recorder` (the same for the
recorder), `--min-subscribers N | TOPIC:=N` (a count per topic), then `--delay`, and with
`--start-paused` nothing until `~/resume`. rosbag2's `ros2 bag play` has the last two (same names)
and none of the waits: its first messages reach whoever happens to be matched.

Services (node `capsule_player`), by rosbag2's names: `~/pause`, `~/resume`, `~/toggle_paused`
(std_srvs/Trigger), `~/set_paused` (std_srvs/SetBool), `~/set_rate` (capsule_msgs/srv/SetRate),
`~/is_paused` (std_srvs/Trigger: success = paused), `~/get_rate` (std_srvs/Trigger: message =
the rate), `~/play_next` (std_srvs/Trigger; while paused), `~/seek` (capsule_msgs/srv/Seek, the
fields of rosbag2_interfaces/srv/Seek: builtin_interfaces/Time time -> bool success),
`~/burst` (capsule_msgs/srv/Burst, as rosbag2's: uint64 num_messages -> uint64 actually_burst;
while paused). rosbag2_interfaces is not among the wheels; IsPaused/GetRate/PlayNext carry one
value each, which Trigger holds.
"""
from __future__ import annotations

import gc
import queue
import sys
import threading
import time
from typing import NamedTuple

import rclpy
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException


from capsule_graph.log import NodeLog, summary
from capsule_graph.qos import adapted as adapted_qos
from capsule_graph.request import Request
from capsule_graph.signals import on_signals

from capsule_graph import exits
from capsule_graph import topics as T

from .play_options import PlayOptions, select_topics, subscriber_counts
from .reader import BagError, BagReader, sent_order, sent_time
from .recorder import message_class, realtime_scheduling
from . import rosbag2_format as fmt

__all__ = ["Clock", "Player", "PlayOptions", "bag_summary", "play_main", "subscriber_counts"]


LOG = NodeLog("capsule_player")   # through rclpy: console, /rosout while the node exists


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




END = object()          # end of one pass through the bag (read-ahead queue sentinel)


def bag_summary(path) -> tuple[dict, int | None, int | None] | None:
    """(topics {name: {type, metadata}}, first and last log time) from the files' summaries,
    without reading a message; None if a file has no summary (damaged: scan it instead)."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    from .reader import bag_files
    topics: dict = {}
    start = end = None
    for f in bag_files(path):
        try:
            with open(f, "rb") as fh:
                s = make_reader(fh).get_summary()
        except (McapError, OSError, ValueError, EOFError):
            return None
        if s is None or s.statistics is None:
            return None
        for ch in s.channels.values():
            sch = s.schemas.get(ch.schema_id)
            topics.setdefault(ch.topic, {"type": sch.name if sch else "",
                                         "encoding": ch.message_encoding,
                                         "metadata": dict(ch.metadata)})
        if s.statistics.message_count:
            a, b = s.statistics.message_start_time, s.statistics.message_end_time
            start = a if start is None else min(start, a)
            end = b if end is None else max(end, b)
    return topics, start, end


class _Played(NamedTuple):
    log_time: int
    publish_time: int
    topic: str
    data: bytes


class Player:
    """Streams a bag onto its topics with the recorded timing.

    A reader thread fills a queue of at most `read_ahead` messages (rosbag2's
    `--read-ahead-queue-size`); the play loop takes from it, so memory is bounded by the
    queue and one decompressed chunk whatever the bag's size. Healthy files are read through
    their chunk indexes (a seek reads from the chunk holding the target); a damaged file is
    read record by record up to the damage.
    """

    def __init__(self, node, opts: PlayOptions) -> None:
        self.node = node
        self.opts = opts
        self.path = path = opts.bag
        self.reader = BagReader(path)
        summary = bag_summary(path)
        self.indexed = summary is not None
        if summary is not None:
            self.contents = self.reader.contents
            self.contents.topics, self.contents.start, self.contents.end = summary
        else:
            self.contents = self.reader.read_all()
        if not self.contents.topics:
            raise BagError(f"{path}: no topic readable" +
                           (": " + "; ".join(self.contents.problems)
                            if self.contents.problems else ""))
        self.loop = opts.loop
        self.clock_hz = opts.clock_hz
        self.start_offset_ns = int(opts.start_offset * 1e9)
        self.first = (self.contents.start or 0) + self.start_offset_ns
        self.until_ns = self._until(self.first)
        self.skip_to_first = opts.skip_to_first
        self.remap = dict(opts.remap)
        self.read_ahead = int(opts.read_ahead)
        self.clock = Clock(opts.rate, opts.start_paused)
        self.stop = threading.Event()
        self.published = 0
        # how far behind its due time (the recorded timing at the rate) a message went out, at
        # most [s, wall], and the bag time of that message [s since the first played one]: an
        # over-ROS replay into a live node is only as good as this (the node's staleness is wall time)
        self.late_max = 0.0
        self.late_at: float | None = None
        self.pubs = {}
        played, clocks = select_topics(self.contents.topics, opts.topics, opts.regex, opts.exclude, self.remap,
                                       clock=bool(opts.clock_hz))
        if clocks:
            LOG.info("--clock: the bag's /clock is not played")
        for name in played:
            info = self.contents.topics[name]
            try:
                cls = message_class(info["type"])
            except (ImportError, AttributeError, ValueError) as e:
                LOG.warning(f"skipping {name}: type {info['type']} not importable ({e})")
                continue
            qos = adapted_qos(fmt.load_qos(info["metadata"].get("offered_qos_profiles", "")),
                              history="keep_all_if_reliable")
            self.pubs[name] = node.create_publisher(cls, self.remap.get(name, name), qos)
        if opts.skip_to_first and self.pubs:
            # the played topics' first message is where playback starts (the offset counts
            # from there): a bag whose other topics begin earlier (a driver node's status
            # before the run) does not make the played ones wait for their own first message
            until, self.until_ns = self.until_ns, None
            lead = next(self._messages(self.contents.start or 0), None)
            self.until_ns = until
            if lead is not None:
                self.first = lead[0] + self.start_offset_ns
                if opts.playback_duration > 0:
                    self.until_ns = self._until(self.first)
        self.clock_pub = None
        if opts.clock_hz:
            from rosgraph_msgs.msg import Clock as ClockMsg
            self._clock_msg = ClockMsg
            self.clock_pub = node.create_publisher(ClockMsg, T.CLOCK.name, 10)
        self._requests: list[Request] = []
        self._queue: queue.Queue | None = None
        self._gen = 0                       # reader generation: a seek starts a new one
        self._reader_thread: threading.Thread | None = None
        self.max_queued = 0                 # the most messages ever waiting in the queue
        self._services()

    def _until(self, first: int) -> int | None:
        """The last log time to play [ns] for playback starting at `first`: --playback-duration
        from there, --playback-until, the earlier of the two; None: to the end."""
        until = None
        if self.opts.playback_duration > 0:
            until = first + int(self.opts.playback_duration * 1e9)
        if self.opts.playback_until is not None:
            u = int(self.opts.playback_until * 1e9)
            until = u if until is None else min(until, u)
        return until

    # -- services ---------------------------------------------------------------------------
    def _ask(self, kind: str, arg=None, timeout: float = 5.0):
        r = Request(kind, arg=arg)
        with self.clock.cond:
            self._requests.append(r)
            self.clock.cond.notify_all()
        return r.result if r.wait(timeout) else None

    def _services(self) -> None:
        """rosbag2's player services on this node (module docstring), each a method below."""
        from std_srvs.srv import SetBool, Trigger
        try:
            from capsule_msgs.srv import SetRate
        except ImportError:          # interfaces not built/sourced: no set_rate/seek/burst
            SetRate = None
        try:
            from capsule_msgs.srv import Burst, Seek
        except ImportError:
            Burst = Seek = None
        n = self.node
        for name in ("pause", "resume", "toggle_paused", "is_paused", "get_rate", "play_next"):
            n.create_service(Trigger, f"~/{name}", getattr(self, f"srv_{name}"))
        n.create_service(SetBool, "~/set_paused", self.srv_set_paused)
        if SetRate is None:
            LOG.warning("capsule_msgs not importable: no ~/set_rate, ~/seek, ~/burst")
            return
        n.create_service(SetRate, "~/set_rate", self.srv_set_rate)
        if Seek is None:
            LOG.warning("capsule_msgs has no Seek/Burst (run `make setup`): no ~/seek, ~/burst")
            return
        n.create_service(Seek, "~/seek", self.srv_seek)
        n.create_service(Burst, "~/burst", self.srv_burst)

    def state(self) -> str:
        """What the pause/resume answers say: `playing at rate 1` / `paused at rate 0.5`."""
        return ("paused" if self.clock.paused else "playing") + f" at rate {self.clock.rate:g}"

    def _answer(self, resp, success: bool = True):
        resp.success, resp.message = success, self.state()
        return resp

    def srv_pause(self, _req, resp):
        self.clock.set(paused=True)
        return self._answer(resp)

    def srv_resume(self, _req, resp):
        self.clock.set(paused=False)
        return self._answer(resp)

    def srv_toggle_paused(self, _req, resp):
        self.clock.set(paused=not self.clock.paused)
        return self._answer(resp)

    def srv_set_paused(self, req, resp):
        self.clock.set(paused=bool(req.data))
        return self._answer(resp)

    # rosbag2's IsPaused (bool paused) and GetRate (float64 rate) as std_srvs/Trigger:
    # success = paused; message = the rate
    def srv_is_paused(self, _req, resp):
        return self._answer(resp, bool(self.clock.paused))

    def srv_get_rate(self, _req, resp):
        resp.success, resp.message = True, repr(float(self.clock.rate))
        return resp

    def srv_play_next(self, _req, resp):
        """rosbag2's PlayNext (bool success): only while paused."""
        got = self._ask("next")
        resp.success = bool(got)
        resp.message = got if isinstance(got, str) else (
            "published the next message" if got else "not paused, or no message left")
        return resp

    def srv_set_rate(self, req, resp):
        if not req.rate > 0:
            resp.success, resp.message = False, f"rate must be > 0, got {req.rate}"
            return resp
        self.clock.set(rate=float(req.rate))
        return self._answer(resp)

    def srv_seek(self, req, resp):
        """rosbag2's Seek: builtin_interfaces/Time -> bool success."""
        ns = req.time.sec * 1_000_000_000 + req.time.nanosec
        resp.success = bool(self._ask("seek", ns))
        return resp

    def srv_burst(self, req, resp):
        """rosbag2's Burst: uint64 num_messages -> uint64 actually_burst (while paused)."""
        got = self._ask("burst", int(req.num_messages), timeout=60.0)
        resp.actually_burst = int(got or 0)
        return resp

    def wait_for_subscribers(self, timeout: float, counts: dict[str, int] | int = 1,
                             settle: float = 0.2) -> list[str]:
        """Wait (bounded) until each played topic's publisher has its count of subscriptions
        (`counts` by bag topic name, or one count for all); the (bag) topics still short. Once
        matched, `settle` s more, as capsule_graph.handshake.wait_for_subscribers (which takes
        one count for all): the subscribers' side of discovery may finish later, and a
        subscriber drops samples of a writer it does not know yet."""
        want = counts if isinstance(counts, dict) else {t: counts for t in self.pubs}
        end = time.monotonic() + timeout
        while True:
            short = [t for t, n in want.items() if self.pubs[t].get_subscription_count() < n]
            if not short:
                if settle > 0:
                    self.stop.wait(settle)
                return short
            if time.monotonic() >= end or self.stop.is_set():
                return short
            time.sleep(0.005)

    def wait_for_node(self, node_name: str, timeout: float) -> list[str]:
        """Wait (bounded) until the node `node_name` subscribes to every played topic and is
        matched on it; the topics still short (capsule_graph.handshake.wait_for_recorder, which
        does this for any node name)."""
        from capsule_graph.handshake import wait_for_recorder
        return wait_for_recorder(self.node, list(self.pubs.values()), node_name, timeout=timeout,
                                 stop=self.stop)

    def _publish_clock(self) -> None:
        ns = self.first + int(self.clock.now())
        msg = self._clock_msg()
        msg.clock.sec, msg.clock.nanosec = ns // 1_000_000_000, ns % 1_000_000_000
        self.clock_pub.publish(msg)

    # -- reading ahead ----------------------------------------------------------------------
    def _messages(self, from_ns: int):
        """(time, topic, data) from `from_ns` on, up to until_ns (log times), in log-time order
        with their log times, or with --message-order sent in the order they were published
        with their publish times (reader.sent_order)."""
        if self.opts.message_order == "sent":
            for m in sent_order(self._by_log_time(from_ns)):
                yield sent_time(m), m.topic, m.data
        else:
            for m in self._by_log_time(from_ns):
                yield m.log_time, m.topic, m.data

    def _by_log_time(self, from_ns: int):
        want = set(self.pubs)
        if self.indexed:
            from mcap.reader import make_reader

            from .reader import bag_files
            for f in bag_files(self.path):
                with open(f, "rb") as fh:
                    for _s, ch, m in make_reader(fh).iter_messages(
                            topics=list(want), start_time=from_ns,
                            end_time=None if self.until_ns is None else self.until_ns + 1,
                            log_time_order=True):
                        yield _Played(m.log_time, m.publish_time, ch.topic, m.data)
        else:
            for m in BagReader(self.path).messages_by_time(want):
                if m.log_time < from_ns:
                    continue
                if self.until_ns is not None and m.log_time > self.until_ns:
                    break
                yield m

    def _start_reader(self, from_ns: int) -> queue.Queue:
        """A new reader generation filling a new bounded queue from `from_ns`."""
        self._gen += 1
        gen = self._gen
        q: queue.Queue = queue.Queue(maxsize=self.read_ahead)

        def read() -> None:
            try:
                for item in self._messages(from_ns):
                    while True:
                        if self.stop.is_set() or self._gen != gen:
                            return
                        try:
                            q.put(item, timeout=0.1)
                            break
                        except queue.Full:
                            continue
            except Exception as e:      # a damaged file mid-read: play what was read
                LOG.warning(f"reading {self.path}: {e}")
            while not (self.stop.is_set() or self._gen != gen):
                try:
                    q.put(END, timeout=0.1)
                    return
                except queue.Full:
                    continue

        self._reader_thread = threading.Thread(target=read, name="read-ahead", daemon=True)
        self._reader_thread.start()
        self._queue = q
        # as rosbag2 does: the queue filled before the clock starts, or the first messages
        # would be late by the time it takes to open the file and decompress a chunk
        end = time.monotonic() + 5.0
        while not q.full() and self._reader_thread.is_alive() and time.monotonic() < end \
                and not self.stop.is_set():
            time.sleep(0.001)
        return q

    def _take(self, q: queue.Queue):
        while not self.stop.is_set():
            try:
                item = q.get(timeout=0.1)
            except queue.Empty:
                continue
            self.max_queued = max(self.max_queued, q.qsize() + 1)
            return item
        return END

    # -- playing ----------------------------------------------------------------------------
    def run(self, acked_timeout: float | None = 5.0) -> list[str]:
        """Play (in the calling thread) until the end of the bag (or forever with loop), then
        wait until every reliable subscriber has acknowledged everything (`acked_timeout` s,
        0 forever, None not at all); the topics not acknowledged in time."""
        # A full collection can take milliseconds: the objects of the setup are frozen out
        # of it (the loop itself allocates only the messages it passes on).
        gc.collect()
        gc.freeze()
        try:
            self._play()
        finally:
            gc.unfreeze()
            self._gen += 1          # the reader thread ends
        if acked_timeout is None:
            return []
        # one deadline for all: a dead subscriber costs it once
        end = None if acked_timeout == 0 else time.monotonic() + acked_timeout
        short = []
        for p in self.pubs.values():
            left = None if end is None else max(0.0, end - time.monotonic())
            if not p.wait_for_all_acked(Duration(seconds=-1) if left is None else Duration(seconds=left)):
                short.append(p.topic_name)
        return short

    def _wait(self, due: int, next_tick: list) -> str:
        """Until playback reaches `due` [ns since first]: 'due', 'request' or 'stop'.
        Publishes /clock on its period meanwhile."""
        c = self.clock
        period = 1.0 / self.clock_hz if self.clock_pub is not None else None
        while True:
            tick = False
            with c.cond:
                if self.stop.is_set():
                    return "stop"
                if self._requests:
                    return "request"
                now = time.perf_counter()
                if period is not None and now >= next_tick[0]:
                    tick = True
                elif not c.paused and c.now() >= due:
                    return "due"
                else:
                    left = 0.1 if c.paused else (due - c.now()) / (1e9 * c.rate)
                    if period is not None:
                        left = min(left, next_tick[0] - now)
                    c.cond.wait(max(0.0, min(left, 0.1)))
            if tick:
                self._publish_clock()
                next_tick[0] += period
                if next_tick[0] < time.perf_counter():
                    next_tick[0] = time.perf_counter() + period

    def _handle(self, item, q: queue.Queue):
        """Answer the pending requests; returns (item to play next or None to take a new
        one, queue), after a seek a new queue."""
        with self.clock.cond:
            reqs, self._requests = self._requests, []
        for r in reqs:
            if r.kind == "seek":
                target = max(int(r.args["arg"]), self.contents.start or 0)
                q = self._start_reader(target)
                self.clock.reset(target - self.first)
                item = None
                r.finish(True)
            elif r.kind in ("next", "burst"):
                n = 1 if r.kind == "next" else max(0, int(r.args["arg"]))
                if not self.clock.paused:
                    r.finish(False if r.kind == "next" else 0)
                    continue
                done = 0
                while done < n:
                    if item is None:
                        item = self._take(q)
                    if item is END:
                        break
                    lt, topic, data = item
                    self.pubs[topic].publish(data)
                    self.published += 1
                    done += 1
                    self.clock.reset(lt - self.first)
                    self.clock.set(paused=True)
                    item = None
                r.finish(bool(done) if r.kind == "next" else done)
        return item, q

    def _play(self) -> None:
        next_tick = [time.perf_counter()]
        while not self.stop.is_set():
            q = self._start_reader(self.first)
            self.clock.reset(0)
            item = None
            while not self.stop.is_set():
                if item is None:
                    item = self._take(q)
                if item is END:
                    if self._requests:              # a seek back from the end, say
                        item, q = self._handle(None, q)
                        continue
                    break
                lt, topic, data = item
                why = self._wait(lt - self.first, next_tick)
                if why == "stop":
                    return
                if why == "request":
                    item, q = self._handle(item, q)
                    continue
                late = (self.clock.now() - (lt - self.first)) / (1e9 * self.clock.rate)
                if late > self.late_max:
                    self.late_max, self.late_at = late, (lt - self.first) * 1e-9
                self.pubs[topic].publish(data)
                self.published += 1
                item = None
            if not self.loop:
                break
        self._fail_requests()

    def _fail_requests(self) -> None:
        with self.clock.cond:
            reqs, self._requests = self._requests, []
        for r in reqs:
            r.finish(False if r.kind != "burst" else 0)


def play_main(args) -> int:
    """`./capsule play` from its parsed command line (capsule_bag.cli): the exit code."""
    try:
        opts = PlayOptions.from_args(args)
    except ValueError as e:          # ParameterError included
        print(f"play: {e}", file=sys.stderr)
        return exits.BAD_INPUT
    return play(opts)


def play(opts: PlayOptions) -> int:
    """Play as `opts` says, as the node `capsule_player`; the exit code (README, "Exit codes")."""
    from rclpy.executors import SingleThreadedExecutor
    if opts.realtime:
        # before rclpy.init: the middleware's threads inherit the policy
        why = realtime_scheduling(opts.rt_priority)
        if why:
            LOG.warning(f"--realtime not applied ({why}); timing may suffer under load")
    # the reader thread must not hold the interpreter for the default 5 ms while a message
    # is due
    sys.setswitchinterval(0.0005)
    # args: none of ours are ROS arguments (a --remap A:=B must not become a global remap)
    rclpy.init(args=[sys.argv[0], *opts.ros_args],
               signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    try:
        node = rclpy.create_node("capsule_player")
    except ParameterException as e:      # rclpy's own: use_sim_time:=maybe
        print(f"play: refused to start: {e}", file=sys.stderr)
        rclpy.try_shutdown()
        return exits.BAD_INPUT
    LOG.bind(node)
    try:
        try:
            player = Player(node, opts)
            counts, counts_required = subscriber_counts(opts.min_subscribers, list(player.pubs))
        except (BagError, ValueError) as e:
            print(f"play: {e}", file=sys.stderr)
            return exits.BAD_INPUT
        for p in player.contents.problems:
            LOG.warning(f"{p}; playing what is readable")
        # SIGINT, SIGTERM: stop cleanly (finish, ack, exit 0); player.stop.set() off the signal's
        # interruption of the main thread, which may hold the Event's lock: capsule_graph.signals
        on_signals(lambda _signum: player.stop.set())
        # the services answer from the start, while the waits below run (as rosbag2's player)
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        spinner = threading.Thread(target=ex.spin, daemon=True)
        spinner.start()
        try:
            return _play(opts, player, counts, counts_required)
        finally:
            ex.shutdown(timeout_sec=1)
            spinner.join(timeout=2)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def _play(opts: PlayOptions, player: Player, counts: dict[str, int], counts_required: bool) -> int:
    """The waits before playing, the playing and the exit code (the node spun elsewhere)."""
    if opts.wait_for_recorder:
        from capsule_graph.handshake import wait_for_recorder
        short = wait_for_recorder(player.node, list(player.pubs.values()), opts.wait_for_recorder,
                                  timeout=opts.recorder_timeout, stop=player.stop)
        if short and not player.stop.is_set():
            print(f"play: the recorder {opts.wait_for_recorder} was not matched within "
                  f"{opts.recorder_timeout:g} s on {', '.join(short)}", file=sys.stderr)
            return exits.FAILED
    for name in opts.wait_for_node:
        short = player.wait_for_node(name, opts.node_timeout)
        if player.stop.is_set():
            return exits.OK
        if short:
            print(f"play: node {name} was not subscribed and matched within "
                  f"{opts.node_timeout:g} s on {', '.join(short)}; nothing played", file=sys.stderr)
            return exits.FAILED
    if opts.wait_for_subscribers > 0 or counts_required:
        missing = player.wait_for_subscribers(opts.wait_for_subscribers, counts)
        if player.stop.is_set():
            return exits.OK
        if missing and counts_required:
            print("play: " + ", ".join(f"{player.pubs[t].topic_name} has "
                                       f"{player.pubs[t].get_subscription_count()} of {counts[t]} "
                                       "subscribers" for t in missing)
                  + f" after {opts.wait_for_subscribers:g} s; nothing played", file=sys.stderr)
            return exits.FAILED
        if missing:
            LOG.warning(f"no subscriber matched within {opts.wait_for_subscribers} s on "
                        f"{', '.join(player.pubs[t].topic_name for t in missing)}; playing anyway")
    if opts.delay > 0:
        player.stop.wait(opts.delay)
    print(f"PLAYING {opts.bag} ({len(player.pubs)} topics)", flush=True)
    w = opts.wait_for_all_acked
    unacked = player.run(None if w < 0 else w / 1000.0)
    LOG.info(f"published {player.published} messages from {opts.bag} "
             f"(read-ahead queue {opts.read_ahead}, at most {player.max_queued} waiting); "
             f"at most {player.late_max * 1e3:.1f} ms behind the recorded timing"
             + (f" ({player.late_at:.3f} s into the bag)" if player.late_at is not None else ""))
    summary("capsule_player", published=player.published, late_max=player.late_max, late_at=player.late_at)
    problems = player.contents.problems or player.reader.contents.problems
    if problems:
        print(f"play: {opts.bag} is damaged: " + "; ".join(problems), file=sys.stderr)
        return exits.FAILED
    if unacked:
        print(f"play: not every subscriber acknowledged every message within {w / 1000:g} s on "
              f"{', '.join(unacked)}: they may not have it all", file=sys.stderr)
        return exits.FAILED
    return exits.OK
