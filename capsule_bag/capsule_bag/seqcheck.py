"""Loss check: read sequence fields straight from CDR bytes and find gaps.

The suite's messages carry consecutive counters (CapsuleState.seq, HybridEvent.seq,
CapsuleStateBatch.batch_seq/first_seq with len(t) samples, HybridEventArray.batch_seq). Reading
those few leading fields costs microseconds without decoding the message, so the recorder checks
every message as it writes it and `info` re-checks any file (even a crashed one) the same way.
"""
from __future__ import annotations

import json
import struct
from dataclasses import dataclass, field

from . import msgdefs

SEQ_FIELDS = ("seq", "batch_seq", "first_seq")
_SIZES = {"bool": 1, "byte": 1, "char": 1, "int8": 1, "uint8": 1, "int16": 2, "uint16": 2,
          "int32": 4, "uint32": 4, "int64": 8, "uint64": 8, "float32": 4, "float64": 8}
_FMT = {"bool": "?", "byte": "B", "char": "B", "int8": "b", "uint8": "B", "int16": "h",
        "uint16": "H", "int32": "i", "uint32": "I", "int64": "q", "uint64": "Q",
        "float32": "f", "float64": "d"}


@dataclass(frozen=True)
class SeqLayout:
    """Leading CDR fields of a type, up to the first sequence (whose length is read)."""
    steps: tuple            # ("header",) | ("time",) | ("prim", type, name) | ("seqlen", name)

    @property
    def useful(self) -> bool:
        return bool(self.steps)


def layout_for(schema_name: str, schema_text: str) -> SeqLayout:
    """Layout of the leading fields of `schema_name`, from its rosbag2 schema text: up to the
    last sequence field (and, for batches, the length of the first array). The fields come from
    rosbags' `.msg` parser, the one the loader's typestore uses."""
    from rosbags.typesys import get_types_from_msg
    from rosbags.typesys.base import Nodetype
    name = msgdefs.normalize(schema_name)
    root = msgdefs.parse_full_text(schema_name, schema_text)[name]
    steps: list[tuple] = []
    for fname, (kind, desc) in get_types_from_msg(root, name)[name][1]:
        if kind == Nodetype.NAME and desc == "std_msgs/msg/Header":
            steps.append(("header",))
        elif kind == Nodetype.NAME and desc == "builtin_interfaces/msg/Time":
            steps.append(("time",))
        elif kind == Nodetype.BASE and desc[0] in _SIZES:
            steps.append(("prim", desc[0], fname))
        elif kind == Nodetype.SEQUENCE and desc[0][0] == Nodetype.BASE \
                and desc[0][1][0] in _SIZES:
            steps.append(("seqlen", fname))
            break
        else:
            break
    useful = [i for i, st in enumerate(steps) if st[0] == "prim" and st[2] in SEQ_FIELDS]
    if not useful:
        return SeqLayout(())
    last = useful[-1]
    if any(st[0] == "prim" and st[2] == "first_seq" for st in steps) and steps[-1][0] == "seqlen":
        last = len(steps) - 1
    return SeqLayout(tuple(steps[:last + 1]))


def _plan(layout: SeqLayout, data: bytes) -> tuple[list, int | None]:
    """Where each wanted field sits in this message: [(name, struct format, offset)], and the
    offset of the header's string length (None if no header). Depends only on the encoding
    and the header string's length, so it is computed once per such pair."""
    rep = data[1]
    e = "<" if rep & 1 else ">"
    maxalign = 4 if rep >= 6 else 8   # XCDR2 caps alignment at 4
    pos = 4
    out: list = []
    hdr = None

    def align(n: int) -> None:
        nonlocal pos
        pos += (-(pos - 4)) % min(n, maxalign)

    for step in layout.steps:
        kind = step[0]
        if kind in ("header", "time"):
            align(4)
            pos += 8
            if kind == "header":
                hdr = pos
                (n,) = struct.unpack_from(e + "I", data, pos)
                pos += 4 + n
        elif kind == "prim":
            size = _SIZES[step[1]]
            align(size)
            if step[2] in SEQ_FIELDS:
                out.append((step[2], e + _FMT[step[1]], pos))
            pos += size
        else:
            align(4)
            out.append(("n", e + "I", pos))
    return out, hdr


_PLANS: dict = {}


def read_leading(layout: SeqLayout, data: bytes) -> dict[str, int]:
    """Values of the sequence fields (and `n` = length of the first array) of one message."""
    # Why not rosbags' deserialize_cdr (issue 16): this runs on every message the recorder
    # writes. `bench/bag_readers.py` on a demo bag: 0.9-1.2 M msgs/s here against rosbags'
    # 17.8 k (HybridEventArray) to 400 k (ExcitationCommand) msgs/s, 2.2-67x (5.9x on
    # CapsuleState); both give the same counters on every message of that bag.
    key = (layout, data[1])
    first = _PLANS.get(key)
    if first is None:
        first = _PLANS[key] = _plan(layout, data)
    plan, hdr = first
    if hdr is not None:
        fmt = "<I" if data[1] & 1 else ">I"
        k2 = (layout, data[1], struct.unpack_from(fmt, data, hdr)[0])
        plan = _PLANS.get(k2)
        if plan is None:
            plan = _PLANS[k2] = _plan(layout, data)[0]
    return {name: struct.unpack_from(fmt, data, pos)[0] for name, fmt, pos in plan}


@dataclass
class TopicSeq:
    """Running check of one topic's counters."""
    count: int = 0
    first: dict = field(default_factory=dict)
    last: dict = field(default_factory=dict)
    gaps: list = field(default_factory=list)       # [field, after, next] where next > after+1
    restarts: int = 0                               # counter back to 0 (simulator reset)
    samples: int = 0                                # batched samples (sum of n)
    _next_first_seq: int | None = None

    def add(self, v: dict[str, int]) -> None:
        self.count += 1
        for f in SEQ_FIELDS:
            if f not in v:
                continue
            x = v[f]
            if f not in self.first:
                self.first[f] = x
            elif f == "first_seq":
                pass                                # checked by tiling below
            elif x == 0 and self.last[f] != 0:
                self.restarts += 1
            elif x != self.last[f] + 1:
                self.gaps.append([f, self.last[f], x])
            self.last[f] = x
        if "first_seq" in v and "n" in v:
            if self._next_first_seq is not None and v["first_seq"] != self._next_first_seq \
                    and v["first_seq"] != 0:
                self.gaps.append(["first_seq", self._next_first_seq - 1, v["first_seq"]])
            self._next_first_seq = v["first_seq"] + v["n"]
            self.samples += v["n"]

    @property
    def late_start(self) -> bool:
        """The first recorded message is not its publisher's first (counters start at 0):
        the recorder was matched late, what came before is not in the file."""
        return any(v != 0 for v in self.first.values())

    def summary(self) -> dict:
        return {"count": self.count, "first": self.first, "last": self.last,
                "gaps": self.gaps, "restarts": self.restarts, "samples": self.samples,
                "late_start": self.late_start}


class SeqChecker:
    """Per-topic sequence checks for every topic whose type has a counter."""

    def __init__(self) -> None:
        self._layouts: dict[str, SeqLayout | None] = {}
        self.topics: dict[str, TopicSeq] = {}

    def add_topic(self, topic: str, schema_name: str, schema_text: str) -> None:
        try:
            lay = layout_for(schema_name, schema_text)
        except Exception:   # unparsable schema: no check, never a recording failure
            lay = None
        self._layouts[topic] = lay if lay is not None and lay.useful else None
        if self._layouts[topic] is not None:
            self.topics.setdefault(topic, TopicSeq())

    def add(self, topic: str, data: bytes) -> None:
        lay = self._layouts.get(topic)
        if lay is None:
            return
        try:
            v = read_leading(lay, data)
        except struct.error:
            return
        self.topics[topic].add(v)

    def summary(self) -> dict[str, dict]:
        return {t: s.summary() for t, s in self.topics.items()}

    def metadata(self) -> dict[str, str]:
        """As an MCAP metadata record: topic -> JSON."""
        return {t: json.dumps(s) for t, s in self.summary().items()}
