"""`./capsule info`: what `ros2 bag info` prints, plus the loss check.

The sequence check is recomputed from the messages in the file (not trusted from the
recorder's record), so it also works on a crashed recording.
"""
from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass, field
from pathlib import Path

from .reader import BagContents, BagReader
from .seqcheck import SeqChecker


@dataclass
class Info:
    path: Path
    files: list[Path]
    size: int
    contents: BagContents
    seq: dict[str, dict] = field(default_factory=dict)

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
    known: set[str] = set()
    c = reader.contents
    for m in reader.messages():
        if m.topic not in known:
            known.add(m.topic)
            if m.type in c.schemas:
                check.add_topic(m.topic, m.type, c.schemas[m.type])
        check.add(m.topic, m.data)
    return Info(Path(path), reader.files, sum(f.stat().st_size for f in reader.files), c,
                check.summary())


def _size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{n} B"
        n /= 1024
    return f"{n} B"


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
