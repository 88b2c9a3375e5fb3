"""Reading bags record by record, surviving truncation and corruption. No ROS needed.

A bag is an `.mcap` file or a rosbag2 directory of them. Records are read in file order with
their lengths checked against the file size, so a file cut short (recorder killed, disk full,
copy interrupted) yields everything up to its last complete record, and a bad chunk is skipped
with a note instead of ending the read. What went wrong is collected in `problems`, each
naming the file and the byte offset.
"""
from __future__ import annotations

import heapq
import io
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import (Attachment, AttachmentIndex, Channel, Chunk, ChunkIndex, DataEnd,
                          Footer, Header, Message, MessageIndex, Metadata, MetadataIndex, Schema,
                          Statistics, SummaryOffset)
from mcap.stream_reader import breakup_chunk

from capsule_params import load_data

MAGIC = b"\x89MCAP0\r\n"
_RECORDS = {Opcode.ATTACHMENT: Attachment, Opcode.ATTACHMENT_INDEX: AttachmentIndex,
            Opcode.CHANNEL: Channel, Opcode.CHUNK: Chunk, Opcode.CHUNK_INDEX: ChunkIndex,
            Opcode.DATA_END: DataEnd, Opcode.FOOTER: Footer, Opcode.HEADER: Header,
            Opcode.MESSAGE_INDEX: MessageIndex, Opcode.METADATA: Metadata,
            Opcode.METADATA_INDEX: MetadataIndex, Opcode.SCHEMA: Schema,
            Opcode.STATISTICS: Statistics, Opcode.SUMMARY_OFFSET: SummaryOffset}


MESSAGE_ORDERS = ("received", "sent")   # as rosbag2's `ros2 bag play --message-order` (Kilted on)
SENT_WINDOW_NS = 5_000_000_000           # see sent_order()


def sent_time(m) -> int:
    """When a message was sent [ns]: its publish time (the writer's source timestamp), else (a
    bag that did not keep one) its log time."""
    return m.publish_time or m.log_time


def sent_order(messages, window_ns: int = SENT_WINDOW_NS):
    """`messages` (objects with log_time and publish_time) given in log-time order, re-ordered by
    the time each was sent (sent_time; ties keep the log order).

    Log time is when the recorder's middleware received a message, so across topics the log
    order is the recorder's arrival order. A sample lost on the way and repaired by DDS's
    reliable protocol arrives, and is logged, after later samples of other writers, while the
    subscriber it was meant for (the controller) may have had it in time: a replay of the
    controller's inputs must take them in the order they were sent, which is the order each
    writer's samples reach any one reader (DDS keeps a writer's order) and, across writers, the
    best account of what a subscriber saw. A message is held until the log time passes its send
    time by `window_ns` (one received later than that after it was sent comes late; 5 s is an
    assumption, a hundred times the recorder's own 50 ms reorder window)."""
    heap: list = []
    n = 0
    for m in messages:
        heapq.heappush(heap, (sent_time(m), n, m))
        n += 1
        while heap and heap[0][0] < m.log_time - window_ns:
            yield heapq.heappop(heap)[2]
    while heap:
        yield heapq.heappop(heap)[2]


class BagError(Exception):
    """A bag that cannot be read at all (missing, not MCAP, empty)."""


class BagWarning(UserWarning):
    """A bag that was read only in part (truncated, corrupt chunk)."""


def bag_files(path: str | Path) -> list[Path]:
    """The .mcap files of a bag: the file itself, or a directory's files in recorded order."""
    p = Path(path)
    if not p.exists():
        raise BagError(f"{p}: no such file or directory")
    if p.is_file():
        return [p]
    meta = p / "metadata.yaml"
    files: list[Path] = []
    if meta.is_file():
        try:
            info = load_data(meta.read_text())["rosbag2_bagfile_information"]
            files = [p / Path(f).name for f in info["relative_file_paths"]]
            files = [f for f in files if f.is_file()]
        except Exception:
            files = []
    if not files:
        def index(f: Path):
            stem = f.stem.rsplit("_", 1)
            return (int(stem[1]) if len(stem) == 2 and stem[1].isdigit() else -1, f.name)
        files = sorted(p.glob("*.mcap"), key=index)
    if not files:
        raise BagError(f"{p}: directory holds no .mcap file")
    return files


@dataclass
class FileScan:
    """What one pass over a file found."""
    path: Path
    size: int = 0
    complete: bool = False          # footer and trailing magic present
    problems: list[str] = field(default_factory=list)
    header: Header | None = None
    end_of_data: int = 0            # offset after the last complete data record


def scan(path: Path, scan_info: FileScan | None = None) -> Iterator[object]:
    """Yield the records of one MCAP file in order (chunks opened into their records).

    Raises BagError if the file is not MCAP at all; any later damage ends or skips with a
    problem noted in `scan_info`.
    """
    # Why this loop frames records itself instead of mcap.reader.make_reader (issue 16; the
    # record classes and breakup_chunk are mcap's): measured by `bench/bag_readers.py` on a
    # demo bag (`./capsule demo --fold case3 --fast --duration 3`, 8 chunks, 3761 messages):
    #  - intact file: make_reader is 1.27x faster (15 vs 19 ms), not worth two read paths;
    #  - truncated at 10/50/80/99.5 %: the seeking reader yields 0 messages (it reads the
    #    summary from the missing end: RecordLengthLimitExceeded); ours and the non-seeking
    #    reader yield every complete chunk's (1/1939/2937/3761);
    #  - one corrupted chunk (4 of 8): both library readers stop at the ZstdError (0 seeking,
    #    1939 non-seeking); this loop skips that chunk with a note and keeps 2763 = all others.
    info = scan_info if scan_info is not None else FileScan(path)
    info.path = path
    try:
        f = open(path, "rb")
    except OSError as e:
        raise BagError(f"{path}: cannot open: {e.strerror}") from None
    with f:
        size = info.size = os.fstat(f.fileno()).st_size
        magic = f.read(8)
        if magic != MAGIC:
            what = "empty file" if not magic else f"starts with {magic!r}, not the MCAP magic"
            raise BagError(f"{path}: not an MCAP file ({what})")
        pos = 8
        info.end_of_data = pos
        while True:
            head = f.read(9)
            if len(head) < 9:
                info.problems.append(
                    f"{path}: truncated at byte {pos} of {size}: no footer"
                    + ("" if not head else " (partial record header)"))
                return
            opcode, length = struct.unpack("<BQ", head)
            if pos + 9 + length > size:
                name = Opcode(opcode).name if opcode in Opcode._value2member_map_ else opcode
                info.problems.append(
                    f"{path}: truncated at byte {pos} of {size}: {name} record of {length} "
                    f"bytes is cut short ({size - pos - 9} present)")
                return
            body = f.read(length)
            rec_pos, pos = pos, pos + 9 + length
            cls = _RECORDS.get(opcode)
            if opcode == Opcode.MESSAGE:
                rec = Message.read(ReadDataStream(io.BytesIO(body)), length)
            elif cls is None:
                continue                                   # unknown opcode: skip, per spec
            else:
                try:
                    rec = cls.read(ReadDataStream(io.BytesIO(body)))
                except Exception as e:
                    info.problems.append(f"{path}: bad {cls.__name__} record at byte "
                                         f"{rec_pos}: {e!r}; skipped")
                    continue
            if isinstance(rec, Header):
                info.header = rec
            if isinstance(rec, Chunk):
                try:
                    inner = breakup_chunk(rec, validate_crc=True)
                except Exception as e:
                    info.problems.append(f"{path}: corrupt chunk at byte {rec_pos}: {e}; "
                                         f"its messages are lost")
                    continue
                yield from inner
                info.end_of_data = pos
                continue
            if isinstance(rec, (Schema, Channel, Message, Metadata, Attachment)):
                info.end_of_data = pos
            yield rec
            if isinstance(rec, Footer):
                tail = f.read(8)
                if tail != MAGIC:
                    info.problems.append(f"{path}: footer not followed by the MCAP magic")
                else:
                    info.complete = True
                return


@dataclass
class RawMessage:
    topic: str
    type: str
    log_time: int
    publish_time: int
    sequence: int
    data: bytes


@dataclass
class BagContents:
    """Everything but the message payloads, gathered while iterating."""
    files: list[FileScan] = field(default_factory=list)
    schemas: dict[str, str] = field(default_factory=dict)        # type -> schema text
    topics: dict[str, dict] = field(default_factory=dict)        # topic -> {type, metadata}
    counts: dict[str, int] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    start: int | None = None
    end: int | None = None

    @property
    def problems(self) -> list[str]:
        return [p for f in self.files for p in f.problems]

    @property
    def complete(self) -> bool:
        return all(f.complete for f in self.files) and not self.problems


class BagReader:
    """Iterate a bag's messages; `contents` fills in as it goes (complete once exhausted)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.files = bag_files(self.path)
        self.contents = BagContents()

    def messages(self, topics: set[str] | None = None) -> Iterator[RawMessage]:
        """Messages in file order (the order the recorder wrote them)."""
        c = self.contents
        for fpath in self.files:
            fs = FileScan(fpath)
            c.files.append(fs)
            schemas: dict[int, Schema] = {}
            channels: dict[int, tuple[str, str]] = {}
            for rec in scan(fpath, fs):
                if isinstance(rec, Message):
                    ch = channels.get(rec.channel_id)
                    if ch is None:
                        fs.problems.append(f"{fpath}: message on unknown channel "
                                           f"{rec.channel_id}; skipped")
                        continue
                    topic, typ = ch
                    c.counts[topic] = c.counts.get(topic, 0) + 1
                    c.start = rec.log_time if c.start is None else min(c.start, rec.log_time)
                    c.end = rec.log_time if c.end is None else max(c.end, rec.log_time)
                    if topics is None or topic in topics:
                        yield RawMessage(topic, typ, rec.log_time, rec.publish_time,
                                         rec.sequence, rec.data)
                elif isinstance(rec, Schema):
                    schemas[rec.id] = rec
                    c.schemas.setdefault(rec.name, rec.data.decode())
                elif isinstance(rec, Channel):
                    sch = schemas.get(rec.schema_id)
                    typ = sch.name if sch else ""
                    channels[rec.id] = (rec.topic, typ)
                    if rec.topic not in c.topics:
                        c.topics[rec.topic] = {"type": typ, "encoding": rec.message_encoding,
                                               "metadata": dict(rec.metadata)}
                        c.counts.setdefault(rec.topic, 0)
                elif isinstance(rec, Metadata):
                    c.metadata.setdefault(rec.name, {}).update(rec.metadata)

    def read_all(self) -> BagContents:
        for _ in self.messages(topics=set()):
            pass
        return self.contents

    def messages_by_time(self, topics: set[str] | None = None,
                         window_ns: int = 500_000_000, order: str = "received") -> Iterator[RawMessage]:
        """Messages in log-time order (`order` "received", rosbag2's default), or in the order
        they were sent ("sent": by publish time, sent_order()). The recorder writes in arrival
        order, which can differ from log-time order by a little across topics; a heap of
        `window_ns` reorders it."""
        if order == "sent":
            yield from sent_order(self.messages_by_time(topics, window_ns))
            return
        if order != "received":
            raise ValueError(f"message order {order!r}: expected one of {', '.join(MESSAGE_ORDERS)}")
        heap: list = []
        n = 0
        for m in self.messages(topics):
            heapq.heappush(heap, (m.log_time, n, m))
            n += 1
            while heap and heap[0][0] < m.log_time - window_ns:
                yield heapq.heappop(heap)[2]
        while heap:
            yield heapq.heappop(heap)[2]
