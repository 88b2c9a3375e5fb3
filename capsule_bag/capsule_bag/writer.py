"""Writing bags: rosbag2-layout MCAP files, split by duration or size, safe against SIGKILL.

A bag is a directory `NAME/` holding `NAME_0.mcap`, `NAME_1.mcap`, ... and `metadata.yaml`, as
`ros2 bag record -s mcap -o NAME` leaves it. Each file is complete on its own: profile `ros2`,
every schema and channel, zstd chunks with message indexes, a summary, the `rosbag2` metadata
record, and the suite's records (run, parameters, sequence check).

Crash safety: bytes go straight to the OS (no user-space buffer), and the open chunk is closed
at least every `flush_interval` seconds, so a SIGKILL loses at most the messages of the chunk
in progress; everything before it is recovered by `capsule_bag.recover`.
"""
from __future__ import annotations

import functools
import heapq
import os
import time
from dataclasses import dataclass
from pathlib import Path

from mcap.writer import CompressionType, Writer

from . import msgdefs
from . import rosbag2_format as fmt
from .seqcheck import SeqChecker

LIBRARY = "capsule_bag (rosbag2 mcap layout)"


class WriteFailed(Exception):
    """Writing the bag failed (disk full, I/O error). The message is one line naming the file
    and what was kept; the writer has closed what it could and accepts nothing more."""


def _disk_errors(method):
    """Any OSError from the file system while `method` writes ends the bag (BagWriter._fail)."""
    @functools.wraps(method)
    def guarded(self, *args, **kwargs):
        try:
            return method(self, *args, **kwargs)
        except OSError as e:
            self._fail(e)
    return guarded


class _DirectFile:
    """Unbuffered file for mcap.Writer: each write reaches the kernel immediately (a killed
    process leaves every written record in the page cache) and tell() is free."""

    def __init__(self, path: Path) -> None:
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._pos = 0

    def write(self, b) -> int:
        view = memoryview(b)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]
        self._pos += len(b)
        return len(b)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        pass

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


@dataclass
class _Topic:
    info: fmt.TopicInfo
    schema_name: str
    schema_text: str
    channel_id: int = 0       # in the current file
    file_count: int = 0


class BagWriter:
    """Writes messages (raw CDR) into a bag directory, splitting files as asked.

    Args:
        path: bag directory to create (`bags/NAME`); files are `NAME_<i>.mcap` inside.
        max_duration_ns: start a new file when a message's log time is this far past the
            first message of the current file (0: never).
        max_size: start a new file once the current one reaches this many bytes (0: never).
        chunk_size: uncompressed bytes per chunk (zstd compressed on close).
        flush_interval: close the open chunk at least this often [s] (bounds crash loss).
        run_metadata: extra metadata records {name: {key: value}} written into every file.
        reorder: hold messages until `release(t)` and write them in log-time order across
            topics (what `mcap doctor --strict-message-order` checks; a recorder takes its
            subscriptions one after another, so arrival order is not log-time order); close()
            and a split write everything held first.
    """

    def __init__(self, path: str | Path, *, max_duration_ns: int = 0, max_size: int = 0,
                 chunk_size: int = 1 << 20, flush_interval: float = 1.0,
                 run_metadata: dict[str, dict[str, str]] | None = None,
                 reorder: bool = False) -> None:
        self.path = Path(path)
        if self.path.exists() and any(self.path.iterdir()):
            raise FileExistsError(f"{self.path}: output bag directory exists and is not empty")
        self._made_dir = not self.path.exists()
        self.path.mkdir(parents=True, exist_ok=True)
        self.error: str | None = None  # why writing stopped (WriteFailed's message)
        self.max_duration_ns = int(max_duration_ns)
        self.max_size = int(max_size)
        self.chunk_size = int(chunk_size)
        self.flush_interval = float(flush_interval)
        self.run_metadata = dict(run_metadata or {})
        self.topics: dict[str, _Topic] = {}
        self.files: list[fmt.FileInfo] = []
        self.seq = SeqChecker()
        self._writer: Writer | None = None
        self._out: _DirectFile | None = None
        self._file_start = 0
        self._file_end = 0
        self._file_count = 0
        self._chunk_bytes = 0
        self._last_flush = time.monotonic()
        self._schema_ids: dict[str, int] = {}
        self.closed = False
        self.reorder = reorder
        self._held: list = []          # heap of (log_time, n, topic, data, publish_time, sequence)
        self._held_n = 0
        self.last_log_time = -1        # of the last message written
        self.out_of_order = 0          # written with a log time before the previous one
        try:
            self._open_file()     # the file exists (header, run metadata) before any message
        except OSError as e:
            self._fail(e)

    # -- files ------------------------------------------------------------------------------
    @property
    def current_file(self) -> Path | None:
        return self.path / self.files[-1].path if self._writer else None

    def _open_file(self) -> None:
        name = f"{self.path.name}_{len(self.files)}.mcap"
        self._out = _DirectFile(self.path / name)
        self.files.append(fmt.FileInfo(name, 0, 0, 0))    # before writing: _fail finds it
        self._writer = Writer(self._out, chunk_size=self.chunk_size,
                              compression=CompressionType.ZSTD)
        self._writer.start(profile=fmt.PROFILE, library=LIBRARY)
        for rec, data in self.run_metadata.items():
            self._writer.add_metadata(rec, data)
        self._file_count = 0
        self._chunk_bytes = 0
        self._schema_ids = {}
        for t in self.topics.values():
            t.file_count = 0
            self._register(t)

    def _register(self, t: _Topic) -> None:
        assert self._writer is not None
        sid = self._schema_ids.get(t.schema_name)
        if sid is None:
            sid = self._writer.register_schema(t.schema_name, fmt.SCHEMA_ENCODING,
                                               t.schema_text.encode())
            self._schema_ids[t.schema_name] = sid
        t.channel_id = self._writer.register_channel(
            t.info.name, fmt.MESSAGE_ENCODING, sid,
            {"offered_qos_profiles": fmt.dump_qos(t.info.qos),
             "topic_type_hash": t.info.type_hash})

    def _close_file(self) -> None:
        if self._writer is None:
            return
        f = self.files[-1]
        f.count = self._file_count
        f.start_ns = self._file_start if self._file_count else 0
        f.duration_ns = (self._file_end - self._file_start) if self._file_count else 0
        meta = self.bag_metadata()
        self._writer.add_metadata(fmt.SEQ_RECORD, self.seq.metadata())
        self._writer.add_metadata(fmt.ROSBAG2_RECORD,
                                  {"serialized_metadata": fmt.serialized_metadata(meta)})
        self._writer.finish()
        assert self._out is not None
        os.fsync(self._out._fd)
        self._out.close()
        self._writer = None
        self._out = None
        self._write_metadata_yaml(meta)

    def _write_metadata_yaml(self, meta: dict) -> None:
        """metadata.yaml whole or not at all (a full disk must not leave half of it)."""
        tmp = self.path / ".metadata.yaml.tmp"
        try:
            tmp.write_text(fmt.metadata_yaml(meta))
            os.replace(tmp, self.path / "metadata.yaml")
        except OSError:
            tmp.unlink(missing_ok=True)
            raise

    def _fail(self, e: OSError) -> None:
        """Writing failed: cut the current file after its last complete record, finish it in
        place (recover.seal), write metadata.yaml if it fits, remove a file that holds no
        message, then raise WriteFailed with one line saying what is left."""
        from .reader import BagError
        from .recover import seal
        failed_file = self.path / self.files[-1].path if self.files else self.path
        if self._out is not None:
            try:
                os.ftruncate(self._out._fd, self._out.tell())   # drop a partly written record
            except OSError:
                pass
            self._out.close()
        elif not self.files:           # the first file could not even be created
            failed_file = self.path / f"{self.path.name}_0.mcap"
            failed_file.unlink(missing_ok=True)
        self._writer = None
        self._out = None
        self.closed = True
        self._held.clear()
        what = ""
        kept = sum(f.count for f in self.files[:-1])
        if self.files and failed_file.is_file():
            try:
                r = seal(failed_file)
            except (BagError, OSError):
                r = None                               # not even an MCAP header in it
            if r is None or r["messages"] == 0:
                failed_file.unlink(missing_ok=True)    # a file that holds nothing
                self.files.pop()
                what = "; the file held no message and was removed"
            else:
                f = self.files[-1]
                got = {t["topic_metadata"]["name"]: t["message_count"]
                       for t in r["meta"]["topics_with_message_count"]}
                for name, t in self.topics.items():
                    t.info.count = t.info.count - t.file_count + got.get(name, 0)
                    t.file_count = got.get(name, 0)
                meta_f = r["meta"]["files"][0]
                f.count = meta_f["message_count"]
                f.start_ns = meta_f["starting_time"]["nanoseconds_since_epoch"]
                f.duration_ns = meta_f["duration"]["nanoseconds"]
                kept += f.count
                what = "; the file was finished in place" if r["sealed"] else \
                    "; the file could not be finished (`capsule bag recover` reads it)"
        if self.files:
            try:
                self._write_metadata_yaml(self.bag_metadata())
                what += ", metadata.yaml written"
            except OSError:
                what += ", no room for metadata.yaml"
        else:
            (self.path / "metadata.yaml").unlink(missing_ok=True)
            if self._made_dir:
                try:
                    self.path.rmdir()
                    what += "; nothing was recorded, the bag directory was removed"
                except OSError:
                    pass
        self.error = (f"{failed_file}: {e.strerror or e}: recording stopped; {kept} messages "
                      f"kept up to the last complete chunk{what}")
        raise WriteFailed(self.error) from None

    def bag_metadata(self) -> dict:
        topics = [t.info for t in self.topics.values()]
        return fmt.bag_metadata(topics, self.files)

    # -- topics and messages ----------------------------------------------------------------
    @_disk_errors
    def add_topic(self, name: str, type_name: str, qos: list[dict] | None = None,
                  type_hash: str = "", schema_text: str | None = None) -> str:
        """Declare a topic (`pkg/msg/Type`); the schema comes from the installed .msg files
        unless given. Returns the topic name, the key for write()."""
        if name in self.topics:
            return name
        text = schema_text if schema_text is not None else msgdefs.full_text(type_name)
        t = _Topic(fmt.TopicInfo(name, type_name, list(qos or []), type_hash), type_name, text)
        self.topics[name] = t
        self.seq.add_topic(name, type_name, text)
        if self._writer is not None:
            self._register(t)
        return name

    @_disk_errors
    def write(self, topic: str, log_time: int, data: bytes, publish_time: int | None = None,
              sequence: int = 0) -> None:
        """Append one message (CDR bytes). Splits before it if a limit is reached. With
        `reorder`, the message is held until release() passes its log time."""
        if self._writer is None:
            raise ValueError(f"{self.path}: bag is closed")
        if self.reorder:
            self._held_n += 1
            heapq.heappush(self._held, (log_time, self._held_n, topic, data, publish_time, sequence))
            return
        self._write_now(topic, log_time, data, publish_time, sequence)

    @_disk_errors
    def release(self, upto_ns: int | None = None) -> int:
        """With `reorder`: write, in log-time order, every held message with a log time up to
        `upto_ns` (None: all). The caller promises that nothing older is still to come."""
        n = 0
        held = self._held
        while held and (upto_ns is None or held[0][0] <= upto_ns):
            lt, _, topic, data, pt, sq = heapq.heappop(held)
            self._write_now(topic, lt, data, pt, sq)
            n += 1
        return n

    @property
    def held(self) -> int:
        return len(self._held)

    def _write_now(self, topic: str, log_time: int, data: bytes, publish_time: int | None,
                   sequence: int) -> None:
        if log_time < self.last_log_time:
            self.out_of_order += 1
        else:
            self.last_log_time = log_time
        if self._file_count and (
                (self.max_duration_ns and log_time - self._file_start >= self.max_duration_ns)
                or (self.max_size and self._out.tell() + self._chunk_bytes >= self.max_size)):
            self._close_file()
            self._open_file()
        t = self.topics[topic]
        assert self._writer is not None
        self._writer.add_message(t.channel_id, log_time, data,
                                 log_time if publish_time is None else publish_time,
                                 sequence & 0xFFFFFFFF)
        if self._file_count == 0:
            self._file_start = self._file_end = log_time
        else:
            self._file_start = min(self._file_start, log_time)
            self._file_end = max(self._file_end, log_time)
        self._file_count += 1
        t.file_count += 1
        t.info.count += 1
        self.seq.add(topic, data)
        self._chunk_bytes += len(data) + 31 + len(topic) // 8   # ~record overhead
        if self._chunk_bytes > self.chunk_size:
            self._chunk_bytes = 0     # mcap.Writer closed the chunk itself

    @_disk_errors
    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A metadata record in the current file and in every later split."""
        self.run_metadata[name] = dict(data)
        if self._writer is not None:
            self._writer.add_metadata(name, dict(data))

    @_disk_errors
    def tick(self, now: float | None = None) -> None:
        """Close the open chunk if it is older than flush_interval (call from the loop)."""
        now = time.monotonic() if now is None else now
        if self._writer is not None and now - self._last_flush >= self.flush_interval:
            if self._chunk_bytes:
                self._writer.flush()
                self._chunk_bytes = 0
            self._last_flush = now

    @_disk_errors
    def close(self) -> None:
        """Finish the current file (summary, metadata) and write metadata.yaml."""
        if self.closed:
            return
        if self._writer is not None:
            self.release()
        self._close_file()
        self.closed = True

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
