"""The simulator's outgoing messages built from a chunk: the batch, the per-sample states and
the hybrid events (docs/ros-graph.md). No node, no publishing: sim_node.py publishes them."""
from __future__ import annotations

import array

import numpy as np
from capsule_msgs.msg import CapsuleState, CapsuleStateBatch, HybridEvent, HybridEventArray

from capsule_graph.ros_time import set_stamp, to_time as stamp
from .sim_runner import Chunk

FRAME_ID = "intestine"
FLOAT_FIELDS = ("t", "x_m", "v_m", "x_c", "v_c", "x_r", "v_r", "f_e", "f_i", "f_b", "f_f",
                "amplitude", "frequency", "phase")


def _f64(a: np.ndarray) -> array.array:
    out = array.array("d")
    out.frombytes(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return out


def batch_msg(chunk: Chunk, dt: float) -> CapsuleStateBatch:
    seg = chunk.seg
    m = CapsuleStateBatch()
    m.header.stamp = stamp(float(seg.t[0]) if len(seg.t) else chunk.t1)
    m.header.frame_id = FRAME_ID
    m.batch_seq = chunk.batch_seq
    m.first_seq = int(seg.seq[0]) if len(seg.seq) else 0
    m.dt = dt
    for name in FLOAT_FIELDS:
        setattr(m, name, _f64(getattr(seg, name)))
    m.mode = array.array("B", seg.mode.astype(np.uint8).tobytes())
    m.fold_contact = seg.fold_contact.tolist()
    return m


STATE_FIELDS = ("x_c", "v_c", "x_r", "v_r", "x_m", "v_m", "f_e", "f_i", "f_b", "f_f", "amplitude",
                "frequency", "phase")


class StateWriter:
    """Per-sample CapsuleState messages of one chunk. One message object is refilled for each
    sample (publish() serializes at once), from plain Python lists taken once per chunk:
    building a message from numpy scalars costs ~30 times more."""

    def __init__(self) -> None:
        self.msg = CapsuleState()
        self.msg.header.frame_id = FRAME_ID
        self.cols: dict[str, list] = {}

    def load(self, seg, idx: np.ndarray) -> None:
        self.cols = {f: getattr(seg, f)[idx].tolist() for f in (*STATE_FIELDS, "t")}
        self.cols["mode"] = seg.mode[idx].tolist()
        self.cols["fold_contact"] = seg.fold_contact[idx].tolist()

    def fill(self, k: int, seq: int) -> CapsuleState:
        m, c = self.msg, self.cols
        set_stamp(m.header.stamp, c["t"][k])
        m.seq = seq
        for f in STATE_FIELDS:
            setattr(m, f, c[f][k])
        m.mode = c["mode"][k]
        m.fold_contact = c["fold_contact"][k]
        return m


def events_msg(chunk: Chunk) -> HybridEventArray:
    m = HybridEventArray()
    m.header.stamp = stamp(chunk.t1)
    m.header.frame_id = FRAME_ID
    m.batch_seq = chunk.batch_seq
    ev = chunk.seg.events
    cols = {n: ev[n].tolist() for n in ev.dtype.names}
    out = []
    for k in range(len(ev)):
        e = HybridEvent()
        t = cols["t"][k]
        set_stamp(e.header.stamp, t)
        e.header.frame_id = FRAME_ID
        e.seq = chunk.first_event_seq + k
        e.kind = cols["kind"][k]
        e.t, e.x_c, e.v_c, e.x_r, e.v_r = t, cols["x_c"][k], cols["v_c"][k], cols["x_r"][k], cols["v_r"][k]
        e.mode_before, e.mode_after = cols["mode_before"][k], cols["mode_after"][k]
        out.append(e)
    m.events = out
    return m
