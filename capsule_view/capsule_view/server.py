"""The Foxglove WebSocket server of the view: channels, the bag player, the live bridge.

Channels (what a Foxglove client is offered):
  /view/scene       foxglove.SceneUpdate (protobuf): capsule, magnet, stops/spring, forces, text
                    at most `scene_rate` per second of wall time (default 60); live, also at
                    most `scene_rate` per second of model time
  /view/intestine   foxglove.SceneUpdate: wall and folds (static; re-sent every second)
  /view/tf          foxglove.FrameTransform intestine -> capsule (for a camera that follows)
  /view/state       JSON: x_c, v_c, x_r, f_e, f_b, mode, A, f ... every 1/plot_rate of model time
  /view/controller  JSON: the controller's phase, commanded A and f
Live only, forwarded as recorded on the graph (ros2msg schemas, CDR, as a ROS bridge would):
  /controller/status, /coil/status, /coil/command, /capsule/events at their own rate, and
  /capsule/state at most `scene_rate` per second.

Message log times are model time [ns] (the suite's stamps), so the app's timeline is the
run's. Decimation is for display only: the view subscribes BEST_EFFORT and never slows a
publisher or a recorder (it is an observer).
"""
from __future__ import annotations

import errno
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from capsule_graph import topics as T
from capsule_model.params import CapsuleParams

from . import scene as sc
from .folds import FoldShape
from .subprotocol import FrontDoor

STATE_FIELDS = ("t", "x_c", "v_c", "x_r", "f_e", "f_b", "f_i", "amplitude", "frequency",
                "mode", "fold_contact")


class PortInUse(RuntimeError):
    pass


@dataclass
class Geometry:
    folds: list[FoldShape] = field(default_factory=list)
    cp: CapsuleParams = field(default_factory=CapsuleParams)
    source: str = "none"


class Channels:
    """The view's channels on one foxglove server."""

    def __init__(self, port: int, host: str = "127.0.0.1", *, name: str = "capsule view",
                 playback_range: tuple[int, int] | None = None,
                 on_playback: Callable | None = None, on_subscribe: Callable | None = None) -> None:
        import foxglove
        from foxglove.channels import FrameTransformChannel, SceneUpdateChannel
        from foxglove.websocket import Capability, ServerListener

        self.ctx = foxglove.Context()

        class Listener(ServerListener):
            def on_subscribe(self, client, channel) -> None:
                if on_subscribe is not None:
                    on_subscribe(channel.topic)

            def on_playback_control_request(self, req):
                return on_playback(req) if on_playback is not None else None

        caps = [Capability.Time]
        # Clients connect to the front door (host, port), which forwards to the SDK's server on
        # an ephemeral loopback port: the SDK accepts only the newer subprotocol name.
        self.server = foxglove.start_server(
            name=name, host="127.0.0.1", port=0, capabilities=caps, server_listener=Listener(),
            context=self.ctx, playback_time_range=playback_range)
        try:
            self.door = FrontDoor(host, port, self.server.port)
        except OSError as exc:
            self.server.stop()
            if exc.errno == errno.EADDRINUSE:
                raise PortInUse(f"port {port} on {host} is in use") from None
            raise
        self.port = self.door.port
        # The SDK's server object refuses a call made while `stop` runs in another thread
        # ("RuntimeError: Already mutably borrowed": its stop borrows it mutably and waits for
        # the clients with the GIL released), so every call goes through this lock, and none
        # after the stop.
        self._server_lock = threading.Lock()
        self._stopped = False
        self.scene = SceneUpdateChannel("/view/scene", context=self.ctx)
        self.intestine = SceneUpdateChannel("/view/intestine", context=self.ctx)
        self.tf = FrameTransformChannel("/view/tf", context=self.ctx)
        self.state = foxglove.Channel("/view/state", schema=sc.PLOT_SCHEMA, context=self.ctx)
        self.controller = foxglove.Channel("/view/controller", schema=sc.CONTROLLER_SCHEMA,
                                           context=self.ctx)
        self.counts: dict[str, int] = {}

    def cdr_channel(self, topic: str, type_name: str):
        import foxglove
        from capsule_bag import msgdefs
        schema = foxglove.Schema(name=type_name, encoding="ros2msg",
                                 data=msgdefs.full_text(type_name).encode())
        return foxglove.Channel(topic, schema=schema, message_encoding="cdr", context=self.ctx)

    def _count(self, topic: str) -> None:
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def log_scene(self, sample: dict, geom: Geometry, phase: str, commanded) -> None:
        t_ns = int(round(float(sample["t"]) * 1e9))
        self.scene.log(sc.to_sdk(sc.capsule_scene(sample, geom.cp, controller_phase=phase,
                                                  commanded=commanded)), log_time=t_ns)
        self.tf.log(sc.transform_to_sdk(sc.capsule_transform(sample, geom.cp)), log_time=t_ns)
        self._count("/view/scene")

    def log_intestine(self, geom: Geometry, x_lo: float, x_hi: float, t: float) -> None:
        lo, hi = sc.wall_range(geom.folds, x_lo, x_hi)
        self.intestine.log(sc.to_sdk(sc.intestine_scene(geom.folds, lo, hi, t)),
                           log_time=int(round(t * 1e9)))

    def log_plot(self, sample: dict) -> None:
        row = sc.plot_row(sample)
        self.state.log(row, log_time=sc.stamp_ns(row["timestamp"]))
        self._count("/view/state")

    def log_controller(self, t: float, st: dict) -> None:
        self.controller.log(sc.controller_row(t, st), log_time=int(round(t * 1e9)))

    def time(self, t_ns: int) -> None:
        with self._server_lock:
            if not self._stopped:
                self.server.broadcast_time(int(t_ns))

    def playback_state(self, state) -> None:
        with self._server_lock:
            if not self._stopped:
                self.server.broadcast_playback_state(state)

    def stop(self) -> None:
        with self._server_lock:
            if self._stopped:
                return
            self._stopped = True
            self.server.stop()
        self.door.stop()


def _row(cols: dict[str, np.ndarray], i: int) -> dict:
    return {k: cols[k][i].item() for k in STATE_FIELDS if k in cols}


# --- recorded runs ------------------------------------------------------------------------

class BagPlayer:
    """Plays a loaded run through `Channels` on the wall clock, with Foxglove's playback
    control (play, pause, speed, seek)."""

    def __init__(self, run, geom: Geometry, *, port: int, scene_rate: float = 60.0,
                 plot_rate: float = 500.0, rate: float = 1.0, paused: bool = False,
                 loop: bool = False) -> None:
        batch = run.get(T.STATE_BATCH.name)
        if batch is None or not len(batch.get("t", [])):
            raise ValueError("no /capsule/state_batch samples in the bag")
        self.cols = {k: np.asarray(batch[k]) for k in STATE_FIELDS if k in batch}
        for k in ("f_i", "amplitude", "frequency", "fold_contact"):
            self.cols.setdefault(k, np.zeros_like(self.cols["t"]))
        self.ts = np.round(self.cols["t"] * 1e9).astype(np.int64)
        dt = float(np.median(np.diff(self.cols["t"]))) if len(self.ts) > 1 else 1e-4
        step = max(1, int(round(1.0 / (plot_rate * dt))))
        self.plot_idx = np.arange(0, len(self.ts), step)
        ctl = run.get(T.CONTROLLER_STATUS.name)
        self.ctl: list[tuple[int, dict]] = []
        if ctl is not None and ctl.count:
            m = ctl.messages
            for j in range(ctl.count):
                st = {k: m[k][j].item() if hasattr(m[k][j], "item") else m[k][j]
                      for k in ("phase", "phase_label", "commanded_amplitude", "commanded_frequency",
                                "folds_crossed", "v_avg", "x_c")}
                self.ctl.append((int(round(float(m["stamp"][j]) * 1e9)), st))
        self.ctl_ts = np.array([c[0] for c in self.ctl], dtype=np.int64)
        self.geom = geom
        self.scene_rate = float(scene_rate)
        self.speed = float(rate)
        self.loop = loop
        self.start_ns, self.end_ns = int(self.ts[0]), int(self.ts[-1])
        self.cur = self.start_ns
        self.playing = False
        self.hold = True
        self.autostart = not paused
        self.lock = threading.Lock()
        self.want_static = threading.Event()
        self.want_frame = threading.Event()
        self.stop_flag = threading.Event()
        self.x_lo = float(self.cols["x_c"].min()) - 0.03
        self.x_hi = float(self.cols["x_c"].max()) + 0.01
        self.ch = Channels(port, playback_range=(self.start_ns, self.end_ns),
                           on_playback=self._on_playback, on_subscribe=self._on_subscribe)
        self.port = self.ch.port

    # callbacks from the server's threads: only flags and state under the lock
    def _on_subscribe(self, topic: str) -> None:
        self.want_static.set()
        self.want_frame.set()
        with self.lock:
            if self.autostart:
                self.autostart = False
                self.playing = True

    def _state(self, request_id: str | None, did_seek: bool):
        from foxglove.websocket import PlaybackState, PlaybackStatus
        status = (PlaybackStatus.Playing if self.playing else
                  PlaybackStatus.Ended if self.cur >= self.end_ns else PlaybackStatus.Paused)
        return PlaybackState(status=status, current_time=int(self.cur), playback_speed=self.speed,
                             did_seek=did_seek, request_id=request_id)

    def _on_playback(self, req):
        from foxglove.websocket import PlaybackCommand
        with self.lock:
            self.autostart = False
            did_seek = req.seek_time is not None
            if did_seek:
                self.cur = int(min(max(req.seek_time, self.start_ns), self.end_ns))
                self.hold = True            # the next frame shows the seek time exactly
                self.want_frame.set()
                self.want_static.set()
            if req.playback_speed and req.playback_speed > 0:
                self.speed = float(req.playback_speed)
            if req.playback_command == PlaybackCommand.Play:
                if self.cur >= self.end_ns:
                    self.cur = self.start_ns
                self.playing = True
            else:
                self.playing = False
            return self._state(req.request_id, did_seek)

    def _sample_at(self, t_ns: int) -> dict:
        i = max(0, int(np.searchsorted(self.ts, t_ns, side="right")) - 1)
        return _row(self.cols, i)

    def _ctl_at(self, t_ns: int):
        j = int(np.searchsorted(self.ctl_ts, t_ns, side="right")) - 1
        if j < 0:
            return "", None
        st = self.ctl[j][1]
        return st["phase_label"], (st["commanded_amplitude"], st["commanded_frequency"])

    def _emit_range(self, a: int, b: int) -> None:
        """Plot rows and controller rows with stamps in (a, b]."""
        ts = self.ts[self.plot_idx]
        lo, hi = np.searchsorted(ts, a, side="right"), np.searchsorted(ts, b, side="right")
        for i in self.plot_idx[lo:hi]:
            self.ch.log_plot(_row(self.cols, int(i)))
        lo, hi = np.searchsorted(self.ctl_ts, a, side="right"), np.searchsorted(self.ctl_ts, b, side="right")
        for j in range(lo, hi):
            self.ch.log_controller(self.ctl[j][0] * 1e-9, self.ctl[j][1])

    def _frame(self, t_ns: int) -> None:
        phase, cmd = self._ctl_at(t_ns)
        self.ch.log_scene(self._sample_at(t_ns), self.geom, phase, cmd)
        self.ch.time(t_ns)

    def run(self) -> None:
        period = 1.0 / self.scene_rate
        last_static = 0.0
        last_wall = time.monotonic()
        while not self.stop_flag.is_set():
            now = time.monotonic()
            wall_dt, last_wall = now - last_wall, now
            if self.want_static.is_set() or now - last_static >= 1.0:
                self.want_static.clear()
                self.ch.log_intestine(self.geom, self.x_lo, self.x_hi, self.start_ns * 1e-9)
                last_static = now
            ended = False
            with self.lock:
                a = self.cur
                if self.playing:
                    if self.hold:       # the first frame of a play or after a seek: t exactly
                        b = a
                        self.hold = False
                    else:
                        b = min(self.end_ns, a + int(wall_dt * self.speed * 1e9))
                    self.cur = b
                    if b >= self.end_ns:
                        if self.loop:
                            self.cur = self.start_ns
                        else:
                            self.playing = False
                            ended = True
                else:
                    b = a
                    self.hold = True
                frame = self.playing or ended or self.want_frame.is_set()
                self.want_frame.clear()
            if b > a:
                self._emit_range(a, b)
            if frame:
                self._frame(b)
            if ended:
                with self.lock:
                    state = self._state(None, False)
                self.ch.playback_state(state)
            self.stop_flag.wait(max(0.0, period - (time.monotonic() - now)))

    def stop(self, thread: threading.Thread | None = None) -> None:
        """Stop playing, then the server: the player thread (`thread`, if given) is joined
        first, so it never calls the server while it stops."""
        self.stop_flag.set()
        if thread is not None:
            thread.join(timeout=5)
        self.ch.stop()


# --- live: the bridge to the running suite ------------------------------------------------

# what the view takes from the suite (capsule_graph.topics), and which of them it forwards as CDR
LIVE_TOPICS = {t.name: t.type for t in (T.STATE_BATCH, T.STATE, T.EVENTS, T.CONTROLLER_STATUS, T.COIL_STATUS,
                                        T.COIL_COMMAND)}
FORWARDED = tuple(t.name for t in (T.STATE, T.EVENTS, T.CONTROLLER_STATUS, T.COIL_STATUS, T.COIL_COMMAND))


class LiveBridge:
    """Subscribes to the suite (BEST_EFFORT: never back-pressures a publisher) and serves
    scene, plots and the forwarded topics."""

    def __init__(self, geom: Geometry | None, *, port: int, scene_rate: float = 60.0,
                 plot_rate: float = 500.0, sim_node: str = "/capsule_sim", log=print) -> None:
        import rclpy
        from rclpy.node import Node
        from capsule_graph.qos import OBSERVER

        self.log = log
        self.geom = geom or Geometry()
        self.fixed_geom = geom is not None
        self.scene_rate = float(scene_rate)
        self.plot_rate = float(plot_rate)
        self.sim_node = sim_node
        self.lock = threading.Lock()
        self.latest: dict | None = None
        self.latest_new = False
        self.phase = ""
        self.commanded = None
        self.x_lo, self.x_hi = -0.03, 0.1
        self.want_static = threading.Event()
        self.stop_flag = threading.Event()
        self.last_state_fwd = 0.0
        self.ch = Channels(port, on_subscribe=lambda topic: self.want_static.set())
        self.port = self.ch.port
        self.fwd = {t: self.ch.cdr_channel(t, LIVE_TOPICS[t]) for t in FORWARDED}
        self.node = Node("capsule_view")
        self.param_node = Node("capsule_view_params")
        qos = OBSERVER
        from capsule_msgs.msg import (CapsuleState, CapsuleStateBatch, ControllerStatus)
        self._types = {T.STATE_BATCH.name: CapsuleStateBatch, T.STATE.name: CapsuleState,
                       T.CONTROLLER_STATUS.name: ControllerStatus}
        self._qos = qos
        self.subs: dict[str, object] = {}
        # Subscribe to a topic only once its publisher exists: a bring-up starts the recorder
        # before the simulator, so the view is never the subscriber a producer's
        # `required_subscribers` wait counts before the recorder.
        # (called from the spin loop, between spin_once calls: see cli.live_main)
        self.batches = 0
        self._rclpy = rclpy

    # --- callbacks (executor thread)
    def subscribe_published(self) -> None:
        import importlib
        for topic, tname in LIVE_TOPICS.items():
            if topic in self.subs or self.node.count_publishers(topic) == 0:
                continue
            pkg, _, typ = tname.split("/")
            cls = getattr(importlib.import_module(f"{pkg}.msg"), typ)
            self.subs[topic] = self.node.create_subscription(
                cls, topic, lambda data, topic=topic: self._on_raw(topic, data), self._qos, raw=True)

    def _on_raw(self, topic: str, data: bytes) -> None:
        from rclpy.serialization import deserialize_message
        try:
            if topic == T.STATE_BATCH.name:
                self._on_batch(deserialize_message(data, self._types[topic]))
                return
            if topic == T.STATE.name:
                now = time.monotonic()
                if now - self.last_state_fwd >= 1.0 / self.scene_rate:
                    self.last_state_fwd = now
                    msg = deserialize_message(data, self._types[topic])
                    self.fwd[topic].log(data, log_time=_stamp_ns(msg.header.stamp))
                    if self.batches == 0:        # no batches (nobody publishes them): use these
                        self._set_latest({k: getattr(msg, k) for k in STATE_FIELDS[1:]} |
                                         {"t": _stamp_ns(msg.header.stamp) * 1e-9})
                return
            if topic == T.CONTROLLER_STATUS.name:
                msg = deserialize_message(data, self._types[topic])
                t = _stamp_ns(msg.header.stamp) * 1e-9
                st = {k: getattr(msg, k) for k in ("phase", "phase_label", "commanded_amplitude",
                                                   "commanded_frequency", "folds_crossed", "v_avg", "x_c")}
                with self.lock:
                    self.phase = msg.phase_label
                    self.commanded = (msg.commanded_amplitude, msg.commanded_frequency)
                self.ch.log_controller(t, st)
                self.fwd[topic].log(data, log_time=int(t * 1e9))
                return
            self.fwd[topic].log(data)
        except Exception as exc:  # a display problem must never stop the bridge
            self.log(f"view: {topic}: {exc.__class__.__name__}: {exc}")

    def _on_batch(self, msg) -> None:
        self.batches += 1
        n = len(msg.t)
        if n == 0:
            return
        cols = {k: np.asarray(getattr(msg, k)) for k in STATE_FIELDS}
        step = max(1, int(round(1.0 / (self.plot_rate * msg.dt)))) if msg.dt > 0 else 1
        first = int(msg.first_seq)
        for i in range(n):
            if (first + i) % step == 0:
                self.ch.log_plot(_row(cols, i))
        self._set_latest(_row(cols, n - 1))

    def _set_latest(self, sample: dict) -> None:
        with self.lock:
            self.latest = sample
            self.latest_new = True
            if sample["x_c"] > self.x_hi - 0.02 or sample["x_c"] < self.x_lo + 0.02:
                self.x_hi = max(self.x_hi, sample["x_c"] + 0.1)
                self.x_lo = min(self.x_lo, sample["x_c"] - 0.05)
                self.want_static.set()

    # --- threads
    def _render(self) -> None:
        period = 1.0 / self.scene_rate
        last_static = 0.0
        last_t: float | None = None    # model time of the last scene sent
        while not self.stop_flag.is_set():
            now = time.monotonic()
            with self.lock:
                sample = self.latest if self.latest_new else None
                self.latest_new = False
                # at most scene_rate per second of model time too: a simulator slowed by a busy
                # CPU runs behind the wall clock, and a scene per wall period would then show
                # more scenes than model time allows (64.5 per model second seen at load 8)
                if sample is not None and last_t is not None and last_t <= sample["t"] < last_t + period - 1e-9:
                    self.latest_new, sample = True, None    # kept for a later tick
                phase, cmd = self.phase, self.commanded
                x_lo, x_hi = self.x_lo, self.x_hi
            try:
                if self.want_static.is_set() or now - last_static >= 1.0:
                    self.want_static.clear()
                    self.ch.log_intestine(self.geom, x_lo, x_hi, 0.0 if sample is None else sample["t"])
                    last_static = now
                if sample is not None:
                    self.ch.log_scene(sample, self.geom, phase, cmd)
                    self.ch.time(int(round(sample["t"] * 1e9)))
                    last_t = sample["t"]
            except Exception as exc:
                self.log(f"view: scene: {exc.__class__.__name__}: {exc}")
            self.stop_flag.wait(max(0.0, period - (time.monotonic() - now)))

    def _fetch_geometry(self) -> None:
        """The simulator's fold parameters, once it is up (retried every 0.5 s)."""
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python

        from . import folds as fm
        cli = self.param_node.create_client(GetParameters, f"{self.sim_node}/get_parameters")
        names = ["fold", "folds"] + [f"capsule.{f}" for f in ("R", "L", "g1", "g2")]
        while not self.stop_flag.is_set():
            if cli.wait_for_service(timeout_sec=0.5):
                fut = cli.call_async(GetParameters.Request(names=names))
                self._rclpy.spin_until_future_complete(self.param_node, fut, timeout_sec=2.0)
                if fut.done() and fut.result() is not None:
                    vals = {n: parameter_value_to_python(v) for n, v in zip(names, fut.result().values)}
                    vals = {k: v for k, v in vals.items() if v is not None}
                    try:
                        cp = fm.capsule_params(vals)
                        shapes = fm.from_parameters(vals, cp)
                    except Exception as exc:
                        self.log(f"view: cannot draw the simulator's folds ({exc}); wall drawn flat")
                        return
                    with self.lock:
                        self.geom = Geometry(shapes, cp, f"{self.sim_node} parameters")
                    self.want_static.set()
                    self.log(f"view: folds from {self.sim_node}: "
                             + (", ".join(f.label for f in shapes) or "none"))
                    return
            self.stop_flag.wait(0.5)

    def start(self) -> None:
        self.render_thread = threading.Thread(target=self._render, name="view-render", daemon=True)
        self.render_thread.start()
        if not self.fixed_geom:
            self.geom_thread = threading.Thread(target=self._fetch_geometry, name="view-params",
                                                daemon=True)
            self.geom_thread.start()

    def stop(self) -> None:
        self.stop_flag.set()
        self.render_thread.join(timeout=2)
        if getattr(self, "geom_thread", None) is not None:
            self.geom_thread.join(timeout=3)
        self.ch.stop()


def _stamp_ns(st) -> int:
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)
