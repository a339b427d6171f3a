"""Contract topic -> Foxglove channel: name, schema (the bags' `ros2msg` text), encoding, and
which messages carry their own time.

A channel is the contract's topic name, message encoding `cdr` (the bytes DDS delivered, never
re-encoded), schema name `pkg/msg/Type` with encoding `ros2msg` and the text of
`pbn_record.msgdefs.full_text`, byte for byte what `pbn run --record` writes into a bag, so a
viewer decodes the live stream and a bag alike. No rclpy, no foxglove here.

Log time (Foxglove's timeline): a message whose type starts with a time (a `std_msgs/Header`,
or a `builtin_interfaces/Time` like /clock's) is logged at that time, the graph's one time base
(the insertion's, README "Topics"); any other (markers, the targets array, flags) at the latest
such time the bridge has forwarded, 0 before any. /diagnostics and /rosout are stamped with
their node's clock, not that time base, so they count as unstamped: the timeline stays one.
"""

from __future__ import annotations

from dataclasses import dataclass

from pbn_interfaces_py import topics as tp
from pbn_record.msgdefs import full_text
from pbn_record.recorder import cdr_time_ns
from pbn_record.rosbag2 import MESSAGE_ENCODING, SCHEMA_ENCODING  # noqa: F401 - the bags' own, re-exported
_TIME_FIRST = ("std_msgs/Header", "Header", "builtin_interfaces/Time")
NODE_CLOCK = (tp.DIAGNOSTICS, tp.ROSOUT)  # stamped with the publishing node's clock (wall or ROS time)


@dataclass(frozen=True)
class ChannelSpec:
    """One channel: `topic` (the contract name), `schema_name` ('pkg/msg/Type'), `schema` (the
    ros2msg text), `latched` (re-sent to a viewer that subscribes late), `stamped` (its CDR starts
    with a time in the graph's time base: the log time)."""

    topic: str
    schema_name: str
    schema: str
    latched: bool
    stamped: bool

    def __post_init__(self):
        if not self.topic.startswith("/"):
            raise ValueError(f"channel topic '{self.topic}' is not an absolute contract name")
        if self.schema_name.count("/") != 2:
            raise ValueError(f"schema name '{self.schema_name}' is not of the form pkg/msg/Type")


def first_field_type(definition: str) -> str:
    """The type of the first field of a .msg text ('' if it has none: std_msgs/Empty)."""
    for line in definition.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        if line.startswith("=" * 10):  # the dependencies' part of a full text
            break
        words = line.split()
        if len(words) >= 2 and "=" not in words[1]:  # a field, not a constant (TYPE NAME=VALUE)
            return words[0]
    return ""


def starts_with_time(definition: str) -> bool:
    """Whether a message of this definition begins with a Header or a Time (cdr_time_ns reads it)."""
    return first_field_type(definition) in _TIME_FIRST


def cached(topic: tp.Topic) -> bool:
    """Latched (transient-local) topics of the graph: the bridge always holds their last message
    and sends it to every viewer that subscribes, however late. /rosout, latched by rclpy, is a
    log stream, not a state: streamed like the others."""
    return topic.latched and topic in tp.ALL


def channel_spec(topic: tp.Topic) -> ChannelSpec:
    """The channel of one contract topic (msgdefs.DefinitionNotFound if its .msg is not installed)."""
    text = full_text(topic.type)
    stamped = starts_with_time(text) and topic not in NODE_CLOCK
    return ChannelSpec(topic.name, topic.type, text, cached(topic), stamped)


def channel_specs(topics=tp.RECORDED) -> tuple[ChannelSpec, ...]:
    """Every recorded topic of the contract as a channel, in the contract's order."""
    return tuple(channel_spec(t) for t in topics)


class LogClock:
    """The log time of each forwarded message (module docstring): a stamped message's own time,
    else the latest stamped time seen."""

    def __init__(self):
        self.latest_ns = 0

    def log_time(self, spec: ChannelSpec, data: bytes) -> int:
        if spec.stamped:
            t = cdr_time_ns(data)
            if t is not None and t >= 0:
                self.latest_ns = max(self.latest_ns, t)
                return t
        return self.latest_ns
