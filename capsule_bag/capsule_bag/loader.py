"""Offline loading: a bag into numpy columns per topic, without ROS in the reading process.

Framing comes from `capsule_bag.reader` (mcap records, tolerant of truncation), decoding from
rosbags' CDR deserializer with the types taken from the file's own schemas, so a bag opens on a
laptop that has only numpy, mcap and rosbags.

    run = load("bags/demo")
    run["/capsule/state"]["x_c"]          # one value per message
    run["/capsule/state_batch"]["x_c"]    # one value per integrator sample (arrays concatenated)
    run["/capsule/state_batch"].messages["batch_seq"]   # one value per message
"""
from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import numpy as np

from . import msgdefs
from .reader import BagError, BagReader, BagWarning

__all__ = ["load", "Run", "Topic", "BagError", "BagWarning", "typestore_for"]


class Topic(dict):
    """Columns of one topic: name -> numpy array. Batched types (arrays of samples, or a
    sequence of sub-messages like HybridEventArray.events) give one row per sample, with the
    message's own scalar fields repeated on each of its rows; `messages` keeps one row per
    message. `log_time` [ns] is the recorder's receive time of each message."""

    def __init__(self, name: str, type_name: str) -> None:
        super().__init__()
        self.name = name
        self.type = type_name
        self.batched = False
        self.messages: dict[str, np.ndarray] = {}
        self.log_time = np.zeros(0, dtype=np.int64)

    @property
    def count(self) -> int:
        """Messages (not samples)."""
        return len(self.log_time)

    def __repr__(self) -> str:
        rows = len(next(iter(self.values()))) if self else 0
        kind = f"{rows} samples in {self.count} messages" if self.batched else f"{rows} messages"
        return f"<Topic {self.name} [{self.type}] {kind}: {', '.join(self)}>"


class Run(dict):
    """topic name -> Topic, plus the bag's metadata records and any problems reading it."""

    def __init__(self, path: Path) -> None:
        super().__init__()
        self.path = path
        self.metadata: dict[str, dict[str, str]] = {}
        self.problems: list[str] = []
        self.start_ns = 0
        self.end_ns = 0

    @property
    def complete(self) -> bool:
        return not self.problems


def typestore_for(schemas: dict[str, str]):
    """A rosbags typestore (Jazzy) with every type of `schemas` (name -> ros2msg schema text)
    registered from the text stored in the bag."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    add: dict = {}
    for name, text in schemas.items():
        for typ, body in msgdefs.parse_full_text(name, text).items():
            if typ not in ts.fielddefs and typ not in add:
                add.update(get_types_from_msg(body, typ))
    if add:
        ts.register(add)
    return ts


_FIELD_NAMES: dict[str, list[str]] = {}


def _names(obj) -> list[str]:
    """Field names of a rosbags message, in .msg order, constants left out."""
    t = obj.__msgtype__
    names = _FIELD_NAMES.get(t)
    if names is None:
        consts = {c[0] for c in getattr(obj, "_rosbags_consts", ())}
        names = [f.name for f in dataclasses.fields(obj)
                 if not f.name.startswith("__") and f.name not in consts
                 and "ClassVar" not in str(f.type)]
        _FIELD_NAMES[t] = names
    return names


def _flatten(obj, prefix: str, out: dict) -> None:
    for name in _names(obj):
        v = getattr(obj, name)
        key = prefix + name
        if dataclasses.is_dataclass(v):
            _flatten(v, key + ".", out)
        else:
            out[key] = v


def _sample_fields(flat: dict) -> tuple[list[str], str | None]:
    """Array fields that carry samples (numeric arrays of the first array's length), or the
    single sequence-of-messages field."""
    arrays = [k for k, v in flat.items() if isinstance(v, np.ndarray)]
    if arrays:
        n = len(flat[arrays[0]])
        return [k for k in arrays if len(flat[k]) == n], None
    seqs = [k for k, v in flat.items()
            if isinstance(v, list) and (not v or dataclasses.is_dataclass(v[0]))]
    return [], (seqs[0] if len(seqs) == 1 else None)


def _column(values: list):
    try:
        arr = np.asarray(values)
        if arr.dtype != object and arr.ndim == 1:
            return arr
    except (ValueError, TypeError):
        pass
    out = np.empty(len(values), dtype=object)
    out[:] = values
    return out


def _build(topic: Topic, decoded: list, log_times: list[int]) -> None:
    topic.log_time = np.asarray(log_times, dtype=np.int64)
    if not decoded:
        return
    flats = []
    for m in decoded:
        d: dict = {}
        _flatten(m, "", d)
        flats.append(d)
    arrays, seqfield = _sample_fields(flats[0])
    scalars = [k for k, v in flats[0].items()
               if k not in arrays and k != seqfield and not isinstance(v, (np.ndarray, list))]
    topic.messages = {k: _column([d[k] for d in flats]) for k in scalars}
    topic.messages["log_time"] = topic.log_time
    if "header.stamp.sec" in topic.messages:
        topic.messages["stamp"] = (topic.messages["header.stamp.sec"]
                                   + 1e-9 * topic.messages["header.stamp.nanosec"])
    if arrays or seqfield:
        topic.batched = True
        if arrays:
            per_msg = np.array([len(d[arrays[0]]) for d in flats], dtype=np.int64)
            for k in arrays:
                topic[k] = np.concatenate([np.asarray(d[k]) for d in flats])
        else:
            subs = [s for d in flats for s in d[seqfield]]
            per_msg = np.array([len(d[seqfield]) for d in flats], dtype=np.int64)
            rows: list[dict] = []
            for s in subs:
                r: dict = {}
                _flatten(s, "", r)
                rows.append(r)
            keys = list(rows[0]) if rows else []
            for k in keys:
                topic[k] = _column([r[k] for r in rows])
        for k, col in topic.messages.items():
            if k not in topic:
                topic[k] = np.repeat(col, per_msg)
        if "first_seq" in topic.messages and "seq" not in topic:
            starts = np.repeat(np.cumsum(per_msg) - per_msg, per_msg)
            topic["seq"] = (np.repeat(topic.messages["first_seq"], per_msg)
                            + (np.arange(per_msg.sum()) - starts)).astype(np.uint64)
    else:
        topic.update(topic.messages)


def load(path: str | Path, topics: list[str] | None = None, *, strict: bool = False) -> Run:
    """Load a bag (`.mcap` file or rosbag2 directory) into numpy columns per topic.

    Args:
        path: the bag.
        topics: only these topics (default: all).
        strict: raise BagError if the file is damaged, instead of loading what is readable
            (with a BagWarning and the reasons in `Run.problems`).

    Raises:
        BagError: missing file, not MCAP, or (strict) damaged.
    """
    reader = BagReader(path)
    run = Run(Path(path))
    wanted = set(topics) if topics else None
    raw: dict[str, tuple[list, list]] = {}
    for m in reader.messages(wanted):
        lst = raw.setdefault(m.topic, ([], []))
        lst[0].append(m.data)
        lst[1].append(m.log_time)
    c = reader.contents
    run.problems = c.problems
    run.metadata = c.metadata
    run.start_ns, run.end_ns = c.start or 0, c.end or 0
    if run.problems and strict:
        raise BagError("; ".join(run.problems))
    if not c.topics and run.problems:
        raise BagError(f"{path}: nothing readable: " + "; ".join(run.problems))
    ts = typestore_for({c.topics[t]["type"]: c.schemas[c.topics[t]["type"]]
                        for t in c.topics if c.topics[t]["type"] in c.schemas})
    for name, info in c.topics.items():
        if wanted is not None and name not in wanted:
            continue
        typ = info["type"]
        topic = Topic(name, typ)
        datas, times = raw.get(name, ([], []))
        decoded = [ts.deserialize_cdr(d, typ) for d in datas]
        _build(topic, decoded, times)
        run[name] = topic
    if run.problems:
        warnings.warn(f"{path}: loaded only what is readable: " + "; ".join(run.problems),
                      BagWarning, stacklevel=2)
    return run
