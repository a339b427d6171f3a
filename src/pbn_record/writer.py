"""`BagWriter`: an MCAP file in rosbag2's layout, written from raw CDR bytes.

Profile `ros2`; one schema per message type (`pkg/msg/Type`, encoding `ros2msg`, the full text
of `msgdefs.full_text`); channels with message encoding `cdr` and the metadata
`offered_qos_profiles` and `topic_type_hash`; zstd- (or lz4-) compressed, indexed chunks; and
at close the `rosbag2` metadata record. Messages are the exact bytes a subscriber received:
nothing is deserialised or re-encoded.

Durability: `flush()` closes the chunk in progress and flushes the file, so after a crash the file
is readable up to its last flushed chunk (`pbn bag recover` rewrites it with its index). The
caller decides when (the recorder node flushes once a second); the writer never reads a clock.
"""

from __future__ import annotations

import os
from pathlib import Path

from mcap.writer import CompressionType, IndexType, Writer

from pbn_interfaces_py.errors import ConfigError

from . import msgdefs
from .rosbag2 import MESSAGE_ENCODING, PROFILE, SCHEMA_ENCODING, TopicRecord, bag_metadata, dump, qos_yaml

COMPRESSIONS = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


def library_id() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return f"pbn {version('pbn')}; mcap {version('mcap')}"
    except PackageNotFoundError:
        return "pbn"


class BagWriter:
    """Write one MCAP bag. Not thread-safe; use from one executor thread.

    path: the .mcap file (its directory is created); compression: zstd | lz4 | none;
    chunk_size: uncompressed bytes per chunk before it is closed on its own.
    """

    def __init__(self, path: str | os.PathLike, *, compression: str = "zstd", chunk_size: int = 1 << 20,
                 library: str | None = None):
        if compression not in COMPRESSIONS:
            raise ConfigError("compression", compression, " | ".join(COMPRESSIONS))
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")
        self._compression = compression
        self._w = Writer(self._file, chunk_size=chunk_size, compression=COMPRESSIONS[compression],
                         index_types=IndexType.ALL, use_chunking=True)
        self._w.start(profile=PROFILE, library=library or library_id())
        self._schemas: dict[str, int] = {}
        self.topics: dict[str, TopicRecord] = {}
        self._channels: dict[str, int] = {}
        self._seq: dict[int, int] = {}
        self.start_ns: int | None = None
        self.end_ns = 0
        self.closed = False

    # ------------------------------------------------------------------ topics
    def add_topic(self, name: str, type_name: str, offered_qos_profiles: list[dict] | None = None,
                  type_hash: str | None = None, schema_text: str | None = None) -> int:
        """Register a topic (idempotent) and return its channel id. `type_name` is 'pkg/msg/Type';
        the schema is its installed definition (msgdefs.DefinitionNotFound names what is missing)
        unless `schema_text` is given (recovery keeps the original)."""
        if name in self._channels:
            return self._channels[name]
        if type_name not in self._schemas:
            text = schema_text if schema_text is not None else msgdefs.full_text(type_name)
            self._schemas[type_name] = self._w.register_schema(name=type_name, encoding=SCHEMA_ENCODING,
                                                               data=text.encode())
        profiles = list(offered_qos_profiles or [])
        th = type_hash if type_hash else msgdefs.type_hash(type_name)
        cid = self._w.register_channel(topic=name, message_encoding=MESSAGE_ENCODING,
                                       schema_id=self._schemas[type_name],
                                       metadata={"offered_qos_profiles": qos_yaml(profiles), "topic_type_hash": th})
        self._channels[name] = cid
        self._seq[cid] = 0
        self.topics[name] = TopicRecord(name, type_name, profiles, th)
        return cid

    def channel(self, name: str) -> int | None:
        return self._channels.get(name)

    # ------------------------------------------------------------------ data
    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int,
              sequence: int | None = None) -> None:
        """Append one serialised (CDR) message of a registered topic (sequence: 1, 2, ... per topic
        unless given)."""
        cid = self._channels[topic]
        self._seq[cid] += 1
        self._w.add_message(channel_id=cid, log_time=int(log_time_ns), data=data, publish_time=int(publish_time_ns),
                            sequence=self._seq[cid] if sequence is None else int(sequence))
        self.topics[topic].message_count += 1
        if self.start_ns is None or log_time_ns < self.start_ns:
            self.start_ns = int(log_time_ns)
        if log_time_ns > self.end_ns:
            self.end_ns = int(log_time_ns)

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """An MCAP metadata record (string keys and values)."""
        self._w.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    def add_attachment(self, name: str, data: bytes, media_type: str = "application/octet-stream",
                       log_time_ns: int = 0) -> None:
        self._w.add_attachment(create_time=int(log_time_ns), log_time=int(log_time_ns), name=name,
                               media_type=media_type, data=data)

    @property
    def message_count(self) -> int:
        return sum(t.message_count for t in self.topics.values())

    def flush(self) -> None:
        """Close the chunk in progress and flush it to the file (not fsync)."""
        if not self.closed:
            self._w.flush()

    def rosbag2_metadata(self) -> dict:
        return bag_metadata(list(self.topics.values()), file_name=self.path.name, start_ns=self.start_ns or 0,
                            end_ns=self.end_ns)

    def close(self) -> None:
        """Write the `rosbag2` metadata record and the summary/index; idempotent."""
        if self.closed:
            return
        self._w.add_metadata("rosbag2", {"serialized_metadata": dump(self.rosbag2_metadata())})
        self._w.finish()
        self._file.close()
        self.closed = True

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
