"""What rosbag2 (Jazzy, metadata version 9) puts around the messages of an MCAP file.

Pure functions, no rclpy: QoS profiles as the `offered_qos_profiles` YAML of a channel, and the
bag metadata (`metadata.yaml`, also stored in each file as the `rosbag2` metadata record under
`serialized_metadata`). Plus the suite's own metadata record names.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import yaml

METADATA_VERSION = 9          # rosbag2 Jazzy
ROS_DISTRO = "jazzy"
PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
ROSBAG2_RECORD = "rosbag2"    # metadata record read by rosbag2's MCAP plugin
RUN_RECORD = "capsule_run"    # command line, software version, host, start time
PARAMS_RECORD = "capsule_parameters"  # parameters of the run (node -> YAML)
SEQ_RECORD = "capsule_sequence"       # per-topic count, first/last seq, gaps

INFINITE_NS = 9223372036854775807     # RMW_DURATION_INFINITE


def _time(ns: int) -> dict[str, int]:
    ns = min(int(ns), INFINITE_NS)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def qos_dict(profile) -> dict:
    """An rclpy QoSProfile (as reported by the graph) -> rosbag2 v9 QoS mapping."""
    def name(policy) -> str:
        return policy.name.lower()

    return {
        "history": name(profile.history),
        "depth": int(profile.depth),
        "reliability": name(profile.reliability),
        "durability": name(profile.durability),
        "deadline": _time(profile.deadline.nanoseconds),
        "lifespan": _time(profile.lifespan.nanoseconds),
        "liveliness": name(profile.liveliness),
        "liveliness_lease_duration": _time(profile.liveliness_lease_duration.nanoseconds),
        "avoid_ros_namespace_conventions": bool(profile.avoid_ros_namespace_conventions),
    }


def dump_qos(profiles: list[dict]) -> str:
    """Channel metadata `offered_qos_profiles`: a YAML sequence, as rosbag2 serializes it."""
    if not profiles:
        return ""
    return yaml.safe_dump(profiles, default_flow_style=False, sort_keys=False)


def load_qos(text: str) -> list[dict]:
    """Inverse of dump_qos; tolerates rosbag2 < v9 integer enums."""
    if not text:
        return []
    items = yaml.safe_load(text) or []
    enums = {
        "history": {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"},
        "reliability": {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown"},
        "durability": {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown"},
        "liveliness": {0: "system_default", 1: "automatic", 3: "manual_by_topic", 4: "unknown"},
    }
    for q in items:
        for k, table in enums.items():
            if isinstance(q.get(k), int):
                q[k] = table.get(q[k], "unknown")
    return items


@dataclass
class TopicInfo:
    """One topic of a bag as rosbag2 describes it."""
    name: str
    type: str
    qos: list[dict] = field(default_factory=list)
    type_hash: str = ""
    serialization_format: str = MESSAGE_ENCODING
    count: int = 0


@dataclass
class FileInfo:
    path: str
    start_ns: int
    duration_ns: int
    count: int


def bag_metadata(topics: list[TopicInfo], files: list[FileInfo],
                 custom_data: dict[str, str] | None = None) -> dict:
    """The `rosbag2_bagfile_information` mapping (metadata.yaml), version 9."""
    starts = [f.start_ns for f in files if f.count]
    ends = [f.start_ns + f.duration_ns for f in files if f.count]
    start = min(starts) if starts else 0
    end = max(ends) if ends else 0
    return {
        "version": METADATA_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": end - start},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": sum(f.count for f in files),
        "topics_with_message_count": [
            {"topic_metadata": {"name": t.name, "type": t.type,
                                "serialization_format": t.serialization_format,
                                "offered_qos_profiles": t.qos,
                                "type_description_hash": t.type_hash},
             "message_count": t.count}
            for t in topics],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [f.path for f in files],
        "files": [{"path": f.path,
                   "starting_time": {"nanoseconds_since_epoch": f.start_ns},
                   "duration": {"nanoseconds": f.duration_ns},
                   "message_count": f.count} for f in files],
        "custom_data": custom_data or None,
        "ros_distro": ROS_DISTRO,
    }


def serialized_metadata(meta: dict) -> str:
    """Value of the `serialized_metadata` key of the `rosbag2` record (no top-level key)."""
    return yaml.safe_dump(meta, default_flow_style=False, sort_keys=False)


def metadata_yaml(meta: dict) -> str:
    """Content of a bag directory's metadata.yaml."""
    return yaml.safe_dump({"rosbag2_bagfile_information": meta},
                          default_flow_style=False, sort_keys=False)
