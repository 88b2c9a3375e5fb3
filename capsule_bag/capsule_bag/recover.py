"""`./capsule bag recover`: rewrite a damaged bag into a clean one, keeping every message that
was completely written (everything up to the last completed chunk after a SIGKILL).

The copy has a summary and indexes again, a recomputed `rosbag2` record and sequence check,
and a `capsule_recovery` record saying what was wrong with the source.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

from mcap.data_stream import RecordBuilder
from mcap.records import Channel, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from . import rosbag2_format as fmt
from .reader import MAGIC, BagError, FileScan, bag_files, scan
from .seqcheck import SeqChecker

RECOVERY_RECORD = "capsule_recovery"


class OutputError(Exception):
    """The copy could not be written (disk full, no permission): nothing partial is left."""


def _salvage(src: Path, fs: FileScan):
    """Topics (with counts), the sequence check, the time span and the metadata records of the
    readable part of `src`."""
    schemas: dict[int, Schema] = {}
    topics: dict[int, fmt.TopicInfo] = {}
    check = SeqChecker()
    metadata: list[Metadata] = []
    n = 0
    start = end = None
    for rec in scan(src, fs):
        if isinstance(rec, Schema):
            schemas.setdefault(rec.id, rec)
        elif isinstance(rec, Channel) and rec.id not in topics:
            topics[rec.id] = _topic(rec, schemas, check)
        elif isinstance(rec, Message) and rec.channel_id in topics:
            t = topics[rec.channel_id]
            t.count += 1
            check.add(t.name, rec.data)
            n += 1
            start = rec.log_time if start is None else min(start, rec.log_time)
            end = rec.log_time if end is None else max(end, rec.log_time)
        elif isinstance(rec, Metadata):
            metadata.append(rec)
    return topics, check, metadata, n, start, end


def seal(path: str | Path) -> dict:
    """Finish, in place, an MCAP file whose writing stopped (disk full): cut it after its last
    complete data record, then append the sequence check, the `rosbag2` record, DataEnd and a
    footer without summary (valid MCAP: readers scan it). Needs only a few KiB, usually freed
    by the cut itself. Returns {"messages", "meta", "sealed", "error"}; when even the footer
    does not fit, the file is left cut at its last complete record (`bag recover` reads it)."""
    path = Path(path)
    fs = FileScan(path)
    topics, check, _meta, n, start, end = _salvage(path, fs)
    meta = fmt.bag_metadata(list(topics.values()),
                            [fmt.FileInfo(path.name, start or 0, (end or 0) - (start or 0), n)])
    if fs.complete and not fs.problems:
        return {"messages": n, "meta": meta, "sealed": True, "error": None}
    cut = fs.end_of_data
    tails = []
    b = RecordBuilder()
    Metadata(fmt.SEQ_RECORD, check.metadata()).write(b)
    Metadata(fmt.ROSBAG2_RECORD, {"serialized_metadata": fmt.serialized_metadata(meta)}).write(b)
    DataEnd(0).write(b)
    Footer(0, 0, 0).write(b)
    tails.append(b.end() + MAGIC)
    b = RecordBuilder()
    DataEnd(0).write(b)
    Footer(0, 0, 0).write(b)
    tails.append(b.end() + MAGIC)             # ~60 bytes: fits in the last page
    error = None
    fd = os.open(path, os.O_WRONLY)
    try:
        for tail in tails:
            os.ftruncate(fd, cut)
            try:
                done = 0
                while done < len(tail):                # pwrite may write only a part
                    done += os.pwrite(fd, tail[done:], cut + done)
                os.fsync(fd)
                return {"messages": n, "meta": meta, "sealed": True, "error": None}
            except OSError as e:
                error = e
        os.ftruncate(fd, cut)
    finally:
        os.close(fd)
    return {"messages": n, "meta": meta, "sealed": False, "error": error}


def recover_file(src: Path, dst: Path) -> dict:
    """Copy the readable records of `src` into a complete MCAP file `dst`."""
    if dst.exists():
        raise BagError(f"{dst}: exists; not overwriting")
    try:
        return _recover_file(src, dst)
    except FileExistsError:
        raise BagError(f"{dst}: exists; not overwriting") from None
    except OSError as e:
        try:
            dst.unlink()
        except OSError:
            pass
        raise OutputError(f"{dst}: cannot write the copy: {e.strerror}; "
                          f"nothing was left behind") from None


def _recover_file(src: Path, dst: Path) -> dict:
    fs = FileScan(src)
    records = scan(src, fs)
    out = open(dst, "xb")
    w = Writer(out, compression=CompressionType.ZSTD)
    started = False
    schema_map: dict[int, int] = {}
    schemas: dict[int, Schema] = {}
    channel_map: dict[int, int] = {}
    topics: dict[int, fmt.TopicInfo] = {}
    check = SeqChecker()
    metadata: list[Metadata] = []
    n = 0
    start = end = None
    try:
        for rec in records:
            if isinstance(rec, Header):
                w.start(profile=rec.profile, library=rec.library)
                started = True
                continue
            if not started:
                w.start(profile=fmt.PROFILE)
                started = True
            if isinstance(rec, Schema) and rec.id not in schema_map:
                schema_map[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
                schemas[rec.id] = rec
            elif isinstance(rec, Channel) and rec.id not in channel_map:
                channel_map[rec.id] = w.register_channel(
                    rec.topic, rec.message_encoding, schema_map.get(rec.schema_id, 0),
                    rec.metadata)
                topics[rec.id] = _topic(rec, schemas, check)
            elif isinstance(rec, Message) and rec.channel_id in channel_map:
                w.add_message(channel_map[rec.channel_id], rec.log_time, rec.data,
                              rec.publish_time, rec.sequence)
                t = topics[rec.channel_id]
                t.count += 1
                check.add(t.name, rec.data)
                n += 1
                start = rec.log_time if start is None else min(start, rec.log_time)
                end = rec.log_time if end is None else max(end, rec.log_time)
            elif isinstance(rec, Metadata):
                metadata.append(rec)
        if not started:
            w.start(profile=fmt.PROFILE)
        for m in metadata:
            if m.name not in (fmt.ROSBAG2_RECORD, fmt.SEQ_RECORD, RECOVERY_RECORD):
                w.add_metadata(m.name, m.metadata)
        report = {"source": str(src), "source_complete": fs.complete,
                  "problems": fs.problems, "messages": n}
        w.add_metadata(RECOVERY_RECORD, {"report": json.dumps(report)})
        w.add_metadata(fmt.SEQ_RECORD, check.metadata())
        files = [fmt.FileInfo(dst.name, start or 0, (end or 0) - (start or 0), n)]
        meta = fmt.bag_metadata(list(topics.values()), files)
        w.add_metadata(fmt.ROSBAG2_RECORD, {"serialized_metadata": fmt.serialized_metadata(meta)})
        w.finish()
    finally:
        out.close()
    report["meta"] = meta
    report["seq"] = check.summary()
    return report


def recover(path: str | Path, out: str | Path | None = None) -> tuple[Path, list[dict]]:
    """Recover a file (-> NAME.recovered.mcap) or a bag directory (-> DIR.recovered/ with
    metadata.yaml). Returns the output path and one report per file."""
    src = Path(path)
    files = bag_files(src)
    if src.is_file():
        dst = Path(out) if out else src.with_name(src.stem + ".recovered.mcap")
        return dst, [recover_file(src, dst)]
    dst = Path(out) if out else src.with_name(src.name + ".recovered")
    if dst.exists() and any(dst.iterdir()):
        raise BagError(f"{dst}: exists and is not empty; not overwriting")
    made = not dst.exists()
    try:
        dst.mkdir(parents=True, exist_ok=True)
        reports = [recover_file(f, dst / f.name) for f in files]
        _write_dir_metadata(dst, reports)
    except (OSError, OutputError) as e:
        for f in files:
            try:
                (dst / f.name).unlink()
            except OSError:
                pass
        try:
            (dst / "metadata.yaml").unlink()
        except OSError:
            pass
        if made:
            try:
                dst.rmdir()
            except OSError:
                pass
        if isinstance(e, OutputError):
            raise
        raise OutputError(f"{dst}: cannot write the copy: {e.strerror}; "
                          f"nothing was left behind") from None
    return dst, reports


def _write_dir_metadata(dst: Path, reports: list[dict]) -> None:
    topics: dict[str, fmt.TopicInfo] = {}
    for r in reports:
        for t in r["meta"]["topics_with_message_count"]:
            tm = t["topic_metadata"]
            ti = topics.setdefault(tm["name"], fmt.TopicInfo(
                tm["name"], tm["type"], tm["offered_qos_profiles"], tm["type_description_hash"]))
            ti.count += t["message_count"]
    infos = [fmt.FileInfo(f["path"], f["starting_time"]["nanoseconds_since_epoch"],
                          f["duration"]["nanoseconds"], f["message_count"])
             for r in reports for f in r["meta"]["files"]]
    (dst / "metadata.yaml").write_text(
        fmt.metadata_yaml(fmt.bag_metadata(list(topics.values()), infos)))


def _topic(rec: Channel, schemas: dict, check: SeqChecker) -> fmt.TopicInfo:
    """A channel record as the bag's topic (rosbag2 metadata from its channel metadata), and
    its schema handed to the sequence check."""
    sch = schemas.get(rec.schema_id)
    typ = sch.name if sch else ""
    if sch:
        check.add_topic(rec.topic, typ, sch.data.decode())
    return fmt.TopicInfo(rec.topic, typ, fmt.load_qos(rec.metadata.get("offered_qos_profiles", "")),
                         rec.metadata.get("topic_type_hash", ""), rec.message_encoding)
