"""Read pbn/rosbag2 MCAP bags: topics, metadata and messages, also from a file a crash left
without its index; and `recover()`, which rewrites such a file into a complete, indexed bag.

A bag keeps the names a graph had on the wire: `/rig_a/pbn/tip_pose` for a graph under
namespace /rig_a (pbn_interfaces_py.namespace). `open_bag` gives every reader (pbn.analysis,
pbn.frames, pbn report, replay, the metrics) the contract's names whatever the namespace was: it
is the `pbn` metadata's `namespace`, or for a bag without one (`pbn record` of a namespaced graph
by hand, `ros2 bag record`) the single prefix under which the bag holds contract topics and none
bare. `scan` (pbn bag info, recover) shows the names as recorded.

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

from pbn_interfaces_py.errors import ConfigError, PbnError
from pbn_interfaces_py.namespace import GLOBAL, contract_name, validate_namespace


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
    skipped: list[str] = field(default_factory=list)  # what recover() could not carry over
    recovered: tuple[int, int] = (0, 0)  # (messages, topics) recover() wrote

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


def recover(src: str | os.PathLike, dst: str | os.PathLike, compression: str = "zstd", *,
            force: bool = False) -> Scan:
    """Rewrite what can be read of `src` into a complete, indexed bag at `dst` (schemas, channels
    with their metadata, messages with their times and sequence numbers, metadata records and
    attachments; the `rosbag2` record is rebuilt from what was recovered). Returns the scan of
    src, whose `skipped` lists what could not be carried over (a channel without a schema, QoS
    metadata that does not parse, a schema that is not UTF-8 text).

    `dst` is written to a temporary file and renamed at the end, so a failure leaves no output; an
    existing `dst` is replaced only with `force` (BagError otherwise)."""
    from .writer import BagWriter

    s = scan(src)
    if Path(dst).resolve() == Path(src).resolve():
        raise BagError("recover writes a new file: give an output path other than the input")
    if Path(dst).exists() and not force:
        raise BagError(f"{dst}: the file exists; pass --force to overwrite it, or choose another name (-o)")
    topics = [t for t in (_topic(s, ch) for ch in s.channels.values()) if t is not None]
    if not topics:
        raise BagError(f"nothing to recover in {src}: no channel a bag can hold before the file breaks "
                       f"({'; '.join(s.skipped) or s.stopped or 'empty'})")
    tmp = Path(dst).with_name(f".{Path(dst).name}.{os.getpid()}.tmp")
    try:
        with BagWriter(tmp, compression=compression) as w:
            _copy(s, w, topics, src)
        os.replace(tmp, dst)
        s.recovered = (w.message_count, len(w.topics))
    except OSError as exc:
        raise BagError(f"could not write {dst}: {exc.strerror or exc}") from exc
    finally:
        tmp.unlink(missing_ok=True)
    return s


@dataclass
class _Topic:
    name: str
    type: str
    qos: list
    type_hash: str
    schema_text: str | None  # None: the installed definition


def _topic(s: Scan, ch: Channel) -> _Topic | None:
    """What the writer needs for one channel of a scan, or None (and a note in s.skipped) if it
    cannot be a rosbag2 topic; unreadable QoS metadata is dropped (noted)."""
    sc = s.schemas.get(ch.schema_id)
    if sc is None or not sc.name:
        s.skipped.append(f"{ch.topic}: no schema (a schemaless channel: rosbag2 needs the message type), "
                         f"{sum(m.topic == ch.topic for m in s.messages)} messages left out")
        return None
    qos = _qos(ch.metadata.get("offered_qos_profiles", ""))
    if qos is None:
        s.skipped.append(f"{ch.topic}: its offered_qos_profiles metadata does not parse; written without it")
        qos = []
    try:
        text = sc.data.decode("utf-8")
    except UnicodeDecodeError:
        from . import msgdefs

        try:
            msgdefs.full_text(sc.name)
        except Exception:  # noqa: BLE001 - msgdefs.DefinitionNotFound, or a malformed type name
            s.skipped.append(f"{ch.topic}: its schema is not UTF-8 text and {sc.name} is not installed to replace "
                             f"it, {sum(m.topic == ch.topic for m in s.messages)} messages left out")
            return None
        s.skipped.append(f"{ch.topic}: its schema is not UTF-8 text; the installed definition of {sc.name} is written")
        text = None
    return _Topic(ch.topic, sc.name, qos, ch.metadata.get("topic_type_hash", ""), text)


def _qos(text: str) -> list | None:
    """The offered QoS profiles of a channel's metadata ([] if none), None if they do not parse."""
    if not text:
        return []
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError:
        return None
    return data if isinstance(data, list) and all(isinstance(d, dict) for d in data) else None


def _copy(s: Scan, w, topics: list[_Topic], src) -> None:
    """Write the recoverable topics, their messages, the metadata and attachments of `s` to `w`."""
    for t in topics:
        w.add_topic(t.name, t.type, t.qos, t.type_hash, schema_text=t.schema_text)
    for m in sorted(s.messages, key=lambda m: m.log_time):
        if w.channel(m.topic) is not None:
            w.write(m.topic, m.data, m.log_time, m.publish_time, m.sequence)
    for name, md in s.metadata.items():
        if name != "rosbag2":
            w.add_metadata(name, md)
    if not s.complete or s.skipped:
        w.add_metadata("pbn_recovery", {"source": str(src), "stopped": s.stopped or ("end of file" if not s.complete
                                        else "complete"), "bytes_read": str(s.bytes_read),
                                        "skipped": "; ".join(s.skipped)})
    for a in s.attachments:
        w.add_attachment(a.name, a.data, a.media_type, a.log_time)


@dataclass
class Bag:
    """A bag opened for analysis: topic types, metadata records and decoded messages, under the
    contract's topic names (`namespace`: the graph's, '' for none; see the module's docstring)."""

    scan: Scan
    namespace: str = ""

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
    s = scan(path)
    ns = bag_namespace(s)
    return Bag(contract_view(s, ns), ns)


def _contract_names() -> tuple[str, ...]:
    from pbn_interfaces_py.topics import RECORDED

    return tuple(t.name for t in RECORDED if t.name not in GLOBAL)


def bag_namespace(s: Scan) -> str:
    """The namespace of the graph a bag recorded: the `pbn` metadata's `namespace` if it has one,
    else inferred (the one prefix under which contract topics are there, none of them bare), else ''."""
    recorded = s.metadata.get("pbn", {}).get("namespace")
    if recorded is not None:
        try:
            return validate_namespace(recorded, "the bag's pbn metadata 'namespace'")
        except ConfigError as exc:
            raise BagError(f"{s.path}: {exc}") from None
    topics = {c.topic for c in s.channels.values()}
    names = _contract_names()
    if topics & set(names):
        return ""
    prefixes = {t[:-len(n)] for t in topics for n in names if t.endswith(n) and len(t) > len(n)}
    if len(prefixes) != 1:
        return ""
    try:
        return validate_namespace(prefixes.pop())
    except ConfigError:
        return ""


def contract_view(s: Scan, namespace: str) -> Scan:
    """`s` with its topics under `namespace` renamed to the contract's (in place; returned)."""
    if not namespace:
        return s
    import copy

    for cid, ch in list(s.channels.items()):
        name = contract_name(ch.topic, namespace)
        if name != ch.topic:
            ch = copy.copy(ch)
            ch.topic = name
            s.channels[cid] = ch
    for m in s.messages:
        m.topic = contract_name(m.topic, namespace)
    return s
