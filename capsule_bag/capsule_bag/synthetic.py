"""A synthetic producer of the suite's topics, for tests and benchmarks of recording.

It is not the simulator: the values are closed-form functions of the sample index (so a test
can recompute every field it reads back), shaped like a run that meets a fold: cruise,
contact with the fold, crossing, crossed. Topics (all RELIABLE, KEEP_ALL):

  /capsule/state        capsule_msgs/msg/CapsuleState       every `decimate`-th sample
  /capsule/state_batch  capsule_msgs/msg/CapsuleStateBatch  `batch` samples per message
  /capsule/events       capsule_msgs/msg/HybridEventArray   one per batch, fold contact events
  /controller/status    capsule_msgs/msg/ControllerStatus   every 100 ms of model time
  /coil/command         capsule_msgs/msg/ExcitationCommand  every 100 ms of model time

    python -m capsule_bag.synthetic --duration 2 [--rate-factor 1 | --fast] [--wait-subs 1]

It waits (bounded) for `--wait-subs` subscribers on every topic before the first message, and
before exiting until every message is acknowledged, so a lossless subscriber gets everything.
"""
from __future__ import annotations

import argparse
import array
import sys
import time

import numpy as np
from capsule_graph import exits
from capsule_graph import topics as T
from capsule_graph.ros_time import set_stamp

DT = 1e-4                 # sample spacing [s]
FOLD = (0.5, 0.8)         # fold contact interval of model time [s]
PHASES = [(0.0, 1, "cruise"), (0.5, 2, "engaged"), (0.6, 3, "crossing"), (0.8, 4, "crossed")]
# the suite topics a synthetic run publishes (no driver: no /coil/status, /coil/applied; no /clock)
TOPICS = tuple(t.name for t in (T.STATE, T.STATE_BATCH, T.EVENTS, T.CONTROLLER_STATUS, T.COIL_COMMAND))
FIELDS = ("x_m", "v_m", "x_c", "v_c", "x_r", "v_r", "f_e", "f_i", "f_b", "f_f",
          "amplitude", "frequency", "phase")


def samples(i: np.ndarray) -> dict[str, np.ndarray]:
    """Every CapsuleState field of samples with indices `i` (closed form)."""
    i = np.asarray(i, dtype=np.int64)
    t = i * DT
    f = np.where(t < 0.6, 20.0, 30.0)
    a = np.where(t < 0.6, 0.5, 0.8)
    v_c = np.where((t >= FOLD[0]) & (t < FOLD[1]), 2e-4, 1e-3) + 1e-4 * np.sin(40 * np.pi * t)
    x_c = 1e-3 * t + 1e-5 * np.sin(3 * t)
    x_r = 1e-3 * np.sin(2 * np.pi * f * t)
    v_r = 2 * np.pi * f * 1e-3 * np.cos(2 * np.pi * f * t)
    phase = np.mod(2 * np.pi * f * t, 2 * np.pi)
    out = {"t": t, "x_m": x_c + x_r, "v_m": v_c + v_r, "x_c": x_c, "v_c": v_c, "x_r": x_r,
           "v_r": v_r, "f_e": a * np.sin(phase), "f_i": -0.1 * x_r, "f_b": -0.01 * t,
           "f_f": -0.02 * np.sign(v_c), "amplitude": a, "frequency": f, "phase": phase}
    out["mode"] = (np.where(x_r > 5e-4, 6, 0) + np.where(v_c > 0, 2, 0)).astype(np.uint8)
    out["fold_contact"] = (t >= FOLD[0]) & (t < FOLD[1])
    return out


def phase_at(t: float) -> tuple[int, str]:
    ph = PHASES[0]
    for p in PHASES:
        if t >= p[0]:
            ph = p
    return ph[1], ph[2]


def _stamp(msg_header, t: float) -> None:
    set_stamp(msg_header.stamp, t)


TYPES = {t: T.SUITE_TOPICS[t] for t in TOPICS}


def cdr_messages(duration: float, batch: int = 100, decimate: int = 10,
                 topics=TOPICS, t0_ns: int = 1_000_000_000_000):
    """The producer's messages without ROS: (topic, type, log_time [ns], CDR bytes), log time
    = t0_ns + model time. Serialized by rosbags from the installed .msg definitions."""
    from . import msgdefs
    from .loader import typestore_for
    ts = typestore_for({TYPES[t]: msgdefs.full_text(TYPES[t]) for t in topics})
    types = ts.types

    def header(t: float, frame: str = "intestine"):
        ns = int(round(t * 1e9))
        return types["std_msgs/msg/Header"](
            stamp=types["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000,
                                                   nanosec=ns % 1_000_000_000),
            frame_id=frame)

    def out(topic, t, msg):
        return topic, TYPES[topic], t0_ns + int(round(t * 1e9)), \
            bytes(ts.serialize_cdr(msg, TYPES[topic]))

    n_total = int(round(duration / DT))
    ev_seq = 0
    for b, start in enumerate(range(0, n_total, batch)):
        idx = np.arange(start, min(start + batch, n_total))
        s = samples(idx)
        t0 = float(s["t"][0])
        if T.STATE_BATCH.name in topics:
            yield out(T.STATE_BATCH.name, t0, types[TYPES[T.STATE_BATCH.name]](
                header=header(t0), batch_seq=b, first_seq=int(idx[0]), dt=DT,
                **{k: s[k] for k in ("t", *FIELDS, "mode", "fold_contact")}))
        if T.STATE.name in topics:
            for k in np.nonzero(idx % decimate == 0)[0]:
                tk = float(s["t"][k])
                yield out(T.STATE.name, tk, types[TYPES[T.STATE.name]](
                    header=header(tk), seq=int(idx[k]) // decimate,
                    **{f: float(s[f][k]) for f in FIELDS}, mode=int(s["mode"][k]),
                    fold_contact=bool(s["fold_contact"][k])))
        if T.EVENTS.name in topics:
            before = samples(idx - 1)
            events = []
            for k in np.nonzero(s["fold_contact"] != before["fold_contact"])[0]:
                tk = float(s["t"][k])
                events.append(types["capsule_msgs/msg/HybridEvent"](
                    header=header(tk), seq=ev_seq, kind=8 if s["fold_contact"][k] else 9, t=tk,
                    x_c=float(s["x_c"][k]), v_c=float(s["v_c"][k]), x_r=float(s["x_r"][k]),
                    v_r=float(s["v_r"][k]), mode_before=int(before["mode"][k]),
                    mode_after=int(s["mode"][k])))
                ev_seq += 1
            te = float(s["t"][-1])
            yield out(T.EVENTS.name, te, types[TYPES[T.EVENTS.name]](
                header=header(te, ""), batch_seq=b, events=events))
        for k in np.nonzero(idx % 1000 == 0)[0]:
            tk = float(s["t"][k])
            n_slow = int(idx[k]) // 1000   # one controller status and one command per 100 ms
            if T.CONTROLLER_STATUS.name in topics:
                ph, label = phase_at(tk)
                yield out(T.CONTROLLER_STATUS.name, tk, types[TYPES[T.CONTROLLER_STATUS.name]](
                    header=header(tk, ""), seq=n_slow, phase=ph, phase_label=label, x_c=float(s["x_c"][k]),
                    v_avg=1e-3, fold_position=0.5e-3, folds_crossed=0,
                    commanded_amplitude=float(s["amplitude"][k]),
                    commanded_frequency=float(s["frequency"][k]), time_in_phase=0.0,
                    boost_time_used=0.0, crossing_probability=float("nan"),
                    crossing_probability_lower=float("nan"), message=""))
            if T.COIL_COMMAND.name in topics:
                yield out(T.COIL_COMMAND.name, tk, types[TYPES[T.COIL_COMMAND.name]](
                    header=header(tk, ""), seq=n_slow, amplitude=float(s["amplitude"][k]),
                    frequency=float(s["frequency"][k]), ramp_time=0.0, start_phase=-1.0, burst_time=0.0))


def write_bag(path, duration: float, topics=TOPICS, **writer_kw):
    """Write the producer's messages into a bag without ROS; returns the closed BagWriter."""
    from .writer import BagWriter
    w = BagWriter(path, **writer_kw)
    for t in topics:
        w.add_topic(t, TYPES[t])
    for topic, _typ, log_time, data in cdr_messages(duration, topics=topics):
        w.write(topic, log_time, data)
        w.tick()
    w.close()
    return w


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="capsule_bag.synthetic")
    p.add_argument("--duration", type=float, default=1.0, help="model time [s]")
    p.add_argument("--batch", type=int, default=100, help="samples per batch message")
    p.add_argument("--decimate", type=int, default=10, help="every n-th sample as CapsuleState")
    p.add_argument("--rate-factor", type=float, default=1.0, help="model time / wall time")
    p.add_argument("--fast", action="store_true", help="no pacing")
    p.add_argument("--topics", nargs="+", default=list(TOPICS))
    p.add_argument("--wait-subs", type=int, default=1,
                   help="subscribers each topic needs before publishing starts")
    p.add_argument("--wait-timeout", type=float, default=30.0)
    p.add_argument("--realtime", action="store_true",
                   help="SCHED_FIFO (if permitted): publish on time on a loaded machine")
    a = p.parse_args(argv)
    if a.realtime:
        from .recorder import realtime_scheduling
        why = realtime_scheduling(10)
        if why:
            print(f"synthetic: --realtime not applied ({why})", file=sys.stderr)

    import rclpy
    from rclpy.duration import Duration
    from capsule_graph import qos as profiles
    from capsule_msgs.msg import (CapsuleState, CapsuleStateBatch, ControllerStatus,
                                  ExcitationCommand, HybridEvent, HybridEventArray)

    from capsule_graph.handshake import wait_for_subscribers

    from .recorder import message_class
    types = {t: message_class(TYPES[t]) for t in TOPICS}
    rclpy.init()
    node = rclpy.create_node("synthetic_producer")
    qos = profiles.LOSSLESS
    pubs = {t: node.create_publisher(types[t], t, qos) for t in a.topics}
    # an executor for the node's services (parameters), as any node has; publishing is ours
    from rclpy.executors import SingleThreadedExecutor
    import threading
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    spinner = threading.Thread(target=ex.spin, daemon=True)
    spinner.start()
    try:
        missing = wait_for_subscribers(pubs.values(), a.wait_subs, a.wait_timeout)
        if missing:
            print(f"synthetic: no subscriber on {missing} within {a.wait_timeout} s",
                  file=sys.stderr, flush=True)
            return exits.FAILED
        print("PRODUCING", flush=True)
        n_total = int(round(a.duration / DT))
        counts = dict.fromkeys(pubs, 0)
        ev_seq = 0
        t_wall0 = time.perf_counter()
        for b, start in enumerate(range(0, n_total, a.batch)):
            idx = np.arange(start, min(start + a.batch, n_total))
            s = samples(idx)
            t0 = float(s["t"][0])
            if not a.fast:
                delay = t_wall0 + t0 / a.rate_factor - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
            if T.STATE_BATCH.name in pubs:
                m = CapsuleStateBatch()
                _stamp(m.header, t0)
                m.header.frame_id = "intestine"
                m.batch_seq, m.first_seq, m.dt = b, int(idx[0]), DT
                m.t = array.array("d", s["t"])
                for f in FIELDS:
                    setattr(m, f, array.array("d", s[f]))
                m.mode = array.array("B", s["mode"])
                m.fold_contact = s["fold_contact"].tolist()
                pubs[T.STATE_BATCH.name].publish(m)
                counts[T.STATE_BATCH.name] += 1
            if T.STATE.name in pubs:
                for k in np.nonzero(idx % a.decimate == 0)[0]:
                    m = CapsuleState()
                    _stamp(m.header, float(s["t"][k]))
                    m.header.frame_id = "intestine"
                    m.seq = int(idx[k]) // a.decimate
                    for f in FIELDS:
                        setattr(m, f, float(s[f][k]))
                    m.mode = int(s["mode"][k])
                    m.fold_contact = bool(s["fold_contact"][k])
                    pubs[T.STATE.name].publish(m)
                    counts[T.STATE.name] += 1
            if T.EVENTS.name in pubs:
                m = HybridEventArray()
                _stamp(m.header, float(s["t"][-1]))
                m.batch_seq = b
                fc = s["fold_contact"]
                before = samples(idx - 1)
                for k in np.nonzero(fc != before["fold_contact"])[0]:
                    e = HybridEvent()
                    _stamp(e.header, float(s["t"][k]))
                    e.seq = ev_seq
                    ev_seq += 1
                    e.kind = HybridEvent.FOLD_CONTACT_BEGIN if fc[k] else \
                        HybridEvent.FOLD_CONTACT_END
                    e.t = float(s["t"][k])
                    e.x_c, e.v_c = float(s["x_c"][k]), float(s["v_c"][k])
                    e.x_r, e.v_r = float(s["x_r"][k]), float(s["v_r"][k])
                    e.mode_before, e.mode_after = int(before["mode"][k]), int(s["mode"][k])
                    m.events.append(e)
                pubs[T.EVENTS.name].publish(m)
                counts[T.EVENTS.name] += 1
            tenth = np.nonzero(idx % 1000 == 0)[0]          # every 0.1 s of model time
            for k in tenth:
                t = float(s["t"][k])
                if T.CONTROLLER_STATUS.name in pubs:
                    m = ControllerStatus()
                    _stamp(m.header, t)
                    m.phase, m.phase_label = phase_at(t)
                    m.x_c, m.v_avg = float(s["x_c"][k]), 1e-3
                    m.fold_position = 0.5e-3
                    m.commanded_amplitude = float(s["amplitude"][k])
                    m.commanded_frequency = float(s["frequency"][k])
                    m.seq = counts[T.CONTROLLER_STATUS.name]     # 0, 1, 2, ... as the controller's
                    pubs[T.CONTROLLER_STATUS.name].publish(m)
                    counts[T.CONTROLLER_STATUS.name] += 1
                if T.COIL_COMMAND.name in pubs:
                    m = ExcitationCommand()
                    _stamp(m.header, t)
                    m.amplitude = float(s["amplitude"][k])
                    m.frequency = float(s["frequency"][k])
                    m.seq = counts[T.COIL_COMMAND.name]
                    pubs[T.COIL_COMMAND.name].publish(m)
                    counts[T.COIL_COMMAND.name] += 1
        acked = all(p.wait_for_all_acked(Duration(seconds=30)) for p in pubs.values())
        for t, c in counts.items():
            print(f"PUBLISHED {t} {c}", flush=True)
        print(f"DONE acked={acked} wall={time.perf_counter() - t_wall0:.3f}", flush=True)
        return exits.OK if acked else exits.FAILED
    except KeyboardInterrupt:
        return exits.INTERRUPTED
    finally:
        ex.shutdown(timeout_sec=1)
        spinner.join(timeout=2)
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
