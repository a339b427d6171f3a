"""rosbag2's own records inside an MCAP file: QoS profiles and the bag metadata (format version 9, Jazzy).

rosbag2_storage_mcap stores, per channel, `offered_qos_profiles` (the publishers' QoS as a YAML
sequence, serialised to a string) and `topic_type_hash` (RIHS01), and at close a metadata record
named `rosbag2` whose `serialized_metadata` is the bag's metadata as YAML. These functions produce
the same YAML from plain dicts, so `ros2 bag info` and rosbag2's reader accept our bags. No rclpy.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import yaml

METADATA_VERSION = 9  # rosbag2 in Jazzy
ROS_DISTRO = "jazzy"
PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
INFINITE = {"sec": 9223372036, "nsec": 854775807}  # RMW_DURATION_INFINITE

# the reliable, keep-all profile with infinite durations, as a dict of rmw policy names
POLICY_KEYS = ("history", "depth", "reliability", "durability", "deadline", "lifespan", "liveliness",
               "liveliness_lease_duration", "avoid_ros_namespace_conventions")


def duration(ns: int) -> dict:
    """{sec, nsec} of a duration in ns (infinite for ns >= 2**63 - 1)."""
    if ns >= 2 ** 63 - 1:
        return dict(INFINITE)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def qos_profile(history: str = "keep_all", depth: int = 0, reliability: str = "reliable",
                durability: str = "volatile", deadline_ns: int = 2 ** 63 - 1, lifespan_ns: int = 2 ** 63 - 1,
                liveliness: str = "automatic", lease_ns: int = 2 ** 63 - 1, avoid_ros_namespace_conventions=False) -> dict:
    """One QoS profile in rosbag2's YAML layout (policies as rmw's lower-case names)."""
    return {"history": history, "depth": int(depth), "reliability": reliability, "durability": durability,
            "deadline": duration(deadline_ns), "lifespan": duration(lifespan_ns), "liveliness": liveliness,
            "liveliness_lease_duration": duration(lease_ns),
            "avoid_ros_namespace_conventions": bool(avoid_ros_namespace_conventions)}


def dump(obj) -> str:
    return yaml.safe_dump(obj, sort_keys=False, default_flow_style=False)


def qos_yaml(profiles: list[dict]) -> str:
    """The `offered_qos_profiles` channel-metadata string ('' when no publisher was seen)."""
    return dump(list(profiles)) if profiles else ""


@dataclass
class TopicRecord:
    name: str
    type: str
    offered_qos_profiles: list[dict] = field(default_factory=list)
    type_description_hash: str = ""
    message_count: int = 0


def bag_metadata(topics: list[TopicRecord], *, file_name: str, start_ns: int, end_ns: int,
                 compression: str = "", custom_data: dict | None = None) -> dict:
    """rosbag2's BagMetadata (version 9) of a one-file bag. Compression inside MCAP chunks is the
    storage's own, so rosbag2's file/message compression fields stay empty, as rosbag2 writes them."""
    count = sum(t.message_count for t in topics)
    start = start_ns if count else 0
    dur = max(0, end_ns - start_ns) if count else 0
    return {
        "version": METADATA_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": dur},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": count,
        "topics_with_message_count": [
            {"topic_metadata": {"name": t.name, "type": t.type, "serialization_format": MESSAGE_ENCODING,
                                "offered_qos_profiles": list(t.offered_qos_profiles),
                                "type_description_hash": t.type_description_hash},
             "message_count": t.message_count}
            for t in topics],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [file_name],
        "files": [{"path": file_name, "starting_time": {"nanoseconds_since_epoch": start},
                   "duration": {"nanoseconds": dur}, "message_count": count}],
        "custom_data": dict(custom_data or {}),
        "ros_distro": ROS_DISTRO,
    }
