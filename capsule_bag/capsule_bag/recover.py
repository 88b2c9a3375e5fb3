"""`./capsule bag recover`: rewrite a damaged bag into a clean one, keeping every message that
was completely written (everything up to the last completed chunk after a SIGKILL).

The copy has a summary and indexes again, a recomputed `rosbag2` record and sequence check,
and a `capsule_recovery` record saying what was wrong with the source.
"""
from __future__ import annotations

import json
from pathlib import Path

from mcap.records import Channel, Header, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from . import rosbag2_format as fmt
from .reader import BagError, FileScan, bag_files, scan
from .seqcheck import SeqChecker

RECOVERY_RECORD = "capsule_recovery"


def recover_file(src: Path, dst: Path) -> dict:
    """Copy the readable records of `src` into a complete MCAP file `dst`."""
    if dst.exists():
        raise BagError(f"{dst}: exists; not overwriting")
    fs = FileScan(src)
    records = scan(src, fs)
    out = open(dst, "wb")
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
                sch = schemas.get(rec.schema_id)
                typ = sch.name if sch else ""
                topics[rec.id] = fmt.TopicInfo(
                    rec.topic, typ, fmt.load_qos(rec.metadata.get("offered_qos_profiles", "")),
                    rec.metadata.get("topic_type_hash", ""), rec.message_encoding)
                if sch:
                    check.add_topic(rec.topic, typ, sch.data.decode())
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
    dst.mkdir(parents=True, exist_ok=True)
    reports = [recover_file(f, dst / f.name) for f in files]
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
    return dst, reports
