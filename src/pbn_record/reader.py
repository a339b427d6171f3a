"""Read pbn/rosbag2 MCAP bags: topics, metadata and messages, also from a file a crash left
without its index; and `recover()`, which rewrites such a file into a complete, indexed bag.

Decoding uses the installed message classes (rclpy's C deserialiser), so it is fast and exact;
the tests also open our bags with independent readers (rosbags, mcap_ros2).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from mcap.records import Attachment, Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from pbn_interfaces_py.errors import PbnError


class BagError(PbnError):
    """A bag that cannot be read (not MCAP, or broken before its first message)."""


@dataclass
class RawMessage:
    topic: str
    log_time: int  # ns
    publish_time: int  # ns
    sequence: int
    data: bytes


@dataclass
class Scan:
    """Everything a sequential read of an MCAP file found, in file order."""

    path: Path
    profile: str = ""
    library: str = ""
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[RawMessage] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: list[Attachment] = field(default_factory=list)
    complete: bool = False  # the footer was reached: the file was closed properly
    stopped: str = ""  # why the read stopped early (truncation, corruption)
    bytes_read: int = 0

    def topic_types(self) -> dict[str, str]:
        return {c.topic: self.schemas[c.schema_id].name for c in self.channels.values() if c.schema_id in self.schemas}

    def counts(self) -> dict[str, int]:
        out = {c.topic: 0 for c in self.channels.values()}
        for m in self.messages:
            out[m.topic] += 1
        return out


def scan(path: str | os.PathLike) -> Scan:
    """Read every record of an MCAP file in order, tolerating a truncated or corrupt tail (what
    a killed recorder leaves): the records before it are kept and `stopped` says why it ended."""
    path = Path(path)
    if not path.is_file():
        raise BagError(f"no bag at {path}")
    out = Scan(path)
    with open(path, "rb") as f:
        header = f.read(8)
        if header != b"\x89MCAP0\r\n":
            raise BagError(f"{path} is not an MCAP file (bad magic); pbn records .mcap bags")
        f.seek(0)
        it = StreamReader(f, validate_crcs=True).records
        while True:
            try:
                rec = next(it)
            except StopIteration:
                break
            except Exception as exc:  # noqa: BLE001 - a torn record at the end of a killed recording
                out.stopped = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
                break
            name = type(rec).__name__
            if name == "Header":
                out.profile, out.library = rec.profile, rec.library
            elif isinstance(rec, Schema):
                out.schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                out.channels[rec.id] = rec
            elif isinstance(rec, Message):
                ch = out.channels.get(rec.channel_id)
                if ch is not None:
                    out.messages.append(RawMessage(ch.topic, rec.log_time, rec.publish_time, rec.sequence, rec.data))
            elif isinstance(rec, Metadata):
                out.metadata[rec.name] = dict(rec.metadata)
            elif isinstance(rec, Attachment):
                out.attachments.append(rec)
            elif isinstance(rec, Footer):
                out.complete = True
        out.bytes_read = f.tell()
    return out


def recover(src: str | os.PathLike, dst: str | os.PathLike, compression: str = "zstd") -> Scan:
    """Rewrite what can be read of `src` into a complete, indexed bag at `dst` (schemas, channels
    with their metadata, messages with their times and sequence numbers, metadata records and
    attachments; the `rosbag2` record is rebuilt from what was recovered). Returns the scan of src."""
    from .writer import BagWriter

    s = scan(src)
    if not s.channels:
        raise BagError(f"nothing to recover in {src}: no channel before the file breaks ({s.stopped or 'empty'})")
    if Path(dst).resolve() == Path(src).resolve():
        raise BagError("recover writes a new file: give an output path other than the input")
    with BagWriter(dst, compression=compression) as w:
        for ch in s.channels.values():
            sc = s.schemas[ch.schema_id]
            qos_text = ch.metadata.get("offered_qos_profiles", "")
            w.add_topic(ch.topic, sc.name, yaml.safe_load(qos_text) if qos_text else [],
                        ch.metadata.get("topic_type_hash", ""), schema_text=sc.data.decode())
        for m in sorted(s.messages, key=lambda m: m.log_time):
            w.write(m.topic, m.data, m.log_time, m.publish_time, m.sequence)
        for name, md in s.metadata.items():
            if name != "rosbag2":
                w.add_metadata(name, md)
        if not s.complete:
            w.add_metadata("pbn_recovery", {"source": str(src), "stopped": s.stopped or "end of file",
                                            "bytes_read": str(s.bytes_read)})
        for a in s.attachments:
            w.add_attachment(a.name, a.data, a.media_type, a.log_time)
    return s


@dataclass
class Bag:
    """A bag opened for analysis: topic types, metadata records and decoded messages."""

    scan: Scan

    @property
    def path(self) -> Path:
        return self.scan.path

    @property
    def topics(self) -> dict[str, str]:
        return self.scan.topic_types()

    @property
    def metadata(self) -> dict[str, dict[str, str]]:
        return self.scan.metadata

    def raw(self, topic: str) -> list[RawMessage]:
        return [m for m in self.scan.messages if m.topic == topic]


def open_bag(path: str | os.PathLike) -> Bag:
    return Bag(scan(path))
