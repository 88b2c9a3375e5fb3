"""`./capsule info`: what `ros2 bag info` prints, plus the loss check.

The sequence check is recomputed from the messages in the file (not trusted from the
recorder's record), so it also works on a crashed recording.
"""
from __future__ import annotations

import datetime as _dt
import struct
from dataclasses import dataclass, field
from pathlib import Path

from . import msgdefs
from .reader import BagContents, BagReader
from .seqcheck import SeqChecker


def stamped(schema_name: str, schema_text: str) -> bool:
    """The type's first field is a std_msgs/Header or a builtin_interfaces/Time (/clock): its
    CDR then starts with the stamp. Fields from rosbags' .msg parser, as seqcheck's layouts."""
    from rosbags.typesys import get_types_from_msg
    from rosbags.typesys.base import Nodetype
    try:
        name = msgdefs.normalize(schema_name)
        root = msgdefs.parse_full_text(schema_name, schema_text)[name]
        fields = get_types_from_msg(root, name)[name][1]
    except Exception:   # an unparsable schema: no stamps, never a failure of info
        return False
    return bool(fields) and fields[0][1][0] == Nodetype.NAME and \
        fields[0][1][1] in ("std_msgs/msg/Header", "builtin_interfaces/msg/Time")


def leading_stamp(data: bytes) -> int:
    """The stamp [ns] a stamped message's CDR starts with (int32 sec, uint32 nanosec after the
    4-byte encapsulation header, in its byte order)."""
    sec, nsec = struct.unpack_from("<iI" if data[1] & 1 else ">iI", data, 4)
    return sec * 1_000_000_000 + nsec


@dataclass
class TopicTimes:
    """Where a topic's messages lie: log times (the recorder's clock) and stamps (model time)."""
    first_log: int
    stamp_min: int | None = None
    stamp_max: int | None = None
    first_stamp: int | None = None


@dataclass
class Info:
    path: Path
    files: list[Path]
    size: int
    contents: BagContents
    seq: dict[str, dict] = field(default_factory=dict)
    times: dict[str, TopicTimes] = field(default_factory=dict)

    @property
    def model_span(self) -> tuple[int, int] | None:
        """(min, max) of every stamp in the bag [ns]: the model time the run covers (the
        simulator's clock stamps every suite message)."""
        lo = [t.stamp_min for t in self.times.values() if t.stamp_min is not None]
        hi = [t.stamp_max for t in self.times.values() if t.stamp_max is not None]
        return (min(lo), max(hi)) if lo else None

    @property
    def problems(self) -> list[str]:
        return self.contents.problems

    @property
    def gaps(self) -> dict[str, list]:
        return {t: s["gaps"] for t, s in self.seq.items() if s["gaps"]}

    @property
    def late_starts(self) -> dict[str, dict]:
        """Topics whose first recorded counter is not 0: the recorder joined late."""
        return {t: s["first"] for t, s in self.seq.items() if s.get("late_start")}

    def lossless(self, required: list[str] = ()) -> tuple[bool, list[str]]:
        """Every topic with a counter complete from its publisher's first message, the file
        readable, and each of `required` present. Returns (ok, the reasons it is not)."""
        why = [f"{t}: {len(g)} gap(s), first {g[0][1]} -> {g[0][2]}" for t, g in self.gaps.items()]
        why += [f"{t}: recorder joined late, first recorded " +
                ", ".join(f"{k} {v}" for k, v in first.items())
                for t, first in self.late_starts.items()]
        why += [f"{t}: not recorded" for t in required if t not in self.seq]
        why += list(self.problems)
        if not self.seq:
            why.append("no topic with a sequence field")
        return not why, why


def bag_info(path: str | Path) -> Info:
    """Read the whole bag once: topics, counts, times, sequence gaps, problems."""
    reader = BagReader(path)
    check = SeqChecker()
    known: dict[str, bool] = {}        # topic -> stamped
    times: dict[str, TopicTimes] = {}
    c = reader.contents
    for m in reader.messages():
        st = known.get(m.topic)
        if st is None:
            st = known[m.topic] = m.type in c.schemas and stamped(m.type, c.schemas[m.type])
            if m.type in c.schemas:
                check.add_topic(m.topic, m.type, c.schemas[m.type])
        check.add(m.topic, m.data)
        tt = times.get(m.topic)
        if tt is None:
            tt = times[m.topic] = TopicTimes(m.log_time)
        tt.first_log = min(tt.first_log, m.log_time)     # files of a split bag, any order
        if st:
            try:
                ns = leading_stamp(m.data)
            except struct.error:
                continue
            if tt.first_stamp is None or m.log_time <= tt.first_log:
                tt.first_stamp = ns
            tt.stamp_min = ns if tt.stamp_min is None else min(tt.stamp_min, ns)
            tt.stamp_max = ns if tt.stamp_max is None else max(tt.stamp_max, ns)
    return Info(Path(path), reader.files, sum(f.stat().st_size for f in reader.files), c,
                check.summary(), times)


def _size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{n} B"
        n /= 1024
    return f"{n} B"


def _secs(ns: int) -> str:
    return f"{ns // 1_000_000_000}.{ns % 1_000_000_000:09d}" if ns >= 0 else f"-{_secs(-ns)}"


def _stamp(ns: int) -> str:
    t = _dt.datetime.fromtimestamp(ns // 1_000_000_000)
    return f"{t:%b %d %Y %H:%M:%S}.{ns % 1_000_000_000:09d} ({ns // 1_000_000_000}." \
           f"{ns % 1_000_000_000:09d})"


def format_info(info: Info) -> str:
    c = info.contents
    start, end = c.start or 0, c.end or 0
    dur = end - start
    ros_distro = "unknown"
    meta = c.metadata.get("rosbag2", {}).get("serialized_metadata")
    if meta:
        import yaml
        try:
            ros_distro = yaml.safe_load(meta).get("ros_distro", ros_distro)
        except Exception:
            pass
    pad = " " * 19
    lines = [
        f"Files:             {info.files[0].name}",
        *[pad + f.name for f in info.files[1:]],
        f"Bag size:          {_size(info.size)}",
        "Storage id:        mcap",
        f"ROS Distro:        {ros_distro}",
        f"Duration:          {dur // 1_000_000_000}.{dur % 1_000_000_000:09d}s",
        f"Start:             {_stamp(start)}",
        f"End:               {_stamp(end)}",
        f"Messages:          {sum(c.counts.values())}",
    ]
    span = info.model_span
    if span is not None:
        lines.append(f"Model time:        {_secs(span[0])} .. {_secs(span[1])} s "
                     f"({(span[1] - span[0]) * 1e-9:.3f} s, header stamps)")
    if info.times:   # leading silence of a topic is visible here (what `play --skip-to-first` skips)
        lines.append("First messages:    (log time after the bag's start; stamp)")
        for t, tt in sorted(info.times.items(), key=lambda kv: kv[1].first_log):
            stamp = f"; stamp {_secs(tt.first_stamp)} s" if tt.first_stamp is not None else ""
            lines.append(f"{' ' * 19}{t}: +{(tt.first_log - start) * 1e-9:.3f} s{stamp}")
    topic_lines = [f"Topic: {t} | Type: {d['type']} | Count: {c.counts.get(t, 0)} | "
                   f"Serialization Format: {d['encoding']}" for t, d in c.topics.items()]
    lines.append("Topic information: " + (topic_lines[0] if topic_lines else ""))
    lines += [pad + x for x in topic_lines[1:]]
    lines += ["Services:          0", "Service information: "]
    lines.append("Sequence check:    " + ("no topic with a sequence field" if not info.seq
                                          else ""))
    for t, s in info.seq.items():
        rng = ", ".join(f"{k} {s['first'][k]}..{s['last'][k]}" for k in s["first"])
        extra = f", {s['samples']} samples" if s["samples"] else ""
        extra += f", {s['restarts']} restarts" if s["restarts"] else ""
        verdict = "complete" if not s["gaps"] else f"{len(s['gaps'])} GAPS: " + "; ".join(
            f"{k} {a} -> {b}" for k, a, b in s["gaps"][:10]) + (" ..." if len(s["gaps"]) > 10
                                                                  else "")
        if s.get("late_start"):
            verdict = ("LATE START (the recorder missed the first messages)" if not s["gaps"]
                       else "LATE START, " + verdict)
        lines.append(f"{pad}{t}: {s['count']} messages, {rng}{extra}: {verdict}")
    if info.problems:
        lines.append("Problems:          " + info.problems[0])
        lines += [pad + p for p in info.problems[1:]]
        lines.append(pad + f"(what is listed above was read up to the damage; "
                           f"`./capsule bag recover {info.path}` writes a clean copy)")
    return "\n".join(lines)
